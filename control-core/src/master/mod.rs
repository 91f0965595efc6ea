//! The master: the six-axis maglev joystick (thesis 5.1) behind one interface, so the
//! simulated flotor here and a hardware joystick later are driven alike.
//!
//! Axes, in [`crate::machine::JOYSTICK_AXES`] order: x, y, z — the handle's displacement from
//! the centre, m — and rx, ry, rz — its rotation vector, rad (within ±7° it differs from the
//! thesis's 2β, twice the quaternion's vector part (5.6, 5.9), by under 0.1 %). The controller commands each
//! axis's force law: a spring (optionally the detent of fig 6.51), a damper and a force
//! offset; the joystick's local RCC controller realises it about the handle.

mod maglev;

pub use maglev::{CoilMap, MaglevJoystick, MaglevParams};

/// What the joystick reports.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MasterState {
    /// Handle pose per axis (m, rad), as the sensors resolve it.
    pub pose: [f64; 6],
    /// Handle velocity per axis (m/s, rad/s).
    pub velocity: [f64; 6],
}

/// The restoring law of one axis: `F = −spring(x) − damping·ẋ + offset`, with
/// `spring(x) = stiffness·x` inside the deadband and, with a detent (fig 6.51),
/// `sgn x·(stiffness·d − drop + outer_stiffness·(|x| − d))` outside it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisLaw {
    /// Spring rate inside the deadband (and everywhere without a detent), N/m or N·m/rad.
    pub stiffness: f64,
    /// Damping, N·s/m or N·m·s/rad.
    pub damping: f64,
    /// Constant force or torque added, N or N·m (direct force feedback and the like).
    pub offset: f64,
    /// The detent: deadband half-width d, the force drop at its edge, the outer slope.
    pub detent: Option<Detent>,
}

/// Fig 6.51's two slopes with a drop at the deadband edge.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detent {
    /// Deadband half-width d, m or rad.
    pub deadband: f64,
    /// Force drop at the edge, N or N·m.
    pub force_drop: f64,
    /// Slope outside the deadband, N/m or N·m/rad.
    pub outer_stiffness: f64,
}

impl AxisLaw {
    /// The restoring force or torque at displacement `x` and velocity `v`.
    pub fn force(&self, x: f64, v: f64) -> f64 {
        let spring = match self.detent {
            Some(d) if x.abs() > d.deadband => {
                x.signum()
                    * (self.stiffness * d.deadband - d.force_drop
                        + d.outer_stiffness * (x.abs() - d.deadband))
            }
            _ => self.stiffness * x,
        };
        -spring - self.damping * v + self.offset
    }
}

/// The commanded law of every axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MasterCommand {
    /// Per axis, in joystick-axis order.
    pub axes: [AxisLaw; 6],
}

/// What the operator's hand does to the handle: it is a mass–damper–spring
/// ([`crate::analysis::HandModel`]) between the handle and the pose the operator intends,
/// plus any force the operator adds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct HandInput {
    /// The pose the hand's spring pulls towards (m, rad); its spring is zero when released.
    pub intended_pose: [f64; 6],
    /// A force (N) and torque (N·m) the hand adds.
    pub force: [f64; 6],
    /// `false`: the hand has let go (no mass, spring or damper on the handle).
    pub gripping: bool,
}

/// A joystick the controller can drive: the simulation now, hardware later.
pub trait Master {
    /// The latest state.
    fn state(&self) -> MasterState;
    /// Sets the per-axis law the joystick's local controller realises from now on.
    fn command(&mut self, command: &MasterCommand);
}
