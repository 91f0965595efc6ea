//! Real rational functions of s, `N(s)/D(s)`, for the two-port's loop gains: the same block
//! formulas as the complex evaluation, carried out on polynomials, so that the open-loop
//! poles (roots of D) and the closed-loop poles (roots of D + N, the zeros of 1 + LG) can be
//! counted directly.

use nalgebra::{Complex, DMatrix};
use std::ops::{Add, Div, Mul, Neg, Sub};

/// A sum whose terms cancel to within rounding (`|Σ| ≤ 1e-11·Σ|term|`) is exactly zero: what
/// the transparent structures' exact cancellations leave would otherwise be a spurious
/// leading coefficient, a root near infinity.
fn cancelled(sum: f64, size: f64) -> f64 {
    if sum.abs() <= 1e-11 * size { 0.0 } else { sum }
}

/// A real polynomial, coefficients in ascending powers of s.
#[derive(Clone, Debug, PartialEq)]
pub struct Poly(pub Vec<f64>);

impl Poly {
    fn trimmed(mut self) -> Self {
        while self.0.len() > 1 && self.0.last() == Some(&0.0) {
            self.0.pop();
        }
        if self.0.is_empty() {
            self.0.push(0.0);
        }
        self
    }

    /// `p(s)`.
    pub fn at(&self, s: Complex<f64>) -> Complex<f64> {
        self.0
            .iter()
            .rev()
            .fold(Complex::from(0.0), |acc, c| acc * s + c)
    }

    fn add(&self, other: &Self, sign: f64) -> Self {
        let n = self.0.len().max(other.0.len());
        Poly(
            (0..n)
                .map(|k| {
                    let (a, b) = (
                        self.0.get(k).copied().unwrap_or(0.0),
                        sign * other.0.get(k).copied().unwrap_or(0.0),
                    );
                    cancelled(a + b, a.abs() + b.abs())
                })
                .collect(),
        )
        .trimmed()
    }

    fn mul(&self, other: &Self) -> Self {
        let n = self.0.len() + other.0.len() - 1;
        let (mut out, mut size) = (vec![0.0; n], vec![0.0; n]);
        for (i, a) in self.0.iter().enumerate() {
            for (j, b) in other.0.iter().enumerate() {
                out[i + j] += a * b;
                size[i + j] += (a * b).abs();
            }
        }
        Poly(
            out.iter()
                .zip(&size)
                .map(|(v, s)| cancelled(*v, *s))
                .collect(),
        )
        .trimmed()
    }

    /// Every root, by the eigenvalues of the companion matrix after factoring out the exact
    /// roots at s = 0 (zero low-order coefficients) and scaling s by the geometric mean root
    /// magnitude `|c_0/c_n|^(1/n)` to balance the coefficients.
    pub fn roots(&self) -> Vec<Complex<f64>> {
        if self.0.iter().all(|c| *c == 0.0) {
            return Vec::new();
        }
        let zeros_at_origin = self.0.iter().take_while(|c| **c == 0.0).count();
        let c = &self.0[zeros_at_origin.min(self.0.len())..];
        let mut roots = vec![Complex::from(0.0); zeros_at_origin];
        if c.len() < 2 {
            return roots;
        }
        let degree = c.len() - 1;
        let w = (c[0] / c[degree]).abs().powf(1.0 / degree as f64);
        let w = if w.is_finite() && w > 0.0 { w } else { 1.0 };
        let scaled: Vec<f64> = c
            .iter()
            .enumerate()
            .map(|(k, v)| v * w.powi(k as i32))
            .collect();
        let n = degree;
        let lead = scaled[n];
        let mut companion = DMatrix::<f64>::zeros(n, n);
        for k in 0..n {
            companion[(0, k)] = -scaled[n - 1 - k] / lead;
            if k + 1 < n {
                companion[(k + 1, k)] = 1.0;
            }
        }
        roots.extend(companion.complex_eigenvalues().iter().map(|x| x * w));
        roots
    }
}

/// `num/den`, both real polynomials in s.
#[derive(Clone, Debug, PartialEq)]
pub struct Rational {
    /// Numerator.
    pub num: Poly,
    /// Denominator.
    pub den: Poly,
}

impl Rational {
    /// The same function with the powers of s common to numerator and denominator divided
    /// out (what the block formulas' `1/s` terms leave unreduced).
    pub fn reduced_at_origin(mut self) -> Self {
        let zeros = |p: &Poly| p.0.iter().take_while(|c| **c == 0.0).count();
        let common = zeros(&self.num).min(zeros(&self.den));
        if common > 0 && common < self.den.0.len() && common < self.num.0.len() {
            self.num.0.drain(..common);
            self.den.0.drain(..common);
        }
        self
    }

    /// The numerator of `1 + self`, `den + num`: its roots are the closed loop's poles.
    pub fn characteristic(&self) -> Poly {
        self.den.add(&self.num, 1.0)
    }

    /// The variable s.
    pub fn s() -> Self {
        Self {
            num: Poly(vec![0.0, 1.0]),
            den: Poly(vec![1.0]),
        }
    }
}

impl From<f64> for Rational {
    fn from(c: f64) -> Self {
        Self {
            num: Poly(vec![c]).trimmed(),
            den: Poly(vec![1.0]),
        }
    }
}

impl Add for Rational {
    type Output = Self;
    fn add(self, other: Self) -> Self {
        if self.den == other.den {
            return Self {
                num: self.num.add(&other.num, 1.0),
                den: self.den,
            };
        }
        Self {
            num: self.num.mul(&other.den).add(&other.num.mul(&self.den), 1.0),
            den: self.den.mul(&other.den),
        }
    }
}

impl Sub for Rational {
    type Output = Self;
    fn sub(self, other: Self) -> Self {
        self + (-other)
    }
}

impl Neg for Rational {
    type Output = Self;
    fn neg(self) -> Self {
        Self {
            num: Poly(self.num.0.iter().map(|c| -c).collect()),
            den: self.den,
        }
    }
}

impl Mul for Rational {
    type Output = Self;
    fn mul(self, other: Self) -> Self {
        Self {
            num: self.num.mul(&other.num),
            den: self.den.mul(&other.den),
        }
    }
}

impl Div for Rational {
    type Output = Self;
    fn div(self, other: Self) -> Self {
        Self {
            num: self.num.mul(&other.den),
            den: self.den.mul(&other.num),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roots_of_a_known_polynomial() {
        // s·(s + 1)·(s² − 2s + 5): 0, −1, 1 ± 2j.
        let p = Poly(vec![0.0, 5.0, 3.0, -1.0, 1.0]);
        let mut roots = p.roots();
        roots.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
        let expected = [
            Complex::new(-1.0, 0.0),
            Complex::new(0.0, 0.0),
            Complex::new(1.0, -2.0),
            Complex::new(1.0, 2.0),
        ];
        for (r, e) in roots.iter().zip(expected) {
            assert!((r - e).norm() < 1e-9, "{r} vs {e}");
        }
    }

    #[test]
    fn rational_arithmetic_matches_complex_evaluation() {
        let s = Rational::s();
        let f = (s.clone() * Rational::from(2.0) + Rational::from(3.0))
            / (s.clone() * s.clone() + Rational::from(1.0))
            - Rational::from(0.5) / s;
        let x = Complex::new(0.3, 1.7);
        let direct = (x * 2.0 + 3.0) / (x * x + 1.0) - 0.5 / x;
        assert!((f.num.at(x) / f.den.at(x) - direct).norm() < 1e-12);
    }
}
