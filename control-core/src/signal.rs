//! Derivatives of sampled signals, for identifying the dynamic model from recorded joint
//! angles (velocities and accelerations are not measured).

/// q̇ and q̈ at sample k from a least-squares quadratic `x ≈ c0 + c1·τ + c2·τ²` (τ = t − t_k)
/// over samples `k − h ..= k + h`: `(c1, 2·c2)`. Works for uneven sampling; the window both
/// differentiates and filters. `None` near the ends, for non-finite input, or when the
/// times do not determine the fit.
pub fn local_quadratic_derivatives(
    t_s: &[f64],
    x: &[f64],
    k: usize,
    half_window: usize,
) -> Option<(f64, f64)> {
    local_quadratic(t_s, x, k, half_window).map(|(_, v, a)| (v, a))
}

/// The weights of the same fit's value at sample k, `c0 = Σᵢ wᵢ·xᵢ` over samples
/// `from ..= k + h`: `(from, w)` with `w = e₀ᵀ(AᵀA)⁻¹Aᵀ`, `A`'s rows `[1, τᵢ, τᵢ²]` — a
/// smoothing filter that passes any quadratic in time unchanged. `None` near the ends or
/// when the times do not determine the fit.
pub fn local_quadratic_value_weights(
    t_s: &[f64],
    k: usize,
    half_window: usize,
) -> Option<(usize, Vec<f64>)> {
    if half_window == 0 || k < half_window || k + half_window >= t_s.len() {
        return None;
    }
    let from = k - half_window;
    let mut normal = nalgebra::Matrix3::<f64>::zeros();
    for t in &t_s[from..=k + half_window] {
        let tau = t - t_s[k];
        let a = nalgebra::Vector3::new(1.0, tau, tau * tau);
        normal += a * a.transpose();
    }
    let first = normal.try_inverse()?.row(0).into_owned();
    let weights: Vec<f64> = t_s[from..=k + half_window]
        .iter()
        .map(|t| {
            let tau = t - t_s[k];
            first[0] + first[1] * tau + first[2] * tau * tau
        })
        .collect();
    weights
        .iter()
        .all(|w| w.is_finite())
        .then_some((from, weights))
}

/// The same fit's value, rate and acceleration at sample k: `(c0, c1, 2·c2)`.
pub fn local_quadratic(
    t_s: &[f64],
    x: &[f64],
    k: usize,
    half_window: usize,
) -> Option<(f64, f64, f64)> {
    if half_window == 0 || k < half_window || k + half_window >= t_s.len() || t_s.len() != x.len() {
        return None;
    }
    let (mut s, mut b) = ([0.0f64; 5], [0.0f64; 3]);
    for i in k - half_window..=k + half_window {
        let tau = t_s[i] - t_s[k];
        let mut p = 1.0;
        for (j, sj) in s.iter_mut().enumerate() {
            *sj += p;
            if j < 3 {
                b[j] += p * x[i];
            }
            p *= tau;
        }
    }
    #[rustfmt::skip]
    let normal = nalgebra::Matrix3::new(
        s[0], s[1], s[2],
        s[1], s[2], s[3],
        s[2], s[3], s[4],
    );
    let c = normal.try_inverse()? * nalgebra::Vector3::from(b);
    (c.iter().all(|v| v.is_finite())).then_some((c[0], c[1], 2.0 * c[2]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_value_weights_pass_a_quadratic_and_match_the_fit() {
        let t: Vec<f64> = (0..30)
            .map(|i| f64::from(i) * 0.01 + 0.003 * f64::from(i % 4))
            .collect();
        let x: Vec<f64> = t.iter().map(|t| 1.0 + 2.0 * t - 3.0 * t * t).collect();
        let (from, w) = local_quadratic_value_weights(&t, 12, 5).unwrap();
        let value: f64 = w.iter().zip(&x[from..]).map(|(w, x)| w * x).sum();
        assert!((value - x[12]).abs() < 1e-12, "{value} vs {}", x[12]);
        let noisy: Vec<f64> = x
            .iter()
            .enumerate()
            .map(|(i, v)| v + 0.1 * f64::from(i as u8 % 3))
            .collect();
        let by_weights: f64 = w.iter().zip(&noisy[from..]).map(|(w, x)| w * x).sum();
        let (c0, _, _) = local_quadratic(&t, &noisy, 12, 5).unwrap();
        assert!((by_weights - c0).abs() < 1e-12);
        assert!(local_quadratic_value_weights(&t, 3, 5).is_none());
    }

    #[test]
    fn a_quadratic_is_differentiated_exactly_on_uneven_samples() {
        let t: Vec<f64> = (0..30)
            .map(|i| f64::from(i) * 0.01 + 0.002 * f64::from(i % 3))
            .collect();
        let x: Vec<f64> = t.iter().map(|t| 1.0 + 2.0 * t - 3.0 * t * t).collect();
        let (v, a) = local_quadratic_derivatives(&t, &x, 10, 4).unwrap();
        assert!((v - (2.0 - 6.0 * t[10])).abs() < 1e-9 && (a + 6.0).abs() < 1e-7);
        assert!(local_quadratic_derivatives(&t, &x, 2, 4).is_none());
        assert!(local_quadratic_derivatives(&t, &x, 27, 4).is_none());
    }

    #[test]
    fn a_sine_is_differentiated_closely() {
        let t: Vec<f64> = (0..400).map(|i| f64::from(i) * 0.005).collect();
        let x: Vec<f64> = t.iter().map(|t| (2.0 * t).sin()).collect();
        // Over ±25 ms the fit's bias is about ω³·Στ⁴/(6·Στ²) ≈ 4e-4 in q̇.
        let (v, a) = local_quadratic_derivatives(&t, &x, 200, 5).unwrap();
        assert!((v - 2.0 * (2.0 * t[200]).cos()).abs() < 1e-3);
        assert!((a + 4.0 * (2.0 * t[200]).sin()).abs() < 2e-2);
    }
}
