//! Closed-form kinematics of the excavator (thesis 2.2) and the feller-buncher (2.3), on top
//! of a general DH chain, with typed errors and a candidate selector.
//!
//! Invariants: no function here panics, returns NaN, or returns a joint vector whose forward
//! kinematics misses the target by more than the reach tolerance (1e-10 m); nothing allocates.

mod arm_plane;
mod dh;
mod error;
mod excavator;
mod feller_buncher;
mod solutions;

pub use arm_plane::ArmPlane;
pub use dh::{DhChain, DhLink};
pub use error::KinematicsError;
pub use excavator::{Excavator, ExcavatorPose, ExcavatorSolutions, ExcavatorTarget};
pub use feller_buncher::{
    Approach1Solutions, FellerBuncher, FellerBuncherPose, HeadTargetApproach1, HeadTargetApproach2,
};
pub use solutions::{JointLimit, MAX_SOLUTIONS, Solutions, wrapped_difference};

use nalgebra::{SMatrix, Vector3};

/// A point in cylindrical coordinates about the swing axis Z0 (thesis 2.2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cylindrical {
    /// Horizontal distance from the swing axis, m.
    pub r_m: f64,
    /// Azimuth from X0 about Z0, rad, in (−π, π].
    pub theta_rad: f64,
    /// Height along Z0, m.
    pub z_m: f64,
}

impl Cylindrical {
    /// `r = √(x² + y²)`, `θ = atan2(y, x)`, `z` (2.2).
    pub fn from_point(p_in_base: &Vector3<f64>) -> Self {
        Self {
            r_m: (p_in_base.x * p_in_base.x + p_in_base.y * p_in_base.y).sqrt(),
            theta_rad: p_in_base.y.atan2(p_in_base.x),
            z_m: p_in_base.z,
        }
    }

    /// `x = r·cos θ`, `y = r·sin θ`, `z` (2.2).
    pub fn to_point(&self) -> Vector3<f64> {
        let (s, c) = crate::trig::sin_cos(self.theta_rad);
        Vector3::new(self.r_m * c, self.r_m * s, self.z_m)
    }

    /// Rows of `∂(r, θ, z)/∂p` at `p_in_base` (`r > 0`): `[x/r, y/r, 0]`, `[−y/r², x/r², 0]`,
    /// `[0, 0, 1]`.
    fn jacobian_of_point(p_in_base: &Vector3<f64>) -> nalgebra::Matrix3<f64> {
        let r2 = p_in_base.x * p_in_base.x + p_in_base.y * p_in_base.y;
        let r = r2.sqrt();
        #[rustfmt::skip]
        let rows = nalgebra::Matrix3::new(
            p_in_base.x / r,   p_in_base.y / r,  0.0,
            -p_in_base.y / r2, p_in_base.x / r2, 0.0,
            0.0,               0.0,              1.0,
        );
        rows
    }
}

/// The square Jacobian of the coordinates the operator commands, with the azimuth row as
/// arc length `r·θ` so that its force is the tangential force in N: the map that the
/// endpoint force (6.6) inverts.
pub trait OperatorJacobian<const N: usize>: Send + Sync {
    /// `diag(1, r, 1, …)·∂(task)/∂q` at `q_rad`, rows in m/rad or rad/rad.
    fn operator_jacobian(&self, q_rad: &[f64; N]) -> SMatrix<f64, N, N>;
}

impl OperatorJacobian<4> for Excavator {
    fn operator_jacobian(&self, q_rad: &[f64; 4]) -> SMatrix<f64, 4, 4> {
        let tool = self.bucket_tip_offset();
        let (mut j, p) = self.task_jacobian_and_tool(q_rad, tool);
        let r = (p.x * p.x + p.y * p.y).sqrt();
        j.row_mut(1).scale_mut(r);
        j
    }
}

impl OperatorJacobian<5> for FellerBuncher {
    fn operator_jacobian(&self, q_rad: &[f64; 5]) -> SMatrix<f64, 5, 5> {
        let (mut j, p) = self.task_jacobian_approach1_and_head(q_rad);
        let r = (p.x * p.x + p.y * p.y).sqrt();
        j.row_mut(1).scale_mut(r);
        j
    }
}

/// 2-norm condition number `σ_max / σ_min` of a square task Jacobian in SI units (m, rad);
/// infinite at a singularity. Large values mean a small task motion needs large joint motion
/// and a joint-torque error maps to a large endpoint-force error.
pub trait ConditionNumber {
    /// `σ_max / σ_min`, or infinity when `σ_min = 0`.
    fn condition_number(&self) -> f64;
}

macro_rules! impl_condition_number {
    ($($n:literal),*) => {$(
        impl ConditionNumber for SMatrix<f64, $n, $n> {
            fn condition_number(&self) -> f64 {
                let singular = self.singular_values();
                let (max, min) = (singular.max(), singular.min());
                if min > 0.0 { max / min } else { f64::INFINITY }
            }
        }
    )*};
}

impl_condition_number!(4, 5);
