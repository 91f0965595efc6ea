//! Standard Denavit–Hartenberg chains: forward kinematics of every frame and the geometric
//! Jacobian of a point fixed in the last frame.

use crate::trig::sin_cos;
use nalgebra::{IsometryMatrix3, Matrix3, Rotation3, SMatrix, Translation3, Vector3};

/// One link of a standard DH chain with a revolute joint:
/// `ⁱ⁻¹Tᵢ = Rz(θᵢ) · Tz(dᵢ) · Tx(aᵢ) · Rx(αᵢ)` (thesis tables 2.1 and 2.2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DhLink {
    /// Common-normal length aᵢ along Xᵢ, m.
    pub a_m: f64,
    /// Twist αᵢ about Xᵢ, rad.
    pub alpha_rad: f64,
    /// Offset dᵢ along Zᵢ₋₁, m.
    pub d_m: f64,
}

impl DhLink {
    /// `ⁱ⁻¹Tᵢ(θ)`: the pose of frame Cᵢ in frame Cᵢ₋₁.
    pub fn transform(&self, theta_rad: f64) -> IsometryMatrix3<f64> {
        self.transform_with_twist(theta_rad, sin_cos(self.alpha_rad))
    }

    /// [`Self::transform`] with `(sin αᵢ, cos αᵢ)` given (a chain keeps them).
    fn transform_with_twist(&self, theta_rad: f64, (sa, ca): (f64, f64)) -> IsometryMatrix3<f64> {
        let (st, ct) = sin_cos(theta_rad);
        #[rustfmt::skip]
        let rotation = Matrix3::new(
            ct, -st * ca,  st * sa,
            st,  ct * ca, -ct * sa,
            0.0,      sa,       ca,
        );
        IsometryMatrix3::from_parts(
            Translation3::new(self.a_m * ct, self.a_m * st, self.d_m),
            Rotation3::from_matrix_unchecked(rotation),
        )
    }
}

/// A serial chain of `N` revolute DH links; the base frame C0 is the identity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DhChain<const N: usize> {
    /// Links 1..=N in order.
    links: [DhLink; N],
    /// `(sin αᵢ, cos αᵢ)` of every link: the twists are constant, so the frames need only
    /// the joint angles' trigonometry.
    twists: [(f64, f64); N],
}

impl<const N: usize> DhChain<N> {
    /// The chain of `links` (1..=N in order).
    pub fn new(links: [DhLink; N]) -> Self {
        Self {
            links,
            twists: links.map(|l| sin_cos(l.alpha_rad)),
        }
    }

    /// Links 1..=N in order.
    pub fn links(&self) -> &[DhLink; N] {
        &self.links
    }

    /// Every frame of the chain in the base: `frames[i] = ⁰T_{i+1}` (C1 … CN in C0).
    pub fn frames(&self, q_rad: &[f64; N]) -> [IsometryMatrix3<f64>; N] {
        let mut frames = [IsometryMatrix3::identity(); N];
        let mut base_from_link = IsometryMatrix3::identity();
        for (i, frame) in frames.iter_mut().enumerate() {
            base_from_link *= self.links[i].transform_with_twist(q_rad[i], self.twists[i]);
            *frame = base_from_link;
        }
        frames
    }

    /// `⁰T_N`: the last frame in the base.
    pub fn end_in_base(&self, q_rad: &[f64; N]) -> IsometryMatrix3<f64> {
        let mut base_from_link = IsometryMatrix3::identity();
        for ((link, &twist), &q) in self.links.iter().zip(&self.twists).zip(q_rad) {
            base_from_link *= link.transform_with_twist(q, twist);
        }
        base_from_link
    }

    /// Geometric Jacobian of the point `point_in_last` (fixed in frame CN), in base-frame
    /// coordinates, rows `[v; ω]`: column i is `[zᵢ₋₁ × (p − oᵢ₋₁); zᵢ₋₁]`.
    pub fn jacobian(&self, q_rad: &[f64; N], point_in_last: &Vector3<f64>) -> SMatrix<f64, 6, N> {
        Self::jacobian_of_frames(&self.frames(q_rad), point_in_last)
    }

    /// [`Self::jacobian`] from the chain's frames (as [`Self::frames`] gives them).
    pub fn jacobian_of_frames(
        frames: &[IsometryMatrix3<f64>; N],
        point_in_last: &Vector3<f64>,
    ) -> SMatrix<f64, 6, N> {
        let point_in_base = frames[N - 1] * nalgebra::Point3::from(*point_in_last);
        let mut jacobian = SMatrix::<f64, 6, N>::zeros();
        let mut axis = Vector3::z();
        let mut origin = Vector3::zeros();
        for (i, frame) in frames.iter().enumerate() {
            let linear = axis.cross(&(point_in_base.coords - origin));
            jacobian.fixed_view_mut::<3, 1>(0, i).copy_from(&linear);
            jacobian.fixed_view_mut::<3, 1>(3, i).copy_from(&axis);
            axis = frame.rotation * Vector3::z();
            origin = frame.translation.vector;
        }
        jacobian
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn chain() -> DhChain<3> {
        DhChain::new([
            DhLink {
                a_m: 0.3,
                alpha_rad: FRAC_PI_2,
                d_m: 0.2,
            },
            DhLink {
                a_m: 2.0,
                alpha_rad: 0.0,
                d_m: 0.1,
            },
            DhLink {
                a_m: 1.5,
                alpha_rad: -FRAC_PI_2,
                d_m: 0.4,
            },
        ])
    }

    #[test]
    fn transform_matches_the_product_of_elementary_motions() {
        let link = DhLink {
            a_m: 0.7,
            alpha_rad: 0.3,
            d_m: -0.2,
        };
        let theta = 1.1;
        let expected = IsometryMatrix3::from_parts(
            Translation3::identity(),
            Rotation3::from_axis_angle(&Vector3::z_axis(), theta),
        ) * Translation3::new(0.0, 0.0, -0.2)
            * Translation3::new(0.7, 0.0, 0.0)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), 0.3);
        let got = link.transform(theta);
        assert!((got.to_homogeneous() - expected.to_homogeneous()).norm() < 1e-15);
    }

    #[test]
    fn last_frame_equals_end_in_base() {
        let q = [0.3, -0.4, 1.2];
        let frames = chain().frames(&q);
        let end = chain().end_in_base(&q);
        assert!((frames[2].to_homogeneous() - end.to_homogeneous()).norm() < 1e-15);
    }

    #[test]
    fn jacobian_matches_central_differences() {
        let chain = chain();
        let q = [0.3, -0.4, 1.2];
        let point = Vector3::new(0.1, -0.2, 0.3);
        let jacobian = chain.jacobian(&q, &point);
        let h = 1e-6;
        for i in 0..3 {
            let (mut plus, mut minus) = (q, q);
            plus[i] += h;
            minus[i] -= h;
            let (tp, tm) = (chain.end_in_base(&plus), chain.end_in_base(&minus));
            let pp = tp * nalgebra::Point3::from(point);
            let pm = tm * nalgebra::Point3::from(point);
            let v = (pp - pm) / (2.0 * h);
            // ω̂ ≈ (R⁺ − R⁻)/(2h) · Rᵀ, read off the skew-symmetric part.
            let r = chain.end_in_base(&q).rotation.into_inner();
            let w =
                (tp.rotation.into_inner() - tm.rotation.into_inner()) / (2.0 * h) * r.transpose();
            let omega = Vector3::new(w[(2, 1)], w[(0, 2)], w[(1, 0)]);
            let column = jacobian.column(i);
            assert!(
                (column.fixed_rows::<3>(0) - v).norm() < 1e-8,
                "linear column {i}"
            );
            assert!(
                (column.fixed_rows::<3>(3) - omega).norm() < 1e-8,
                "angular column {i}"
            );
        }
    }
}
