//! Joint loads of the arm without contact: the static model `τ = g(q)` (6.5, 6.7) in its
//! general form and in the thesis's regressor form `τ = Y(q)·P` (6.8, 6.9), and — beyond the
//! thesis — the full rigid-body model `τ = D(q)q̈ + C(q,q̇)q̇ + g(q)` by recursive
//! Newton–Euler plus each actuator's friction and force offset, linear in its parameters (6.3).
//!
//! C0's Z0 points up; gravity is `−g·Z0` with g = 9.806 65 m/s². A joint torque here is what
//! the actuator must supply, so `τ_actuator − τ_model` is the torque the contact explains.

mod actuator;
mod free_motion;
mod gravity;
mod rigid_body;

pub use actuator::{ACTUATOR_PARAMETERS, ActuatorTerms, WithActuators};
pub use free_motion::{ACTUATOR_PRIOR_STD, DescribedDynamics, FreeMotion, StateVariableFilter};
pub use gravity::{ExcavatorGravity, FellerBuncherGravity, gravity_torques};
pub use rigid_body::{
    BaseMotion, DynamicRegressor, InertialParameters, PARAMETERS_PER_LINK, RigidBody,
};

use nalgebra::{SMatrix, SVector};

/// Standard gravity, m/s².
pub const GRAVITY_M_PER_S2: f64 = 9.806_65;

/// Joint positions, velocities and accelerations at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointMotion<const N: usize> {
    /// q, rad.
    pub q_rad: [f64; N],
    /// q̇, rad/s.
    pub qd_rad_per_s: [f64; N],
    /// q̈, rad/s².
    pub qdd_rad_per_s2: [f64; N],
}

impl<const N: usize> JointMotion<N> {
    /// At rest at `q_rad`.
    pub fn at_rest(q_rad: [f64; N]) -> Self {
        Self {
            q_rad,
            qd_rad_per_s: [0.0; N],
            qdd_rad_per_s2: [0.0; N],
        }
    }
}

/// A joint-load model that is linear in `P` parameters: `τ = Y(q, q̇, q̈)·θ` (6.3).
pub trait Regressor<const N: usize, const P: usize> {
    /// Whether Y depends on q̇ or q̈ (not on q alone).
    const USES_MOTION: bool = true;
    /// Y at this motion on a fixed, level base; row i belongs to joint i.
    fn regressor(&self, motion: &JointMotion<N>) -> SMatrix<f64, N, P>;

    /// Y at this motion on a base that moves as `base` says. A model whose form assumes a
    /// level, fixed base (the static regressors 6.8 and 6.9) gives [`Self::regressor`].
    fn regressor_on_base(&self, motion: &JointMotion<N>, base: &BaseMotion) -> SMatrix<f64, N, P> {
        let _ = base;
        self.regressor(motion)
    }
}

/// Anything that predicts the actuator torques of free motion, N·m.
pub trait LoadModel<const N: usize>: Send + Sync {
    /// τ for this motion.
    fn torques(&self, motion: &JointMotion<N>) -> SVector<f64, N>;

    /// Whether τ depends on q̇ or q̈: then the estimate feeds the model and the pressures
    /// through one filter, so that they stay in phase; a static model gets them unfiltered.
    fn uses_motion(&self) -> bool {
        true
    }
}

/// A linear-in-parameters model with its parameter vector: `τ = Y·θ`.
#[derive(Clone, Debug, PartialEq)]
pub struct Parameterised<R, const P: usize> {
    /// The regressor.
    pub model: R,
    /// θ.
    pub parameters: SVector<f64, P>,
}

impl<R: Regressor<N, P> + Send + Sync, const N: usize, const P: usize> LoadModel<N>
    for Parameterised<R, P>
{
    fn torques(&self, motion: &JointMotion<N>) -> SVector<f64, N> {
        self.model.regressor(motion) * self.parameters
    }

    fn uses_motion(&self) -> bool {
        R::USES_MOTION
    }
}
