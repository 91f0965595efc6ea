//! The force-reflecting resolved-motion controller (thesis fig 5.30): joystick pose →
//! endpoint rate (or position) → integrated target → closed-form IK → joint set-points;
//! pressures + joints → endpoint force → each joystick axis's law.
//!
//! `Controller::step` is a pure function of its inputs and state (same inputs, same bits),
//! allocates nothing, and runs at any fixed rate.

#![allow(
    clippy::needless_range_loop,
    reason = "task coordinates, rates, commands and drives are indexed together"
)]

mod motion;
mod oscillation;
mod reflection;
mod task;

pub use motion::{CONTACT_LEAD_M, CONTACT_LEAD_RAD, SOFT_STOP_ARRIVED_RAD, SOFT_STOP_S};
pub use oscillation::OscillationMonitor;
pub use reflection::{AxisReflection, AxisSignals, ReflectionGains, ReflectionMode};
pub use task::{Approach1, Approach2, TaskSpace};

use crate::analysis::{AxisCertificate, HandModel, certify_axis};
use crate::dynamics::{JointMotion, LoadModel, StateVariableFilter};
use crate::estimation::{EndpointForce, ForceEstimator};
use crate::kinematics::{OperatorJacobian, wrapped_difference};
use crate::machine::{AxisGains, DetentAxis, Machine};
use crate::master::{AxisLaw, MasterCommand, MasterState};

/// Rate or position control of the task coordinates (thesis 6.2); `rate`, `position` in
/// files and requests.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ControlMode {
    /// Handle displacement beyond the deadband → task rate.
    Rate,
    /// Handle displacement → task offset from where position mode began.
    Position,
}

impl ControlMode {
    /// Its name in files and requests.
    pub fn name(self) -> &'static str {
        match self {
            Self::Rate => "rate",
            Self::Position => "position",
        }
    }
}

/// One task coordinate driven by one joystick axis.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Drive {
    joystick_axis: usize,
    full_scale_rate: f64,
}

/// Why a gain change was refused: it breaks (4.14).
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[error(
    "axis {axis}: B² − 4·M·K_max would be {margin:.1} alone and {margin_with_hand:.1} with the hand; \
     K_max up to {largest_certified_k_max:.1} keeps the stiffness feedback certified (4.14)"
)]
pub struct GainRefused {
    /// Joystick axis index.
    pub axis: usize,
    /// Margin of the master alone.
    pub margin: f64,
    /// Margin with the hand model.
    pub margin_with_hand: f64,
    /// The largest certified K_max for this damping.
    pub largest_certified_k_max: f64,
}

/// Inputs of one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inputs<const N: usize> {
    /// Measured joint angles, rad.
    pub joints_rad: [f64; N],
    /// Measured `[head, rod]` pressures per joint (ports A, B for the swing), Pa.
    pub pressures_pa: [[f64; 2]; N],
    /// The joystick.
    pub joystick: MasterState,
    /// The operator holds the deadman / the session is enabled.
    pub enabled: bool,
}

/// What the controller noticed this tick.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Flags {
    /// The target met the workspace boundary and slid along it (or stopped).
    pub at_boundary: bool,
    /// A joint-rate limit slowed the motion.
    pub rate_limited: bool,
    /// In contact, the target was held within [`CONTACT_LEAD_M`] (or [`CONTACT_LEAD_RAD`]) of
    /// the tool along a coordinate it pushes into (rate control's anti-windup).
    pub held_at_contact: bool,
    /// Not enabled: the target is coming to a smooth halt (or held).
    pub halted: bool,
    /// No force estimate this tick (bad sensor values or a linkage dead centre); the last one
    /// is held.
    pub force_unavailable: bool,
    /// The force inversion was damped near a singularity.
    pub force_damped: bool,
    /// A force component was saturated.
    pub force_saturated: bool,
    /// Some mapped axis's gains break (4.14).
    pub uncertified: bool,
    /// Non-finite joints or joystick input: ignored this tick.
    pub invalid_input: bool,
    /// Some axis's reflected force oscillates (two whole cycles within 10 s, see
    /// [`OscillationMonitor`]): the force loop is unstable. Holds until
    /// [`Controller::clear_oscillation`].
    pub oscillating: bool,
}

/// Outputs of one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outputs<const N: usize> {
    /// Joint set-points for the machine's joint controllers, rad.
    pub joint_setpoints_rad: [f64; N],
    /// The task target, in the task space's coordinates.
    pub target: [f64; N],
    /// The commanded task rate.
    pub target_rate: [f64; N],
    /// Each joystick axis's law (stiffness or force command).
    pub master: MasterCommand,
    /// The endpoint force (the last valid one if this tick had none), in the operator
    /// coordinates of the machine's axis map (for the feller-buncher those of approach 1,
    /// whichever approach commands the motion).
    pub force: Option<EndpointForce<N>>,
    /// Control mode.
    pub mode: ControlMode,
    /// Flags.
    pub flags: Flags,
}

/// Controller settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControllerConfig {
    /// Rate or position control.
    pub mode: ControlMode,
    /// Reflection mode of each joystick axis.
    pub reflection: [ReflectionMode; 6],
    /// Seconds for a task rate to ramp between zero and full scale (smooth start and halt).
    pub ramp_s: f64,
    /// The hand model the certificate includes.
    pub hand: HandModel,
    /// Rate control's anti-windup in contact ([`Flags::held_at_contact`]): off by default,
    /// because with it the thesis's comparisons no longer hold (docs/safety.md).
    pub hold_at_contact: bool,
    /// Every axis's direct-force gain K_f, hand N per tool N (or N·m per N·m), kept through
    /// gain changes (a scenario's `force_gain`); `None`: each axis's from its gains
    /// ([`ReflectionGains::for_axis`]).
    pub force_gain: Option<f64>,
}

impl Default for ControllerConfig {
    /// Rate control with stiffness feedback on every axis, a 0.25 s ramp, the default hand, no
    /// hold at contact.
    fn default() -> Self {
        Self {
            mode: ControlMode::Rate,
            reflection: [ReflectionMode::Stiffness; 6],
            ramp_s: 0.25,
            hand: HandModel::default(),
            hold_at_contact: false,
            force_gain: None,
        }
    }
}

/// Flotor mass (translation axes, kg) or principal inertia (rotation axes, kg·m²) of
/// joystick axis `a` (in [`crate::machine::JOYSTICK_AXES`] order).
pub fn flotor_inertia(joystick: &crate::machine::Joystick, a: usize) -> f64 {
    if a < 3 {
        joystick.flotor_mass_kg
    } else {
        joystick.flotor_inertia_kg_m2[(a - 3).min(2)]
    }
}

/// The hand's `(mass, damping, stiffness)` on joystick axis `a`.
pub fn hand_on_axis(h: &HandModel, a: usize) -> (f64, f64, f64) {
    if a < 3 {
        (h.mass_kg, h.damping_n_s_per_m, h.stiffness_n_per_m)
    } else {
        (
            h.inertia_kg_m2,
            h.damping_nm_s_per_rad,
            h.stiffness_nm_per_rad,
        )
    }
}

/// The certificate (4.14) of joystick axis `a` with `gains`: `B² − 4·M·K_max > 0`, alone
/// and with `hand` — what [`Controller::set_gains`] checks.
pub fn certify_gains(
    joystick: &crate::machine::Joystick,
    hand: &HandModel,
    a: usize,
    gains: &AxisGains,
) -> AxisCertificate {
    certify_axis(
        flotor_inertia(joystick, a),
        gains.kd,
        gains.kp_max,
        hand_on_axis(hand, a),
    )
}

/// The controller for an N-joint machine with task space T and operator Jacobian A.
pub struct Controller<const N: usize, T, A> {
    task: T,
    estimator: ForceEstimator<N, A>,
    config: ControllerConfig,
    drives: [Option<Drive>; N],
    axis_of_task: [Option<usize>; 6],
    gains: [AxisGains; 6],
    detent: Option<[DetentAxis; 6]>,
    ranges: [f64; 6],
    inertia: [f64; 6],
    reflections: [AxisReflection; 6],
    oscillation: [OscillationMonitor; 6],
    /// Full-scale task rate of each joystick axis's coordinate (1 where none).
    axis_rates: [f64; 6],
    certificates: [AxisCertificate; 6],
    max_rates: [f64; N],
    setpoints: [f64; N],
    target: [f64; N],
    rate: [f64; N],
    reference: [f64; N],
    previous_actual: Option<[f64; N]>,
    last_force: Option<EndpointForce<N>>,
    /// Where each operator coordinate last touched a contact ([`Self::hold_at_contact`]).
    touched_at: [Option<f64>; N],
    /// The joints through the estimate's filter: angle, rate and acceleration in one phase.
    joint_filters: [StateVariableFilter; N],
    /// Each actuator's two pressures through the same filter (from the first finite reading).
    pressure_filters: Option<[[StateVariableFilter; 2]; N]>,
}

/// Corner of the force estimate's filter `H(s) = ω²/(s + ω)²` on the joints and the pressures,
/// rad/s (about 3.2 Hz): the dynamic model's rates and accelerations and the torques from the
/// pressures come out in one phase, the estimate about 2/ω = 100 ms late (a higher corner lets
/// the resolvers' steps, differenced twice, through as force: docs/simulator.md).
const ESTIMATE_FILTER_RAD_PER_S: f64 = 20.0;

impl<const N: usize, T: TaskSpace<N>, A: OperatorJacobian<N>> Controller<N, T, A> {
    /// A controller for `machine` starting at the measured `joints_rad`, with the task space
    /// `task`, the operator Jacobian `arm` and the free-motion `model` of the force
    /// estimate. `None` if the machine's description does not fit N joints, or the joints
    /// have no task coordinates.
    pub fn new(
        machine: &Machine,
        task: T,
        arm: A,
        model: Box<dyn LoadModel<N>>,
        config: ControllerConfig,
        joints_rad: [f64; N],
    ) -> Option<Self> {
        let estimator = ForceEstimator::new(machine, arm, model)?;
        let coordinates = machine.task_coordinates();
        let mut drives = [None; N];
        let mut axis_of_task = [None; 6];
        for (k, coordinate) in coordinates.iter().enumerate() {
            let mapping = machine.axis_map.iter().find(|m| m.task == *coordinate)?;
            *drives.get_mut(k)? = Some(Drive {
                joystick_axis: mapping.joystick_axis,
                full_scale_rate: mapping.full_scale_rate,
            });
            axis_of_task[mapping.joystick_axis] = Some(k);
        }
        let joystick = &machine.joystick;
        let ranges = std::array::from_fn(|a| {
            if a < 3 {
                joystick.translation_range_m
            } else {
                joystick.rotation_range_rad
            }
        });
        let inertia = std::array::from_fn(|a| flotor_inertia(joystick, a));
        let saturation = estimator.saturation();
        let limits: [(f64, f64); 6] = std::array::from_fn(|a| {
            axis_of_task[a]
                .and_then(|k| Some((saturation[k], drives[k]?.full_scale_rate)))
                .unwrap_or((machine.force_saturation[a], 1.0))
        });
        let reflections = std::array::from_fn(|a| {
            let (sat, rate) = limits[a];
            AxisReflection::new(
                config.reflection[a],
                ReflectionGains::for_axis(&joystick.gains[a], sat, ranges[a], rate)
                    .with_force_gain(config.force_gain),
                sat,
            )
        });
        let axis_rates = limits.map(|(_, rate)| rate);
        let max_rates = std::array::from_fn(|j| {
            machine
                .joints
                .get(j)
                .map_or(0.0, |joint| joint.max_rate_rad_per_s)
        });
        let target = task.task_of(&joints_rad).ok()?;
        let mut controller = Self {
            task,
            estimator,
            config,
            drives,
            axis_of_task,
            gains: joystick.gains,
            detent: joystick.detent,
            ranges,
            inertia,
            reflections,
            oscillation: [OscillationMonitor::default(); 6],
            axis_rates,
            certificates: [certify_axis(1.0, 1.0, 0.0, (0.0, 0.0, 0.0)); 6],
            max_rates,
            setpoints: joints_rad,
            target,
            rate: [0.0; N],
            reference: target,
            previous_actual: None,
            last_force: None,
            touched_at: [None; N],
            joint_filters: joints_rad
                .map(|q| StateVariableFilter::at_rest(q, ESTIMATE_FILTER_RAD_PER_S)),
            pressure_filters: None,
        };
        controller.recertify();
        Some(controller)
    }

    fn hand_axis(&self, a: usize) -> (f64, f64, f64) {
        hand_on_axis(&self.config.hand, a)
    }

    fn recertify(&mut self) {
        for a in 0..6 {
            self.certificates[a] = certify_axis(
                self.inertia[a],
                self.gains[a].kd,
                self.gains[a].kp_max,
                self.hand_axis(a),
            );
        }
    }

    /// Each joystick axis's gains as set (K_max, K_nom, K_min, K_d, deadband).
    pub fn gains(&self) -> &[AxisGains; 6] {
        &self.gains
    }

    /// The live certificate (4.14) of each joystick axis.
    pub fn certificates(&self) -> &[AxisCertificate; 6] {
        &self.certificates
    }

    /// Changes an axis's gains. Refused when the result breaks (4.14) unless `force`.
    pub fn set_gains(
        &mut self,
        axis: usize,
        gains: AxisGains,
        force: bool,
    ) -> Result<(), GainRefused> {
        if axis >= 6 {
            return Err(GainRefused {
                axis,
                margin: f64::NAN,
                margin_with_hand: f64::NAN,
                largest_certified_k_max: 0.0,
            });
        }
        let c = certify_axis(
            self.inertia[axis],
            gains.kd,
            gains.kp_max,
            self.hand_axis(axis),
        );
        if !c.certified && !force {
            return Err(GainRefused {
                axis,
                margin: c.margin,
                margin_with_hand: c.margin_with_hand,
                largest_certified_k_max: c.largest_certified_k_max,
            });
        }
        self.gains[axis] = gains;
        // The reflection gains derive from K_nom and K_max (4.1, 3.33): refresh them too.
        let reflection = &mut self.reflections[axis];
        reflection.gains = ReflectionGains::for_axis(
            &gains,
            reflection.saturation(),
            self.ranges[axis],
            self.axis_rates[axis],
        )
        .with_force_gain(self.config.force_gain);
        self.recertify();
        Ok(())
    }

    /// Switches rate/position control; position control starts from the current target.
    pub fn set_mode(&mut self, mode: ControlMode) {
        if mode != self.config.mode {
            self.config.mode = mode;
            self.reference = self.target;
            self.rate = [0.0; N];
        }
    }

    /// Switches one axis's reflection mode.
    pub fn set_reflection(&mut self, axis: usize, mode: ReflectionMode) {
        if let Some(r) = self.reflections.get_mut(axis) {
            r.set_mode(mode);
            self.config.reflection[axis] = mode;
            self.oscillation[axis] = OscillationMonitor::default();
        }
    }

    /// Forgets every axis's oscillation (the operator enables again after the halt).
    pub fn clear_oscillation(&mut self) {
        self.oscillation = [OscillationMonitor::default(); 6];
    }

    /// Starts again from the measured `joints_rad` (after an e-stop, a link fault or a pause):
    /// set-points, target and position-mode reference there, rates zero, so nothing jumps.
    /// `false` (and nothing changed) if the joints have no task coordinates.
    pub fn reseed(&mut self, joints_rad: &[f64; N]) -> bool {
        let Ok(target) = self.task.task_of(joints_rad) else {
            return false;
        };
        self.setpoints = *joints_rad;
        self.target = target;
        self.reference = target;
        self.rate = [0.0; N];
        self.previous_actual = None;
        self.touched_at = [None; N];
        self.joint_filters =
            joints_rad.map(|q| StateVariableFilter::at_rest(q, ESTIMATE_FILTER_RAD_PER_S));
        true
    }

    /// The reflection state of an axis (for the identified impedance, say).
    pub fn reflection(&self, axis: usize) -> Option<&AxisReflection> {
        self.reflections.get(axis)
    }

    /// A joint torque as force per operator coordinate, `F = J⁻ᵀ·τ` (3.8): the coordinates
    /// the estimate and the joystick use (to set a known force beside the estimate).
    pub fn operator_force(&self, q_rad: &[f64; N], joint_torque: &[f64; N]) -> [f64; N] {
        self.estimator.operator_force(q_rad, joint_torque)
    }

    /// Swaps the force estimate's free-motion model (static or dynamic, described or
    /// identified).
    pub fn set_load_model(&mut self, model: Box<dyn LoadModel<N>>) {
        self.estimator.set_model(model);
    }

    /// Exchanges the force estimate's free-motion model with `other`, allocating nothing
    /// (what a live switch does in the loop).
    pub fn swap_load_model(&mut self, other: &mut Box<dyn LoadModel<N>>) {
        self.estimator.swap_model(other);
    }

    fn difference(&self, k: usize, a: f64, b: f64) -> f64 {
        if self.task.is_angle(k) {
            wrapped_difference(a, b)
        } else {
            a - b
        }
    }

    /// One tick of `dt_s` seconds.
    pub fn step(&mut self, inputs: &Inputs<N>, dt_s: f64) -> Outputs<N> {
        let mut flags = Flags {
            uncertified: self.uncertified(),
            ..Flags::default()
        };
        let valid = dt_s.is_finite()
            && dt_s > 0.0
            && inputs.joints_rad.iter().all(|v| v.is_finite())
            && inputs
                .joystick
                .pose
                .iter()
                .chain(&inputs.joystick.velocity)
                .all(|v| v.is_finite());
        if !valid {
            flags.invalid_input = true;
            flags.halted = true;
            flags.oscillating = self.oscillation.iter().any(OscillationMonitor::oscillating);
            return self.outputs(self.centring(), flags);
        }
        let actual = self.task.task_of(&inputs.joints_rad).ok();
        let actual_rate: [f64; N] = match (actual, self.previous_actual) {
            (Some(now), Some(before)) => {
                std::array::from_fn(|k| self.difference(k, now[k], before[k]) / dt_s)
            }
            _ => [0.0; N],
        };
        self.previous_actual = actual;
        self.update_force(inputs, dt_s, &mut flags);
        self.move_target(inputs, dt_s, &mut flags);
        if self.config.mode == ControlMode::Rate && self.config.hold_at_contact {
            flags.held_at_contact = self.hold_at_contact(&inputs.joints_rad, actual, dt_s);
        }
        let master = self.master_command(inputs, actual, &actual_rate, dt_s);
        for (a, law) in master.axes.iter().enumerate() {
            let full_deflection = self.gains[a].kp_nom * self.ranges[a];
            flags.oscillating |= self.oscillation[a].observe(law.offset, full_deflection, dt_s);
        }
        self.outputs(master, flags)
    }

    fn uncertified(&self) -> bool {
        self.axis_of_task
            .iter()
            .zip(&self.certificates)
            .any(|(mapped, c)| mapped.is_some() && !c.certified)
    }

    fn outputs(&self, master: MasterCommand, flags: Flags) -> Outputs<N> {
        Outputs {
            joint_setpoints_rad: self.setpoints,
            target: self.target,
            target_rate: self.rate,
            master,
            force: self.last_force,
            mode: self.config.mode,
            flags,
        }
    }

    /// The endpoint force from the measured joints and pressures. A model that uses q̇ and q̈
    /// gets them, the angles and the pressures through one filter
    /// ([`ESTIMATE_FILTER_RAD_PER_S`]) so that motion and torques stay in phase; a static one
    /// gets the measurements as they are (no lag). The filters run either way, so that a switch
    /// of model starts from settled ones. A non-finite pressure leaves the filter as it was and
    /// the estimate unavailable.
    fn update_force(&mut self, inputs: &Inputs<N>, dt_s: f64, flags: &mut Flags) {
        for (f, q) in self.joint_filters.iter_mut().zip(&inputs.joints_rad) {
            f.step_error(wrapped_difference(*q, f.value()), dt_s);
        }
        let finite = inputs.pressures_pa.iter().flatten().all(|p| p.is_finite());
        if finite {
            let filters = self.pressure_filters.get_or_insert_with(|| {
                inputs
                    .pressures_pa
                    .map(|p| p.map(|p| StateVariableFilter::at_rest(p, ESTIMATE_FILTER_RAD_PER_S)))
            });
            for (pair, measured) in filters.iter_mut().zip(&inputs.pressures_pa) {
                for (f, p) in pair.iter_mut().zip(measured) {
                    f.step(*p, dt_s);
                }
            }
        }
        let (motion, pressures) = match (&self.pressure_filters, finite) {
            (Some(filters), true) if self.estimator.model_uses_motion() => (
                JointMotion {
                    q_rad: self.joint_filters.map(|f| f.value()),
                    qd_rad_per_s: self.joint_filters.map(|f| f.rate()),
                    qdd_rad_per_s2: self.joint_filters.map(|f| f.accel()),
                },
                filters.map(|pair| pair.map(|f| f.value())),
            ),
            _ => (JointMotion::at_rest(inputs.joints_rad), inputs.pressures_pa),
        };
        match self.estimator.estimate(&motion, &pressures) {
            Ok(force) => {
                flags.force_damped = force.flags.damped;
                flags.force_saturated = force.flags.saturated;
                self.last_force = Some(force);
            }
            Err(_) => flags.force_unavailable = true,
        }
    }

    /// Nominal centring on every axis.
    fn centring(&self) -> MasterCommand {
        MasterCommand {
            axes: std::array::from_fn(|a| AxisLaw {
                stiffness: self.gains[a].kp_nom,
                damping: self.gains[a].kd,
                offset: 0.0,
                detent: None,
            }),
        }
    }

    fn master_command(
        &mut self,
        inputs: &Inputs<N>,
        actual: Option<[f64; N]>,
        actual_rate: &[f64; N],
        dt_s: f64,
    ) -> MasterCommand {
        let mut command = self.centring();
        for a in 0..6 {
            let Some(k) = self.axis_of_task[a] else {
                continue;
            };
            let signals = AxisSignals {
                force: self.last_force.map_or(0.0, |f| f.force[k]),
                handle: (inputs.joystick.pose[a], inputs.joystick.velocity[a]),
                commanded: (self.target[k], self.rate[k]),
                actual: (actual.map_or(self.target[k], |t| t[k]), actual_rate[k]),
            };
            let detent = self.detent.as_ref().map(|d| &d[a]);
            command.axes[a] = self.reflections[a].law(&self.gains[a], detent, &signals, dt_s);
        }
        command
    }
}
