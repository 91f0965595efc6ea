//! The endpoint force from cylinder pressures (thesis 6.1): joint torques from the actuators
//! (6.12, 6.13), minus the free-motion load of a model (static g(q), 6.5–6.9, or the full
//! dynamics), mapped through the operator's task Jacobian, `F ≈ J⁻ᵀ(τ − τ_model)` (6.6),
//! and saturated per tables 6.8 / 6.10.

use crate::dynamics::{JointMotion, LoadModel};
use crate::hydraulics::{Actuator, LinkageError};
use crate::kinematics::OperatorJacobian;
use crate::machine::{JOYSTICK_AXES, Machine};
use nalgebra::{SMatrix, SVector};

/// Default limit of the 1-norm condition number beyond which the inversion is damped.
pub const DEFAULT_CONDITION_LIMIT: f64 = 1e3;
/// Default damping λ at a singularity, in the Jacobian's units (m/rad).
pub const DEFAULT_MAX_DAMPING: f64 = 0.05;

/// What the estimate had to do.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ForceFlags {
    /// The Jacobian was ill-conditioned (κ₁ beyond the limit, or singular): damped least
    /// squares replaced the plain inverse.
    pub damped: bool,
    /// Some component was clipped to its saturation.
    pub saturated: bool,
}

/// One endpoint-force estimate, all SI.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EndpointForce<const N: usize> {
    /// Cylinder force per joint, N (for the swing: motor shaft torque, N·m).
    pub cylinder_forces: [f64; N],
    /// Actuator torque per joint, N·m.
    pub joint_torques_nm: [f64; N],
    /// The model's free-motion torque per joint, N·m.
    pub model_torques_nm: [f64; N],
    /// The force the tool exerts on the environment, per operator coordinate (excavator
    /// r, θ, z, bucket angle; feller-buncher r, θ, z, pitch, roll): N for r and z, the
    /// tangential force in N for θ, N·m for the angles; saturated.
    pub force: [f64; N],
    /// The same before saturation.
    pub unsaturated_force: [f64; N],
    /// 1-norm condition number `‖J‖₁·‖J⁻¹‖₁` of the operator Jacobian (infinite if singular).
    pub condition: f64,
    /// What was damped or clipped.
    pub flags: ForceFlags,
}

/// Why no estimate could be made.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum ForceError {
    /// A NaN or infinite joint angle, rate or pressure.
    #[error("non-finite joint angle, rate, acceleration or pressure")]
    NonFinite,
    /// An actuator's linkage has no answer at this joint angle.
    #[error("joint {joint_index}: {source}")]
    Linkage {
        /// Joint index, from 0.
        joint_index: usize,
        /// The linkage's reason.
        source: LinkageError,
    },
}

/// Endpoint-force estimator for an N-joint arm. Allocation-free per estimate.
pub struct ForceEstimator<const N: usize, A> {
    arm: A,
    actuators: [Actuator; N],
    model: Box<dyn LoadModel<N>>,
    saturation: [f64; N],
    condition_limit: f64,
    max_damping: f64,
}

impl<const N: usize, A: OperatorJacobian<N>> ForceEstimator<N, A> {
    /// An estimator for `machine` with its arm `arm` and the free-motion `model`; the
    /// saturation of each operator coordinate is that of the joystick axis it is mapped to.
    /// `None` unless the machine has N joints and maps every coordinate.
    pub fn new(machine: &Machine, arm: A, model: Box<dyn LoadModel<N>>) -> Option<Self> {
        let actuators = <[Actuator; N]>::try_from(machine.actuators.clone()).ok()?;
        if machine.axis_map.len() != N {
            return None;
        }
        let coordinates = machine.task_coordinates();
        let mut saturation = [0.0; N];
        for (k, coordinate) in coordinates.iter().enumerate() {
            let mapping = machine.axis_map.iter().find(|m| m.task == *coordinate)?;
            saturation[k] = *machine.force_saturation.get(mapping.joystick_axis)?;
        }
        debug_assert_eq!(JOYSTICK_AXES.len(), machine.force_saturation.len());
        Some(Self {
            arm,
            actuators,
            model,
            saturation,
            condition_limit: DEFAULT_CONDITION_LIMIT,
            max_damping: DEFAULT_MAX_DAMPING,
        })
    }

    /// Changes the free-motion model (static or dynamic, described or identified).
    pub fn set_model(&mut self, model: Box<dyn LoadModel<N>>) {
        self.model = model;
    }

    /// Exchanges the free-motion model with `other` (nothing allocated or freed).
    pub fn swap_model(&mut self, other: &mut Box<dyn LoadModel<N>>) {
        std::mem::swap(&mut self.model, other);
    }

    /// Whether the free-motion model uses q̇ or q̈ ([`LoadModel::uses_motion`]).
    pub fn model_uses_motion(&self) -> bool {
        self.model.uses_motion()
    }

    /// Sets the condition limit beyond which the inversion is damped, and the damping λ at a
    /// singularity.
    pub fn set_damping(&mut self, condition_limit: f64, max_damping: f64) {
        self.condition_limit = condition_limit;
        self.max_damping = max_damping;
    }

    /// The operator Jacobian at `q_rad` (rows r, r·θ, z in m per rad, the angles in rad per
    /// rad): what the force is conjugate to.
    pub fn operator_jacobian(&self, q_rad: &[f64; N]) -> SMatrix<f64, N, N> {
        self.arm.operator_jacobian(q_rad)
    }

    /// A joint torque `τ` as force per operator coordinate, `F = J⁻ᵀ·τ` (3.8), with J the
    /// operator Jacobian at `q_rad`; NaN at a singularity.
    pub fn operator_force(&self, q_rad: &[f64; N], joint_torque: &[f64; N]) -> [f64; N] {
        let torque = SVector::<f64, N>::from_column_slice(joint_torque);
        match self.arm.operator_jacobian(q_rad).transpose().try_inverse() {
            Some(inverse) => {
                let f = inverse * torque;
                std::array::from_fn(|k| f[k])
            }
            None => [f64::NAN; N],
        }
    }

    /// Saturation per operator coordinate (tables 6.8 / 6.10), N or N·m.
    pub fn saturation(&self) -> &[f64; N] {
        &self.saturation
    }

    /// The estimate at `motion` with `pressures_pa[j] = [head, rod]` of joint j's cylinder
    /// (ports A and B of the swing motor), Pa.
    ///
    /// With `τ_ext = τ − τ_model` and the operator Jacobian J: `F = J⁻ᵀ·τ_ext` while
    /// `κ₁(J) ≤ limit`; beyond it `F = (J·Jᵀ + λ²·I)⁻¹·J·τ_ext` with
    /// `λ² = λ_max²·(1 − (limit/κ₁)²)`, continuous at the limit and λ_max at a singularity.
    pub fn estimate(
        &self,
        motion: &JointMotion<N>,
        pressures_pa: &[[f64; 2]; N],
    ) -> Result<EndpointForce<N>, ForceError> {
        let finite = motion
            .q_rad
            .iter()
            .chain(&motion.qd_rad_per_s)
            .chain(&motion.qdd_rad_per_s2)
            .all(|v| v.is_finite())
            && pressures_pa.iter().flatten().all(|v| v.is_finite());
        if !finite {
            return Err(ForceError::NonFinite);
        }
        let mut cylinder_forces = [0.0; N];
        let mut joint_torques = SVector::<f64, N>::zeros();
        for j in 0..N {
            let load = self.actuators[j]
                .load(motion.q_rad[j], pressures_pa[j][0], pressures_pa[j][1])
                .map_err(|source| ForceError::Linkage {
                    joint_index: j,
                    source,
                })?;
            cylinder_forces[j] = load.force;
            joint_torques[j] = load.joint_torque_nm;
        }
        let model_torques = self.model.torques(motion);
        let external = joint_torques - model_torques;
        let jacobian = self.arm.operator_jacobian(&motion.q_rad);
        let transpose = jacobian.transpose();
        let inverse = transpose.try_inverse();
        let condition = inverse.map_or(f64::INFINITY, |inv| one_norm(&transpose) * one_norm(&inv));
        let mut flags = ForceFlags::default();
        let unsaturated = match inverse {
            Some(inv) if condition <= self.condition_limit => inv * external,
            _ => {
                flags.damped = true;
                let ratio = if condition.is_finite() {
                    self.condition_limit / condition
                } else {
                    0.0
                };
                let lambda2 = self.max_damping * self.max_damping * (1.0 - ratio * ratio);
                let damped = jacobian * transpose + SMatrix::<f64, N, N>::identity() * lambda2;
                damped
                    .try_inverse()
                    .map_or_else(SVector::zeros, |inv| inv * (jacobian * external))
            }
        };
        let mut force = [0.0; N];
        for k in 0..N {
            force[k] = unsaturated[k].clamp(-self.saturation[k], self.saturation[k]);
            flags.saturated |= force[k] != unsaturated[k];
        }
        Ok(EndpointForce {
            cylinder_forces,
            joint_torques_nm: joint_torques.into(),
            model_torques_nm: model_torques.into(),
            force,
            unsaturated_force: unsaturated.into(),
            condition,
            flags,
        })
    }
}

/// Largest absolute column sum.
fn one_norm<const N: usize>(m: &SMatrix<f64, N, N>) -> f64 {
    (0..N)
        .map(|c| m.column(c).iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}
