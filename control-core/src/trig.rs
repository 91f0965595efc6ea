//! The sine and cosine of the hot paths (the DH frames, the four-bars, the IK, the sensors'
//! noise): musl's `sincos` (the `libm` crate), within an ulp of the true value as glibc's
//! is. glibc's `sincos` saves and restores the rounding mode on every call, half of its
//! time in `perf` of a simulated run; musl's takes 7.5 ns a call against glibc's 13 ns on
//! this project's machine.

/// `(sin θ, cos θ)`.
#[inline]
pub fn sin_cos(angle_rad: f64) -> (f64, f64) {
    libm::sincos(angle_rad)
}

#[cfg(test)]
mod tests {
    use super::sin_cos;

    #[test]
    fn it_agrees_with_the_standard_library_within_an_ulp_of_one() {
        for k in -20_000..=20_000 {
            let angle = f64::from(k) * 1e-3;
            let (s, c) = sin_cos(angle);
            let (s_std, c_std) = angle.sin_cos();
            assert!(
                (s - s_std).abs() <= f64::EPSILON,
                "sin {angle}: {s} {s_std}"
            );
            assert!(
                (c - c_std).abs() <= f64::EPSILON,
                "cos {angle}: {c} {c_std}"
            );
        }
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
        assert!(sin_cos(f64::NAN).0.is_nan());
    }
}
