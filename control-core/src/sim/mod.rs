//! The simulated machine (the `sim` backend): rigid multibody arm, hydraulic actuators and
//! their valves, the machine's joint set-point servos, the environment, sensors with faults,
//! and the tip-over margin. Pure and deterministic for a seed.
//!
//! One call to [`MachineSim::step`] covers a control period: the bias forces
//! `c(q, q̇) = C·q̇ + g` come from recursive Newton–Euler once per period, the mass matrix
//! whenever a joint has moved 2 mrad since it was last computed; substeps of
//! at most 0.5 ms then integrate servos, spools, chamber pressures, contact and the arm
//! (semi-implicit Euler, linearly implicit pressures).

#![allow(
    clippy::needless_range_loop,
    reason = "joints, actuators, rates and set-points are indexed together"
)]

mod environment;
mod hydraulic;
mod operator;
mod sensors;
mod stability;

pub use environment::{Environment, Ground, Rock, Tree, TreeState, WorldEvent};
pub use hydraulic::{ActuatorOutput, ActuatorState, HydraulicActuator};
pub use operator::{ScriptedHand, Trainee};
pub use sensors::{Channel, Fault, FaultKind, Rng, Sensors};
pub use stability::{TipOver, tip_over};

use crate::dynamics::{JointMotion, RigidBody};
use crate::hydraulics::LinkageError;
use crate::kinematics::DhChain;
use crate::machine::{LinkInertia, Machine, Undercarriage};
use nalgebra::{Point3, SMatrix, SVector, Vector3};

/// Longest integration substep, s.
pub const MAX_SUBSTEP_S: f64 = 5e-4;
/// M(q)⁻¹ is recomputed once a joint has moved this far since the last time, rad (M changes
/// by well under 1 % over it).
const MASS_MATRIX_TOLERANCE_RAD: f64 = 2e-3;
/// Time constant of the low-pass whose excess the servo's pressure feedback acts on, s.
const PRESSURE_FEEDBACK_HIGHPASS_S: f64 = 0.5;

/// The true contact at the tool.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ContactWrench {
    /// Force of the environment on the tool, C0, N.
    pub force_n: Vector3<f64>,
    /// Where it acts (the tool point), C0, m.
    pub point_m: Vector3<f64>,
}

/// What happened during a step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepEvents {
    /// The tip-over margin went negative.
    pub tip_over: bool,
    /// The tip-over margin recovered.
    pub tip_over_cleared: bool,
    /// An environment event.
    pub world: Option<WorldEvent>,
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
    undercarriage: Undercarriage,
    actuators: [HydraulicActuator; N],
    max_rates: [f64; N],
    /// The world.
    pub environment: Environment,
    /// The transducers.
    pub sensors: Sensors<N>,
    q: [f64; N],
    qd: [f64; N],
    previous_setpoints: [f64; N],
    /// Low-passed load pressure per joint (the servo's pressure feedback is what is above it).
    load_pressure_lowpass_pa: [f64; N],
    time_s: f64,
    /// M(q)⁻¹ and the joints it was computed at.
    mass_inverse: Option<SMatrix<f64, N, N>>,
    mass_q: [f64; N],
    contact: ContactWrench,
    tipping: bool,
    margin: TipOver,
}

impl<const N: usize> MachineSim<N> {
    /// The machine at rest at `q_rad` with its chambers holding the arm against gravity
    /// (low sides at 2 MPa).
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
        let gravity = body.torques(&JointMotion::at_rest(q_rad));
        let mut actuators: [HydraulicActuator; N] = std::array::from_fn(|j| {
            HydraulicActuator::new(
                &machine.actuators[j],
                machine.drives[j],
                machine.hydraulics,
                2e6,
            )
        });
        for (j, actuator) in actuators.iter_mut().enumerate() {
            actuator
                .balance(q_rad[j], gravity[j], 2e6)
                .map_err(|source| SimError::Linkage { joint: j, source })?;
        }
        let mut sim = Self {
            chain,
            links,
            body,
            undercarriage: machine.undercarriage,
            actuators,
            max_rates: std::array::from_fn(|j| machine.joints[j].max_rate_rad_per_s),
            environment,
            sensors,
            q: q_rad,
            qd: [0.0; N],
            previous_setpoints: q_rad,
            load_pressure_lowpass_pa: [0.0; N],
            time_s: 0.0,
            mass_inverse: None,
            mass_q: q_rad,
            contact: ContactWrench::default(),
            tipping: false,
            margin: TipOver {
                centre_of_pressure_m: [0.0, 0.0],
                margin_m: 0.0,
            },
        };
        sim.load_pressure_lowpass_pa = std::array::from_fn(|j| sim.actuators[j].load_pressure_pa());
        sim.contact.point_m = sim.tool_point();
        sim.margin = sim.tip_over_now();
        Ok(sim)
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

    /// The true contact wrench.
    pub fn contact(&self) -> &ContactWrench {
        &self.contact
    }

    /// The tip-over margin now.
    pub fn tip_over(&self) -> &TipOver {
        &self.margin
    }

    /// The joint torque the true contact exerts through the tool, `τ = J_vᵀ·(−f_env)`
    /// (the tool's force on the environment, as the estimate sees it), N·m or N.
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
        self.chain.end_in_base(&self.q).translation.vector
    }

    /// What the transducers report now.
    pub fn measure(&mut self) -> ([f64; N], [[f64; 2]; N]) {
        let pressures = self.pressures_pa();
        self.sensors.measure(self.time_s, &self.q, &pressures)
    }

    fn tip_over_now(&self) -> TipOver {
        tip_over(
            &self.chain,
            &self.links,
            &self.undercarriage,
            &self.q,
            &self.contact.point_m,
            &self.contact.force_n,
        )
    }

    /// Advances one control period `dt_s` with the joint servos tracking `setpoints_rad`.
    ///
    /// Servo law per joint (as on the machines: proportional with rate feed-forward, rate
    /// feedback and dynamic pressure feedback):
    /// `u = dir·clamp(K·(q_d − q) + q̇_d/q̇_max − K_r·(q̇ − q̇_d)/q̇_max − dir·K_p·(p_L − p̄_L), −1, 1)`,
    /// dir the sign of dl/dθ, p_L the load pressure and p̄_L its 0.5 s low-pass.
    pub fn step(&mut self, setpoints_rad: &[f64; N], dt_s: f64) -> Result<StepEvents, SimError> {
        self.advance(Some(setpoints_rad), dt_s)
    }

    /// Advances one period with every valve spool commanded to neutral (an e-stop or a lost
    /// link): the arm stays where its oil holds it; the servos resume from where it is.
    pub fn step_neutral(&mut self, dt_s: f64) -> Result<StepEvents, SimError> {
        self.advance(None, dt_s)
    }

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
        let feedforward: [f64; N] = std::array::from_fn(|j| {
            (setpoints_rad[j] - self.previous_setpoints[j]) / dt_s / self.max_rates[j].max(1e-9)
        });
        self.previous_setpoints = setpoints_rad;
        // M(q)⁻¹ by unit accelerations, refreshed when a joint has moved by more than
        // MASS_MATRIX_TOLERANCE_RAD since it was last computed.
        if self.mass_inverse.is_none()
            || self
                .q
                .iter()
                .zip(&self.mass_q)
                .any(|(q, at)| (q - at).abs() > MASS_MATRIX_TOLERANCE_RAD)
        {
            self.mass_inverse = Some(self.mass_inverse_at(&self.q)?);
            self.mass_q = self.q;
        }
        let inverse = self.mass_inverse.ok_or(SimError::Singular)?;
        let bias = SVector::<f64, N>::from(self.body.torques(&JointMotion {
            q_rad: self.q,
            qd_rad_per_s: self.qd,
            qdd_rad_per_s2: [0.0; N],
        }));
        let substeps = (dt_s / MAX_SUBSTEP_S).ceil().max(1.0);
        let h = dt_s / substeps;
        for _ in 0..substeps as u64 {
            let mut torque = -bias;
            let mut ratios = [0.0; N];
            for j in 0..N {
                let a = &self.actuators[j];
                let out = a
                    .output(self.q[j], self.qd[j])
                    .map_err(|source| SimError::Linkage { joint: j, source })?;
                torque[j] += out.joint_torque_nm;
                ratios[j] = out.ratio;
            }
            // Contact at the tool, mapped to the joints through the geometric Jacobian (an
            // empty world has none).
            if !self.environment.is_empty() {
                let tool = self.tool_point();
                let jacobian = self.chain.jacobian(&self.q, &Vector3::zeros());
                let linear = jacobian.fixed_rows::<3>(0);
                let velocity = linear * SVector::<f64, N>::from(self.qd);
                let force = self.environment.contact_force(&tool, &velocity);
                torque += linear.transpose() * force;
                self.contact = ContactWrench {
                    force_n: force,
                    point_m: tool,
                };
            }
            let qdd = inverse * torque;
            for j in 0..N {
                let direction = self.actuators[j].direction(self.q[j]);
                let drive = *self.actuators[j].drive();
                let load = self.actuators[j].load_pressure_pa();
                self.load_pressure_lowpass_pa[j] +=
                    (load - self.load_pressure_lowpass_pa[j]) * (h / PRESSURE_FEEDBACK_HIGHPASS_S);
                let damping = direction
                    * drive.servo_pressure_feedback_per_pa
                    * (load - self.load_pressure_lowpass_pa[j]);
                let rate_error = self.qd[j] / self.max_rates[j].max(1e-9) - feedforward[j];
                let command = if neutral {
                    0.0
                } else {
                    (drive.servo_gain_per_rad * (setpoints_rad[j] - self.q[j]) + feedforward[j]
                        - drive.servo_rate_feedback * rate_error
                        - damping)
                        .clamp(-1.0, 1.0)
                };
                self.qd[j] += h * qdd[j];
                self.q[j] += h * self.qd[j];
                self.actuators[j].advance(direction * command, self.q[j], self.qd[j], ratios[j], h);
            }
            if let Some(event) = self.environment.advance(h) {
                events.world = Some(event);
            }
            self.time_s += h;
        }
        if self.environment.is_empty() {
            self.contact.point_m = self.tool_point();
        }
        self.margin = self.tip_over_now();
        let tipping = self.margin.margin_m < 0.0;
        events.tip_over = tipping && !self.tipping;
        events.tip_over_cleared = !tipping && self.tipping;
        self.tipping = tipping;
        Ok(events)
    }

    /// `M(q)⁻¹`, M by recursive Newton–Euler with unit accelerations: column k is
    /// `τ(q, 0, e_k) − g(q)`.
    fn mass_inverse_at(&self, q: &[f64; N]) -> Result<SMatrix<f64, N, N>, SimError> {
        let motion = JointMotion::at_rest(*q);
        let gravity = self.body.torques(&motion);
        let mut mass = SMatrix::<f64, N, N>::zeros();
        for k in 0..N {
            let mut unit = motion;
            unit.qdd_rad_per_s2[k] = 1.0;
            let column = self.body.torques(&unit);
            for j in 0..N {
                mass[(j, k)] = column[j] - gravity[j];
            }
        }
        mass.try_inverse().ok_or(SimError::Singular)
    }

    /// Closes the grab arms at the head.
    pub fn grab(&mut self) -> Option<WorldEvent> {
        let head = self.tool_point();
        self.environment.grab(&head, 0.8)
    }

    /// Opens the grab arms.
    pub fn release(&mut self) -> Option<WorldEvent> {
        self.environment.release()
    }

    /// Centre of mass of link `i` in C0 (for scenes and checks).
    pub fn link_com(&self, i: usize) -> Option<Vector3<f64>> {
        let frames = self.chain.frames(&self.q);
        Some((frames.get(i)? * Point3::from(self.links.get(i)?.com_in_link_m)).coords)
    }
}
