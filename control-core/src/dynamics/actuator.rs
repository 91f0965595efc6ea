//! What each actuator adds at its joint beyond the rigid body, linear in three parameters
//! per actuator: the friction of the simulator and the machine file, and a constant force
//! offset (the pressure transducers' offsets, seen as a force at the rod).

use super::{BaseMotion, JointMotion, Regressor};
use crate::hydraulics::{Actuator, coulomb_sign};
use nalgebra::SMatrix;

/// Parameters per actuator in [`ActuatorTerms::columns`]: `[F_v, F_c, F_0]`.
pub const ACTUATOR_PARAMETERS: usize = 3;

/// One actuator's terms at its joint, with `v = l'·q̇` the rod speed (l' = dl/dθ, m/rad;
/// l' = 1 for the swing motor, whose forces are then torques at the joint):
/// `τ = l'·(F_v·v + F_c·s(v) + F_0)`, `s` = [`coulomb_sign`]. F_v is the viscous friction
/// (N·s/m), F_c the Coulomb friction (N), F_0 the force offset (N), as `drive` names the
/// first two.
#[derive(Clone, Debug, PartialEq)]
pub struct ActuatorTerms {
    actuator: Actuator,
}

impl ActuatorTerms {
    /// For `actuator`.
    pub fn new(actuator: Actuator) -> Self {
        Self { actuator }
    }

    /// l'(q) = dl/dθ, m/rad (0 where the linkage has no answer; 1 for the swing motor).
    pub fn lever(&self, q_rad: f64) -> f64 {
        match &self.actuator {
            Actuator::SwingMotor { .. } => 1.0,
            Actuator::Cylinder { linkage, .. } => linkage
                .geometry(q_rad)
                .map_or(0.0, |g| g.dl_dtheta_m_per_rad),
        }
    }

    /// The torque per unit of `[F_v, F_c, F_0]`: `[l'²·q̇, l'·s(l'·q̇), l']`.
    pub fn columns(&self, q_rad: f64, qd_rad_per_s: f64) -> [f64; ACTUATOR_PARAMETERS] {
        let lever = self.lever(q_rad);
        let v = lever * qd_rad_per_s;
        [lever * v, lever * coulomb_sign(v), lever]
    }

    /// The torque of `parameters` = `[F_v, F_c, F_0]`, N·m.
    pub fn torque_nm(&self, q_rad: f64, qd_rad_per_s: f64, parameters: &[f64; 3]) -> f64 {
        let c = self.columns(q_rad, qd_rad_per_s);
        c[0] * parameters[0] + c[1] * parameters[1] + c[2] * parameters[2]
    }
}

/// A regressor with each actuator's terms appended: `τ = [Y_R | Y_a]·[θ_R; θ_a]`, θ_a the
/// `[F_v, F_c, F_0]` of each actuator in turn; Q = P + 3·N columns.
#[derive(Clone, Debug, PartialEq)]
pub struct WithActuators<R, const N: usize, const P: usize> {
    inner: R,
    actuators: [ActuatorTerms; N],
}

impl<R, const N: usize, const P: usize> WithActuators<R, N, P> {
    /// `inner` with `actuators` (one per joint).
    pub fn new(inner: R, actuators: [ActuatorTerms; N]) -> Self {
        Self { inner, actuators }
    }

    /// The actuators.
    pub fn actuators(&self) -> &[ActuatorTerms; N] {
        &self.actuators
    }

    /// The columns a regressor of Q parameters needs: P + 3·N.
    pub const COLUMNS: usize = P + ACTUATOR_PARAMETERS * N;
}

impl<R: Regressor<N, P>, const N: usize, const P: usize, const Q: usize> Regressor<N, Q>
    for WithActuators<R, N, P>
{
    /// Y_R in the first P columns, then actuator j's columns in row j. Panics at compile
    /// time unless Q = P + 3·N.
    fn regressor(&self, motion: &JointMotion<N>) -> SMatrix<f64, N, Q> {
        self.regressor_on_base(motion, &BaseMotion::FIXED)
    }

    fn regressor_on_base(&self, motion: &JointMotion<N>, base: &BaseMotion) -> SMatrix<f64, N, Q> {
        const { assert!(Q == P + ACTUATOR_PARAMETERS * N, "Q = P + 3·N") };
        let inner = self.inner.regressor_on_base(motion, base);
        let mut y = SMatrix::<f64, N, Q>::zeros();
        y.fixed_columns_mut::<P>(0).copy_from(&inner);
        for (j, actuator) in self.actuators.iter().enumerate() {
            let c = actuator.columns(motion.q_rad[j], motion.qd_rad_per_s[j]);
            for (k, value) in c.into_iter().enumerate() {
                y[(j, P + ACTUATOR_PARAMETERS * j + k)] = value;
            }
        }
        y
    }
}
