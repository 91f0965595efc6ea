//! Typed kinematic errors: every failure carries its numbers, none allocates.

/// Why forward or inverse kinematics gave no answer.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum KinematicsError {
    /// The target lies outside the reachable workspace.
    #[error("unreachable: {quantity} is {value_m:.6} m, reachable {min_m:.6} m to {max_m:.6} m")]
    Unreachable {
        /// What distance is out of range.
        quantity: &'static str,
        /// Its value for this target, m.
        value_m: f64,
        /// Smallest reachable value, m.
        min_m: f64,
        /// Largest reachable value, m.
        max_m: f64,
    },
    /// Every geometric solution puts some joint outside its limits. The numbers are those of
    /// the candidate that violates its limits least.
    #[error(
        "outside joint limits: joint {joint_index} would be {value_rad:.6} rad \
         ({:.3}°), limits {min_rad:.6} to {max_rad:.6} rad",
        value_rad.to_degrees()
    )]
    JointLimits {
        /// Index of the offending joint, from 0.
        joint_index: usize,
        /// The angle it would need, rad.
        value_rad: f64,
        /// Its lower limit, rad.
        min_rad: f64,
        /// Its upper limit, rad.
        max_rad: f64,
    },
    /// The target does not determine the joints: on or behind the swing axis, or an
    /// orientation that leaves a joint free.
    #[error("ambiguous: {reason}")]
    Ambiguous {
        /// Which degeneracy.
        reason: &'static str,
    },
    /// A NaN, an infinity or a zero direction in the input.
    #[error("invalid input: {what}")]
    InvalidInput {
        /// Which input.
        what: &'static str,
    },
}

impl KinematicsError {
    /// The stable machine-readable kind: `unreachable`, `joint_limits`, `ambiguous` or
    /// `invalid_input`.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Unreachable { .. } => "unreachable",
            Self::JointLimits { .. } => "joint_limits",
            Self::Ambiguous { .. } => "ambiguous",
            Self::InvalidInput { .. } => "invalid_input",
        }
    }
}

/// `Ok(())` when every value is finite, else [`KinematicsError::InvalidInput`].
pub(crate) fn require_finite(values: &[f64], what: &'static str) -> Result<(), KinematicsError> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(KinematicsError::InvalidInput { what })
    }
}

/// Largest seed angle the selector accepts, rad (about 1600 turns): beyond it the spacing of
/// f64 values would cost the returned angles precision.
pub(crate) const MAX_SEED_RAD: f64 = 1e4;

/// `Ok(())` when every seed angle is finite and within ±[`MAX_SEED_RAD`].
pub(crate) fn require_seed(seed_rad: &[f64]) -> Result<(), KinematicsError> {
    if seed_rad.iter().all(|v| v.abs() <= MAX_SEED_RAD) {
        Ok(())
    } else {
        Err(KinematicsError::InvalidInput {
            what: "seed joint angles must be finite and within ±10 000 rad",
        })
    }
}
