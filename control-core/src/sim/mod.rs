//! The simulated machine (the `sim` backend): rigid multibody arm on an undercarriage that
//! rocks on its tracks, hydraulic actuators on a load-sensing pump, the machine's joint
//! set-point servos, the environment, sensors with faults, the tip-over margin and an energy
//! audit. Pure and deterministic for a seed. The model's equations and sources are in
//! `docs/simulator.md`.
//!
//! Generalised coordinates: the base's `(z, ω_x, ω_y)` ([`base`]) and the joints q. One call
//! to [`MachineSim::step`] covers a control period in substeps of at most 0.5 ms. Each
//! substep takes the bias forces `c(q, q̇, u) = C·v + g` from recursive Newton–Euler on the
//! moving base at its start, and the mass matrix (and its inverse, by the Schur complement of
//! the joints' block) as last computed, recomputed whenever a joint or the base has turned
//! 0.5 mrad since; it integrates the pump, servos, spools, chamber pressures, stops, tracks,
//! contact and the bodies (semi-implicit Euler, linearly implicit pressures).

#![allow(
    clippy::needless_range_loop,
    reason = "joints, actuators, rates and set-points are indexed together"
)]

mod base;
mod energy;
mod environment;
mod events;
mod hydraulic;
mod operator;
mod pump;
mod sensors;
mod stability;
mod whole_body;

use whole_body::MassInverse;

pub use base::{Base, BaseState, BaseTilt, Support};
pub use energy::EnergyAudit;
pub use environment::{
    Contact, Environment, GRAB_FORCE_N, GRAB_SPEED_M_PER_S, Ground, Load, Rock, Tree, TreeState,
    WorldEvent,
};
pub use events::MachineEvent;
pub use hydraulic::{ActuatorOutput, ActuatorState, HydraulicActuator, Stroke, StrokeEnd};
pub use operator::{Grip, ScriptedHand, Trainee};
pub use pump::{PumpLimit, PumpState, Supply};
pub use sensors::{Channel, Fault, FaultKind, Rng, Sensors};
pub use stability::{TipOver, tip_over, tip_over_at};

use crate::dynamics::{GRAVITY_M_PER_S2, JointMotion, RigidBody};
use crate::hydraulics::LinkageError;
use crate::kinematics::DhChain;
use crate::machine::{HydraulicCircuit, LinkInertia, Machine};
use nalgebra::{IsometryMatrix3, Point3, SMatrix, SVector, Vector2, Vector3};

/// Longest integration substep, s.
pub const MAX_SUBSTEP_S: f64 = 5e-4;
/// Time constant of the low-pass whose excess the servo's pressure feedback acts on, s.
const PRESSURE_FEEDBACK_HIGHPASS_S: f64 = 0.5;
/// The slowest a payload makes the servos' references: half their bandwidth.
const MIN_REFERENCE_SCALE: f64 = 0.5;
/// A track lifting higher than this off the ground is a tip-over, m.
pub const TIP_OVER_LIFT_M: f64 = 0.02;
/// Tilted this far with its centre of mass beyond the footprint, the machine has fallen
/// over (its upper structure would be on the ground; the simulation does not follow the
/// rest of the fall), rad.
pub const FALLEN_TILT_RAD: f64 = 30.0 * std::f64::consts::PI / 180.0;
/// A tip-over clears once every track is back within this of the ground, m.
const TIP_OVER_CLEARED_LIFT_M: f64 = 0.005;
/// A cylinder counts as off its stop once it has backed off this far, m.
const END_STOP_RELEASE_M: f64 = 1e-3;
/// Low side of the chambers holding the arm at the start, Pa.
const START_LOW_SIDE_PA: f64 = 2e6;

/// The true contact at the tool, in the machine's frame C0 (as the estimate sees it).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ContactWrench {
    /// Force on the tool from outside the arm (environment and grab arms), C0, N.
    pub force_n: Vector3<f64>,
    /// Where it acts (the tool point), C0, m.
    pub point_m: Vector3<f64>,
}

/// What happened during a step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepEvents {
    /// A track lifted more than [`TIP_OVER_LIFT_M`] off the ground.
    pub tip_over: bool,
    /// Every track is back on the ground.
    pub tip_over_cleared: bool,
    /// An environment event.
    pub world: Option<WorldEvent>,
    /// Joint index and the stop its cylinder came to press on this step.
    pub end_stop: Option<(usize, StrokeEnd)>,
    /// The machine fell over on this step ([`MachineSim::fallen`]).
    pub fell_over: bool,
}

/// Why the simulation cannot be built or continue.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum SimError {
    /// The description does not have N joints.
    #[error("the machine does not have the expected number of joints")]
    Shape,
    /// A linkage has no answer at the start pose.
    #[error("joint {joint}: {source}")]
    Linkage {
        /// Joint index.
        joint: usize,
        /// Why.
        source: LinkageError,
    },
    /// The mass matrix is singular (bad mass data).
    #[error("the mass matrix is singular")]
    Singular,
}

/// The simulated machine.
pub struct MachineSim<const N: usize> {
    chain: DhChain<N>,
    links: [LinkInertia; N],
    body: RigidBody<N>,
    base: Base,
    actuators: [HydraulicActuator; N],
    /// Each joint's rate limit: the servo's reference never moves faster, rad/s.
    max_rates: [f64; N],
    circuit: HydraulicCircuit,
    /// The world.
    pub environment: Environment,
    /// The transducers.
    pub sensors: Sensors<N>,
    q: [f64; N],
    qd: [f64; N],
    /// The servos' shaped references `(r, ṙ)` ([`crate::machine::ValveDrive::servo_reference_rad_per_s`]).
    reference: [(f64, f64); N],
    /// The scale of every servo reference's bandwidth for the payload the arm carries
    /// ([`Self::reference_scale_for_payload`]); 1 unloaded.
    reference_scale: f64,
    /// Low-passed load pressure per joint (the servo's pressure feedback is what is above it).
    load_pressure_lowpass_pa: [f64; N],
    time_s: f64,
    mass_inverse: Option<MassInverse<N>>,
    mass_at: ([f64; N], Vector3<f64>),
    contact: ContactWrench,
    tipping: bool,
    margin: TipOver,
    pump: PumpState,
    audit: EnergyAudit,
    at_stop: [Option<StrokeEnd>; N],
    /// Every actuator's stroke at the joints as they are.
    strokes_now: [Stroke; N],
    /// The chain's frames at the joints as they are.
    frames_now: [IsometryMatrix3<f64>; N],
    payload_kg: f64,
    /// The machine has fallen over: everything stands still from then on.
    fallen: bool,
    /// The base's tilt at the end of the last step (the base moves only in steps).
    tilt: BaseTilt,
}

impl<const N: usize> MachineSim<N> {
    /// The machine at rest at `q_rad`, its chambers holding the arm against gravity (low
    /// sides at 2 MPa) and its tracks settled under its weight.
    pub fn new(
        machine: &Machine,
        chain: DhChain<N>,
        q_rad: [f64; N],
        environment: Environment,
        sensors: Sensors<N>,
    ) -> Result<Self, SimError> {
        let links: [LinkInertia; N] = machine
            .links
            .clone()
            .try_into()
            .map_err(|_| SimError::Shape)?;
        if machine.actuators.len() != N || machine.drives.len() != N || machine.joints.len() != N {
            return Err(SimError::Shape);
        }
        let body = RigidBody::from_links(chain, &links);
        let actuators: [HydraulicActuator; N] = std::array::from_fn(|j| {
            HydraulicActuator::new(
                &machine.actuators[j],
                machine.drives[j],
                machine.hydraulics,
                START_LOW_SIDE_PA,
            )
        });
        let mut sim = Self {
            chain,
            links,
            body,
            base: Base::new(machine.undercarriage),
            actuators,
            max_rates: std::array::from_fn(|j| machine.joints[j].max_rate_rad_per_s),
            circuit: machine.hydraulics,
            environment,
            sensors,
            q: q_rad,
            qd: [0.0; N],
            reference: q_rad.map(|q| (q, 0.0)),
            reference_scale: 1.0,
            load_pressure_lowpass_pa: [0.0; N],
            time_s: 0.0,
            mass_inverse: None,
            mass_at: (q_rad, Vector3::zeros()),
            contact: ContactWrench::default(),
            tipping: false,
            margin: TipOver {
                centre_of_pressure_m: [0.0, 0.0],
                margin_m: 0.0,
            },
            pump: PumpState::default(),
            audit: EnergyAudit::default(),
            at_stop: [None; N],
            strokes_now: [Stroke {
                stroke_m: 0.0,
                ratio: 0.0,
            }; N],
            frames_now: chain.frames(&q_rad),
            payload_kg: 0.0,
            fallen: false,
            tilt: BaseTilt::default(),
        };
        sim.strokes_now = sim.strokes()?;
        sim.frames_now = sim.chain.frames(&sim.q);
        sim.settle()?;
        sim.tilt = sim.base.tilt();
        sim.contact.point_m = sim.tool_point();
        sim.margin = sim.tip_over_now();
        let _ = sim.book_state();
        Ok(sim)
    }

    /// Holds the arm where it is (the chambers' pressures balance gravity through the
    /// linkages) and sets the base where its tracks carry the machine's weight.
    fn settle(&mut self) -> Result<(), SimError> {
        let gravity = self.body.torques(&JointMotion::at_rest(self.q));
        for (j, actuator) in self.actuators.iter_mut().enumerate() {
            actuator
                .balance(self.q[j], gravity[j], START_LOW_SIDE_PA)
                .map_err(|source| SimError::Linkage { joint: j, source })?;
        }
        self.load_pressure_lowpass_pa =
            std::array::from_fn(|j| self.actuators[j].load_pressure_pa());
        let (force, moment) = self.weight_about_base();
        self.base.settle(-force.z, &moment);
        self.mass_inverse = None;
        Ok(())
    }

    /// The weight of everything on the tracks (N, W) and its moment about O.
    fn weight_about_base(&self) -> (Vector3<f64>, Vector3<f64>) {
        let frames = self.frames_now;
        let (mut force, mut moment) = (Vector3::zeros(), Vector3::zeros());
        let mut add = |mass: f64, p_c0: Vector3<f64>| {
            let f = Vector3::new(0.0, 0.0, -mass * GRAVITY_M_PER_S2);
            force += f;
            moment += self.base.from_origin_w(&p_c0).cross(&f);
        };
        for (frame, link) in frames.iter().zip(&self.body.links) {
            if link.mass_kg > 0.0 {
                add(
                    link.mass_kg,
                    (frame * Point3::from(link.first_moment_kg_m / link.mass_kg)).coords,
                );
            }
        }
        let u = &self.base.undercarriage;
        add(u.mass_kg, u.com_in_base_m);
        (force, moment)
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// True joint angles, rad.
    pub fn joints_rad(&self) -> &[f64; N] {
        &self.q
    }

    /// True joint rates, rad/s.
    pub fn joint_rates(&self) -> &[f64; N] {
        &self.qd
    }

    /// True chamber pressures `[head, rod]` (ports A, B), Pa.
    pub fn pressures_pa(&self) -> [[f64; 2]; N] {
        std::array::from_fn(|j| {
            [
                self.actuators[j].state.pressure_a_pa,
                self.actuators[j].state.pressure_b_pa,
            ]
        })
    }

    /// Spool positions, −1 … 1.
    pub fn spools(&self) -> [f64; N] {
        std::array::from_fn(|j| self.actuators[j].state.spool)
    }

    /// The pump's working point over the last substep.
    pub fn pump(&self) -> &PumpState {
        &self.pump
    }

    /// The energy books so far.
    pub fn energy(&self) -> &EnergyAudit {
        &self.audit
    }

    /// The base's tilt and the tracks' lift.
    pub fn base_tilt(&self) -> BaseTilt {
        self.tilt
    }

    /// The base's pose.
    pub fn base_state(&self) -> &BaseState {
        &self.base.state
    }

    /// Which cylinders press on a stop.
    pub fn at_stop(&self) -> &[Option<StrokeEnd>; N] {
        &self.at_stop
    }

    /// [`Self::at_stop`] as a signal: −1 retracted, 1 extended, 0 free.
    pub fn at_stop_signal(&self) -> [f64; N] {
        self.at_stop.map(|s| match s {
            None => 0.0,
            Some(StrokeEnd::Retracted) => -1.0,
            Some(StrokeEnd::Extended) => 1.0,
        })
    }

    /// The true contact wrench, C0.
    pub fn contact(&self) -> &ContactWrench {
        &self.contact
    }

    /// The tip-over margin now (static, in C0).
    pub fn tip_over(&self) -> &TipOver {
        &self.margin
    }

    /// The machine has fallen over ([`StepEvents::fell_over`]): tilted past
    /// [`FALLEN_TILT_RAD`] with its own centre of mass beyond the footprint's edge. The
    /// simulation does not follow the fall to
    /// the ground: from that step the machine and its world stand still (the motion they
    /// had booked as lost in the ground) and every later step only advances the clock.
    pub fn fallen(&self) -> bool {
        self.fallen
    }

    /// The mass carried at the tool point, kg.
    pub fn payload_kg(&self) -> f64 {
        self.payload_kg
    }

    /// The joint torque the true contact exerts through the tool, `τ = J_vᵀ·(−f)` (the
    /// tool's force on the environment, as the estimate sees it), N·m or N.
    pub fn contact_joint_torque(&self) -> [f64; N] {
        if self.contact.force_n == Vector3::zeros() {
            return [0.0; N];
        }
        let jacobian = self.chain.jacobian(&self.q, &Vector3::zeros());
        let torque = jacobian.fixed_rows::<3>(0).transpose() * (-self.contact.force_n);
        std::array::from_fn(|j| torque[j])
    }

    /// The tool point (bucket tip, or the origin of C5), C0, m.
    pub fn tool_point(&self) -> Vector3<f64> {
        self.frames_now[N - 1].translation.vector
    }

    /// The tool point in the world, m.
    pub fn tool_point_world(&self) -> Vector3<f64> {
        self.base.to_world(&self.tool_point())
    }

    /// What the transducers report now.
    pub fn measure(&mut self) -> ([f64; N], [[f64; 2]; N]) {
        let pressures = self.pressures_pa();
        self.sensors.measure(self.time_s, &self.q, &pressures)
    }

    /// The static margin with the contact and the payload's weight at the tool point.
    fn tip_over_now(&self) -> TipOver {
        let payload_weight_n = Vector3::new(0.0, 0.0, -self.payload_kg * GRAVITY_M_PER_S2);
        tip_over_at(
            &self.frames_now,
            &self.links,
            &self.base.undercarriage,
            &[
                (self.contact.point_m, self.contact.force_n),
                (self.tool_point(), payload_weight_n),
            ],
        )
    }

    /// Carries `mass_kg` at the tool point from now on (a full bucket, a cut tree), booking
    /// the energy it brings or takes as it joins or leaves the machine; before the first step
    /// the machine is settled holding it.
    pub fn set_payload(&mut self, mass_kg: f64) {
        let mass_kg = if mass_kg.is_finite() {
            mass_kg.max(0.0)
        } else {
            0.0
        };
        let change = mass_kg - self.payload_kg;
        if change == 0.0 {
            return;
        }
        let (tool_c0, jacobian, tool) = self.tool_now();
        let velocity = self.tool_velocity_at(&tool_c0, &jacobian);
        self.audit.payload_in_j +=
            change * (GRAVITY_M_PER_S2 * tool.z + 0.5 * velocity.norm_squared());
        self.body.links[N - 1].mass_kg += change;
        self.payload_kg = mass_kg;
        self.mass_inverse = None;
        self.reference_scale = self.reference_scale_for_payload();
        if self.time_s == 0.0 {
            // Loaded before the start: the machine starts at rest holding it.
            let _ = self.settle();
        }
        let _ = self.book_state();
    }

    /// Advances one control period `dt_s` with the joint servos tracking `setpoints_rad`
    /// ([`HydraulicActuator::servo`]).
    pub fn step(&mut self, setpoints_rad: &[f64; N], dt_s: f64) -> Result<StepEvents, SimError> {
        self.advance(Some(setpoints_rad), dt_s)
    }

    /// Advances one period with every valve spool commanded to neutral (an e-stop or a lost
    /// link): the arm stays where its oil holds it; the servos resume from where it is.
    pub fn step_neutral(&mut self, dt_s: f64) -> Result<StepEvents, SimError> {
        self.advance(None, dt_s)
    }

    /// The servos weigh the payload where it is picked up and slow their references with it,
    /// all by one factor so the tool keeps its path: `s = min_j M_jj,empty / M_jj`, the
    /// joint-space inertias without and with the payload at the pose it joins, within
    /// [[`MIN_REFERENCE_SCALE`], 1]. A reference of bandwidth `s·ω` stops a joint moving at
    /// `q̇` with a deceleration `∝ s·ω·q̇`, so the torque that brakes the loaded arm,
    /// `M·s·ω·q̇`, is the empty arm's at the joint the payload weighs on most (less at the
    /// others; more where the floor holds `s` up): the oil in the chambers springs no further
    /// than it does unloaded, and the tool does not run back.
    fn reference_scale_for_payload(&mut self) -> f64 {
        if self.payload_kg <= 0.0 {
            return 1.0;
        }
        let loaded = self.joint_inertias();
        let loaded_mass_kg = self.body.links[N - 1].mass_kg;
        self.body.links[N - 1].mass_kg = loaded_mass_kg - self.payload_kg;
        let unloaded = self.joint_inertias();
        // Restored exactly, not by adding the payload back (which may round).
        self.body.links[N - 1].mass_kg = loaded_mass_kg;
        let ratio = (0..N)
            .filter(|&j| loaded[j] > 0.0 && unloaded[j] > 0.0)
            .map(|j| unloaded[j] / loaded[j])
            .fold(1.0, f64::min);
        ratio.clamp(MIN_REFERENCE_SCALE, 1.0)
    }

    /// Every actuator's stroke at the joints now.
    fn strokes(&self) -> Result<[Stroke; N], SimError> {
        let mut strokes = [Stroke {
            stroke_m: 0.0,
            ratio: 0.0,
        }; N];
        for (j, stroke) in strokes.iter_mut().enumerate() {
            *stroke = self.actuators[j]
                .stroke(self.q[j])
                .map_err(|source| SimError::Linkage { joint: j, source })?;
        }
        Ok(strokes)
    }

    /// The tool in C0, its Jacobian (C0) and the tool in W, from the chain's frames now.
    fn tool_now(&self) -> (Vector3<f64>, SMatrix<f64, 6, N>, Vector3<f64>) {
        let frames = self.chain.frames(&self.q);
        let tool_c0 = frames[N - 1].translation.vector;
        let jacobian = DhChain::jacobian_of_frames(&frames, &Vector3::zeros());
        (tool_c0, jacobian, self.base.to_world(&tool_c0))
    }

    /// The tool's velocity in W at the tool `tool_c0` with the arm's Jacobian (C0).
    fn tool_velocity_at(
        &self,
        tool_c0: &Vector3<f64>,
        jacobian: &SMatrix<f64, 6, N>,
    ) -> Vector3<f64> {
        let v_c0 = jacobian.fixed_rows::<3>(0) * SVector::<f64, N>::from(self.qd);
        let r = self.base.from_origin_w(tool_c0);
        self.base.state.rotation * v_c0 + self.base.point_velocity_w(&r)
    }

    #[allow(
        clippy::too_many_lines,
        reason = "one substep of the whole machine reads best in one piece"
    )]
    fn advance(
        &mut self,
        setpoints_rad: Option<&[f64; N]>,
        dt_s: f64,
    ) -> Result<StepEvents, SimError> {
        let mut events = StepEvents::default();
        let neutral = setpoints_rad.is_none();
        let setpoints_rad = setpoints_rad.copied().unwrap_or(self.q);
        if !(dt_s.is_finite() && dt_s > 0.0) || setpoints_rad.iter().any(|v| !v.is_finite()) {
            return Ok(events);
        }
        if self.fallen {
            self.time_s += dt_s;
            return Ok(events);
        }
        if neutral {
            // Valves shut: the servos will resume from where the joints are.
            self.reference = self.q.map(|q| (q, 0.0));
        }
        let substeps = (dt_s / MAX_SUBSTEP_S).ceil().max(1.0);
        let h = dt_s / substeps;
        let with_world = !self.environment.is_empty();
        let mut strokes = self.strokes_now;
        for substep in 0..substeps as u64 {
            // The bodies at the substep's start: the bias forces at its pose and rates, the
            // mass matrix within its tolerance.
            if substep > 0 {
                self.frames_now = self.chain.frames(&self.q);
            }
            let inverse = self.mass_inverse_within_tolerance()?;
            let (bias_b, bias_q) = self.inverse_dynamics(
                &self.frames_now,
                &self.qd,
                &[0.0; N],
                &self.base.state.velocity,
                &[0.0; 3],
                true,
            );
            let mut torque = -bias_q;
            let mut force_b = -bias_b;
            let outputs: [ActuatorOutput; N] =
                std::array::from_fn(|j| self.actuators[j].output(&strokes[j], self.qd[j]));
            for j in 0..N {
                torque[j] += outputs[j].joint_torque_nm();
            }
            let support = self.base.support();
            force_b += Vector3::from(support.generalised);
            // Contact at the tool (an empty world has none): W forces onto the joints
            // through the arm's Jacobian (C0) and onto the base about O.
            let mut tool_contact = None;
            if with_world {
                let (tool_c0, jacobian, tool_w) = self.tool_now();
                let velocity = self.tool_velocity_at(&tool_c0, &jacobian);
                let contact = self.environment.contact(&tool_w, &velocity);
                let total = contact.total_n();
                let in_c0 = self.base.state.rotation.inverse() * total;
                torque += jacobian.fixed_rows::<3>(0).transpose() * in_c0;
                force_b += Vector3::from(Base::generalised(
                    &self.base.from_origin_w(&tool_c0),
                    &total,
                ));
                self.contact = ContactWrench {
                    force_n: in_c0,
                    point_m: tool_c0,
                };
                tool_contact = Some((contact, jacobian, tool_c0));
            }
            // The servos shape their set-points and read the state at the start of the
            // substep.
            let mut commands = [0.0; N];
            for j in 0..N {
                let load = self.actuators[j].load_pressure_pa();
                self.load_pressure_lowpass_pa[j] +=
                    (load - self.load_pressure_lowpass_pa[j]) * (h / PRESSURE_FEEDBACK_HIGHPASS_S);
                if !neutral {
                    let omega =
                        self.actuators[j].drive().servo_reference_rad_per_s * self.reference_scale;
                    let limit = self.max_rates[j];
                    let (r, rate) = &mut self.reference[j];
                    *rate = (*rate
                        + h * (omega * omega * (setpoints_rad[j] - *r) - 2.0 * omega * *rate))
                        .clamp(-limit, limit);
                    *r += h * *rate;
                    commands[j] = self.actuators[j].servo(
                        *r,
                        *rate,
                        self.q[j],
                        self.qd[j],
                        &strokes[j],
                        self.load_pressure_lowpass_pa[j],
                    );
                }
            }
            let acceleration_b = inverse.bb * force_b + inverse.bq * torque;
            let acceleration_q = inverse.bq.transpose() * force_b + inverse.qq * torque;
            for k in 0..3 {
                self.base.state.velocity[k] += h * acceleration_b[k];
            }
            for j in 0..N {
                self.qd[j] += h * acceleration_q[j];
            }
            // Work of the dissipative forces and of the contact over the substep, at the
            // rates it ends with (the positions move by them).
            for (j, out) in outputs.iter().enumerate() {
                self.audit.friction_loss_j -= out.friction_torque_nm * self.qd[j] * h;
                self.audit.stop_loss_j -= out.stop_damping_torque_nm * self.qd[j] * h;
            }
            let u = Vector3::from(self.base.state.velocity);
            self.audit.support_loss_j -= Vector3::from(support.damping_generalised).dot(&u) * h;
            if let Some((contact, jacobian, tool_c0)) = &tool_contact {
                let velocity = self.tool_velocity_at(tool_c0, jacobian);
                self.audit.environment_in_j += contact.environment_n.dot(&velocity) * h;
                self.audit.grab_in_j += contact.grab_n.dot(&velocity) * h;
            }
            for j in 0..N {
                self.q[j] += h * self.qd[j];
            }
            self.base.advance(h);
            strokes = self.strokes()?;
            // The pump answers the spools' demands; the valves meter its flow.
            let (supply, mut pump) = pump::supply(
                &self.circuit.pump,
                self.actuators
                    .iter()
                    .zip(&commands)
                    .map(|(a, command)| a.demand(*command, h)),
            );
            for j in 0..N {
                pump.flow_m3_per_s += self.actuators[j].advance(
                    commands[j],
                    &strokes[j],
                    self.qd[j],
                    &supply,
                    h,
                    &mut self.audit,
                );
            }
            self.pump = pump;
            if with_world {
                let (tool_c0, jacobian, tool_w) = self.tool_now();
                let velocity = self.tool_velocity_at(&tool_c0, &jacobian);
                if let Some(event) = self.environment.advance(h, &tool_w, &velocity) {
                    events.world = Some(event);
                    if matches!(event, WorldEvent::Cut(_)) {
                        self.set_payload(self.payload_kg + self.environment.carried_kg());
                    }
                }
            }
            self.time_s += h;
        }
        self.frames_now = self.chain.frames(&self.q);
        if !with_world {
            self.contact.point_m = self.frames_now[N - 1].translation.vector;
        }
        self.strokes_now = strokes;
        let outputs = self.book_state();
        for j in 0..N {
            let stop = outputs[j].at_stop;
            if let Some(end) = stop
                && self.at_stop[j] != Some(end)
            {
                events.end_stop = Some((j, end));
            }
            // A cylinder that bounces on its stop stays "at the stop" until it has backed
            // off by END_STOP_RELEASE_M.
            let held = self.at_stop[j].filter(|end| {
                self.actuators[j].distance_to_end(&strokes[j], *end) < END_STOP_RELEASE_M
            });
            self.at_stop[j] = stop.or(held);
        }
        self.margin = self.tip_over_now();
        self.tilt = self.base.tilt();
        let lift = self.tilt.track_lift_m;
        let tipping = if self.tipping {
            lift > TIP_OVER_CLEARED_LIFT_M
        } else {
            lift > TIP_OVER_LIFT_M
        };
        events.tip_over = tipping && !self.tipping;
        events.tip_over_cleared = !tipping && self.tipping;
        self.tipping = tipping;
        if tipping && self.past_the_tipping_point() {
            self.fall();
            events.fell_over = true;
        }
        Ok(events)
    }

    /// The machine lies past its tipping point: tilted more than [`FALLEN_TILT_RAD`] with its
    /// own centre of mass (arm, upper structure, undercarriage and what the tool carries;
    /// `x = M_y/W`, `y = −M_x/W` from the weight's moment about O) horizontally outside the
    /// footprint's corners, so its weight turns it further over.
    fn past_the_tipping_point(&self) -> bool {
        let up_c0 = self.base.state.rotation.matrix()[(2, 2)];
        if up_c0 > FALLEN_TILT_RAD.cos() {
            return false;
        }
        let (force, moment) = self.weight_about_base();
        let weight_n = -force.z;
        if weight_n <= 0.0 {
            return false;
        }
        let centre = Vector2::new(moment.y / weight_n, -moment.x / weight_n);
        let corners = self.base.footprint_w();
        // The footprint is convex and its corners go round in order: inside when the centre
        // is on the same side of every edge.
        let (mut left, mut right) = (false, false);
        for i in 0..4 {
            let (a, b) = (corners[i], corners[(i + 1) % 4]);
            let (edge, to) = (b - a, centre - a);
            let side = edge.x * to.y - edge.y * to.x;
            left |= side > 0.0;
            right |= side < 0.0;
        }
        left && right
    }

    /// Ends the fall: the machine and its world stand still where they are, the motion's
    /// kinetic energy (the machine's and the slung loads') booked as lost in the ground, no
    /// contact reported at the tool, the pump idle.
    fn fall(&mut self) {
        self.fallen = true;
        self.audit.support_loss_j += self.audit.kinetic_j;
        self.audit.kinetic_j = 0.0;
        for load in &mut self.environment.loads {
            self.audit.support_loss_j += 0.5 * load.mass_kg * load.velocity_m_per_s.norm_squared();
            load.velocity_m_per_s = Vector3::zeros();
        }
        self.contact.force_n = Vector3::zeros();
        self.qd = [0.0; N];
        self.base.state.velocity = [0.0; 3];
        self.reference = self.q.map(|q| (q, 0.0));
        self.pump = PumpState::default();
    }

    /// Books the stored energies as they are now: kinetic `½·vᵀM v` (M as last computed, at
    /// most 0.5 mrad away), potential, the stops' and the tracks' springs (the oil's is
    /// integrated as it is compressed).
    /// Returns the actuators' loads at the state booked.
    fn book_state(&mut self) -> [ActuatorOutput; N] {
        if self.mass_inverse.is_none() {
            self.mass_inverse = self.mass_inverse_now().ok();
            self.mass_at = (self.q, self.tilt_vector());
        }
        if let Some(MassInverse {
            mass: (bb, bq, qq), ..
        }) = &self.mass_inverse
        {
            let u = Vector3::from(self.base.state.velocity);
            let qd = SVector::<f64, N>::from(self.qd);
            self.audit.kinetic_j =
                0.5 * (u.dot(&(bb * u)) + 2.0 * u.dot(&(bq * qd)) + qd.dot(&(qq * qd)));
        }
        let mut potential = 0.0;
        for (frame, link) in self.frames_now.iter().zip(&self.body.links) {
            let first_moment =
                frame.translation.vector * link.mass_kg + frame.rotation * link.first_moment_kg_m;
            let world = self.base.state.rotation
                * (first_moment
                    + Vector3::new(
                        0.0,
                        0.0,
                        self.base.undercarriage.base_height_m * link.mass_kg,
                    ))
                + self.base.origin_w() * link.mass_kg;
            potential += GRAVITY_M_PER_S2 * world.z;
        }
        let u = &self.base.undercarriage;
        potential += GRAVITY_M_PER_S2 * u.mass_kg * self.base.to_world(&u.com_in_base_m).z;
        self.audit.potential_j = potential;
        self.audit.support_elastic_j = self.base.support().elastic_j;
        let outputs: [ActuatorOutput; N] =
            std::array::from_fn(|j| self.actuators[j].output(&self.strokes_now[j], self.qd[j]));
        self.audit.stop_elastic_j = outputs.iter().map(|o| o.stop_elastic_j).sum();
        outputs
    }

    /// The energy the environment holds now, J.
    pub fn environment_energy_j(&self) -> f64 {
        self.environment.held_energy_j(&self.tool_point_world())
    }

    /// Closes the grab arms at the head (not once the machine has fallen over).
    pub fn grab(&mut self) -> Option<WorldEvent> {
        if self.fallen {
            return None;
        }
        let head = self.tool_point_world();
        self.environment.grab(&head, 0.8)
    }

    /// Opens the grab arms; a carried tree leaves the head (not once the machine has fallen
    /// over).
    pub fn release(&mut self) -> Option<WorldEvent> {
        if self.fallen {
            return None;
        }
        let carried = self.environment.carried_kg();
        let event = self.environment.release();
        if carried > 0.0 {
            self.set_payload(self.payload_kg - carried);
        }
        event
    }

    /// Centre of mass of link `i` in C0 (for scenes and checks).
    pub fn link_com(&self, i: usize) -> Option<Vector3<f64>> {
        Some((self.frames_now.get(i)? * Point3::from(self.links.get(i)?.com_in_link_m)).coords)
    }
}
