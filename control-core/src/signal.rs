//! Derivatives of sampled signals, for identifying the dynamic model from recorded joint
//! angles (velocities and accelerations are not measured).

/// A Gaussian smoothing kernel at one sample and its first two derivatives, as weights over
/// samples `from ..`: with `g_i = exp(−τ_i²/2σ²)`, `τ_i = t_i − t_k`, `|τ_i| ≤ 4σ`,
///
/// * `value` = `g_i / Σg`: the signal smoothed, `(K∗x)(t_k)`;
/// * `rate`, `accel`: the Gaussian-weighted least-squares quadratic's `c1` and `2·c2` — exact
///   for any quadratic in time; on evenly spaced samples (a window symmetric to rounding at
///   its ±4σ edge, where g = e⁻⁸) they are `τ_i·g_i/Σgτ²` and `(a·τ_i² + b)·g_i`, the sampled
///   K′ and K″ of the same Gaussian, moment-corrected.
///
/// So `K∗q̈` and the acceleration of the smoothed angle agree: smoothing the measured torques
/// with `value` and evaluating a model on `(K∗q, K′∗q, K″∗q)` keep every term linear in q̈
/// alike on both sides. The Gaussian passes `exp(−ω²σ²/2)` of a sine (61 % at ω = 1/σ, 1.1 %
/// at 3/σ) and, unlike a flat window, has no side lobes to let the samples' noise through.
#[derive(Clone, Debug, PartialEq)]
pub struct GaussianKernel {
    /// First sample of the weights.
    pub from: usize,
    /// Smoothing weights (sum 1).
    pub value: Vec<f64>,
    /// First-derivative weights, 1/s.
    pub rate: Vec<f64>,
    /// Second-derivative weights, 1/s².
    pub accel: Vec<f64>,
}

impl GaussianKernel {
    /// The kernel of width `sigma_s` at sample `k` of `t_s` (increasing). `None` where its
    /// ±4σ reach passes either end of the samples, for a non-positive or non-finite width,
    /// or when the samples within reach do not determine a quadratic.
    pub fn at(t_s: &[f64], k: usize, sigma_s: f64) -> Option<Self> {
        let (first, last) = (*t_s.first()?, *t_s.last()?);
        let centre = *t_s.get(k)?;
        // ±4σ, widened by rounding's worth so that evenly spaced samples at the edge fall in
        // on both sides alike.
        let reach = 4.0 * sigma_s * (1.0 + 1e-9);
        if !(sigma_s.is_finite() && sigma_s > 0.0)
            || centre - first < reach
            || last - centre < reach
        {
            return None;
        }
        let from = t_s[..k].partition_point(|t| centre - t > reach);
        let to = k + t_s[k..].partition_point(|t| t - centre <= reach);
        let window = &t_s[from..to];
        if window.len() < 5 {
            return None;
        }
        let weight = |t: &f64| {
            let tau = t - centre;
            (tau, (-tau * tau / (2.0 * sigma_s * sigma_s)).exp())
        };
        let mut moments = [0.0f64; 5];
        for (tau, g) in window.iter().map(weight) {
            let mut p = g;
            for m in &mut moments {
                *m += p;
                p *= tau;
            }
        }
        let m = moments;
        #[rustfmt::skip]
        let normal = nalgebra::Matrix3::new(
            m[0], m[1], m[2],
            m[1], m[2], m[3],
            m[2], m[3], m[4],
        );
        let inverse = normal.try_inverse()?;
        let (r1, r2) = (inverse.row(1).into_owned(), inverse.row(2).into_owned());
        let (mut value, mut rate, mut accel) = (
            Vec::with_capacity(window.len()),
            Vec::with_capacity(window.len()),
            Vec::with_capacity(window.len()),
        );
        for (tau, g) in window.iter().map(weight) {
            let basis = nalgebra::Vector3::new(g, g * tau, g * tau * tau);
            value.push(g / m[0]);
            rate.push(r1.dot(&basis.transpose()));
            accel.push(2.0 * r2.dot(&basis.transpose()));
        }
        value
            .iter()
            .chain(&rate)
            .chain(&accel)
            .all(|w| w.is_finite())
            .then_some(Self {
                from,
                value,
                rate,
                accel,
            })
    }

    /// `(value, rate, acceleration)` of `x` (the same samples as the kernel's times); `None`
    /// if `x` is too short.
    pub fn apply(&self, x: &[f64]) -> Option<(f64, f64, f64)> {
        let x = x.get(self.from..self.from + self.value.len())?;
        let dot = |w: &[f64]| w.iter().zip(x).map(|(w, x)| w * x).sum::<f64>();
        Some((dot(&self.value), dot(&self.rate), dot(&self.accel)))
    }

    /// The smoothed value of `x` alone.
    pub fn smooth(&self, x: &[f64]) -> Option<f64> {
        let x = x.get(self.from..self.from + self.value.len())?;
        Some(self.value.iter().zip(x).map(|(w, x)| w * x).sum())
    }
}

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
    fn the_gaussian_kernel_differentiates_a_quadratic_exactly_on_uneven_samples() {
        let t: Vec<f64> = (0..300)
            .map(|i| f64::from(i) * 0.01 + 0.003 * f64::from(i % 4))
            .collect();
        let x: Vec<f64> = t.iter().map(|t| 1.0 + 2.0 * t - 3.0 * t * t).collect();
        let k = GaussianKernel::at(&t, 150, 0.1).unwrap();
        let (_, v, a) = k.apply(&x).unwrap();
        assert!((v - (2.0 - 6.0 * t[150])).abs() < 1e-9, "{v}");
        assert!((a + 6.0).abs() < 1e-7, "{a}");
        assert!((k.value.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        // On even samples the window is symmetric: a line is smoothed unchanged.
        let even: Vec<f64> = (0..300).map(|i| f64::from(i) * 0.01).collect();
        let line: Vec<f64> = even.iter().map(|t| 1.0 + 2.0 * t).collect();
        let smoothed = GaussianKernel::at(&even, 150, 0.1)
            .unwrap()
            .smooth(&line)
            .unwrap();
        assert!((smoothed - line[150]).abs() < 1e-9, "{smoothed}");
        // Its reach must fit: 4σ from either end.
        assert!(GaussianKernel::at(&t, 30, 0.1).is_none());
        assert!(GaussianKernel::at(&t, 290, 0.1).is_none());
        assert!(GaussianKernel::at(&t, 150, 0.0).is_none());
        assert!(GaussianKernel::at(&t, 150, f64::NAN).is_none());
    }

    /// On even samples the derivative weights are the smoothing kernel's own derivatives: the
    /// acceleration of a signal is the smoothed second difference of it (to the sampling's
    /// O(Δt²)), which is what keeps a model's inertia terms and the smoothed torques alike.
    #[test]
    fn on_even_samples_the_kernel_s_acceleration_is_the_smoothed_acceleration() {
        let dt = 0.01;
        let t: Vec<f64> = (0..2000).map(|i| f64::from(i) * dt).collect();
        let q = |t: f64| (3.0 * t).sin() + 0.3 * (17.0 * t).sin() + 0.1 * (40.0 * t).cos();
        let qdd =
            |t: f64| -9.0 * (3.0 * t).sin() - 86.7 * (17.0 * t).sin() - 160.0 * (40.0 * t).cos();
        let x: Vec<f64> = t.iter().map(|t| q(*t)).collect();
        let true_accel: Vec<f64> = t.iter().map(|t| qdd(*t)).collect();
        let (mut worst, mut largest) = (0.0f64, 0.0f64);
        for k in 100..1900 {
            let kernel = GaussianKernel::at(&t, k, 0.1).unwrap();
            let (_, _, a) = kernel.apply(&x).unwrap();
            let smoothed = kernel.smooth(&true_accel).unwrap();
            worst = worst.max((a - smoothed).abs());
            largest = largest.max(smoothed.abs());
        }
        // Within 1.5 % of the smoothed acceleration (its 17 rad/s part is a quarter of itself,
        // the 40 rad/s part e^-8).
        assert!(worst < 0.015 * largest, "{worst} of {largest}");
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
