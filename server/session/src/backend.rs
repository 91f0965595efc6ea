//! What a session drives: a machine backend (simulated, hardware over UDP, or a replay),
//! behind one interface. The joystick side is [`control_core::master::Master`].

use super::link::LinkReport;
use crate::safety::MachineFault;
use control_core::sim::{
    BaseTilt, Channel, Fault, FaultKind, MachineEvent, MachineSim, PumpState, SimError,
};
use std::collections::VecDeque;

/// One tick's measurement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measured<const N: usize> {
    /// Joint angles, rad.
    pub joints_rad: [f64; N],
    /// `[head, rod]` pressures per joint, Pa.
    pub pressures_pa: [[f64; 2]; N],
}

/// What only a simulation knows: the true contact, the tip-over margin, the pump and the
/// base's tilt.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Truth<const N: usize> {
    /// The joint torque of the true contact, `τ = J_vᵀ·(−f_env)`, N·m or N.
    pub contact_joint_torque: [f64; N],
    /// The tip-over margin, m (negative: tipping).
    pub tip_over_margin_m: f64,
    /// The pump's working point.
    pub pump: PumpState,
    /// The base's tilt on its tracks and the tracks' lift.
    pub base_tilt: BaseTilt,
    /// The machine has fallen over ([`MachineSim::fallen`]).
    pub fallen: bool,
    /// The true joint angles, rad.
    pub joints_rad: [f64; N],
    /// The true joint rates, rad/s.
    pub rates_rad_per_s: [f64; N],
    /// The true `[head, rod]` pressures, Pa.
    pub pressures_pa: [[f64; 2]; N],
    /// The tool point in C0, m.
    pub tool_m: [f64; 3],
    /// The force on the tool from outside the arm and where it acts, in C0 (N, m).
    pub contact: control_core::sim::ContactWrench,
    /// The valve spools, −1 … 1.
    pub spools: [f64; N],
    /// Each cylinder at a stop: −1 retracted, 1 extended, 0 free.
    pub at_stop: [f64; N],
    /// Mass carried at the tool, kg.
    pub payload_kg: f64,
    /// The energy audit's books since the simulation started.
    pub energy: control_core::sim::EnergyAudit,
    /// Energy the environment holds now, J.
    pub environment_held_j: f64,
}

/// How the valves are driven this tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Valves<'a, const N: usize> {
    /// The joint servos track these set-points, rad.
    Track(&'a [f64; N]),
    /// Every spool to neutral (e-stop, lost link).
    Neutral,
}

/// Why a backend has no measurement or cannot take a command.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum BackendFault {
    /// The link to the machine is lost (hardware watchdog).
    #[error("link lost: {0}")]
    LinkLost(String),
    /// The simulation cannot continue.
    #[error("simulation: {0}")]
    Simulation(#[from] SimError),
    /// A replay has reached its end.
    #[error("the recording has ended")]
    Ended,
}

/// A machine the control loop drives, one tick at a time.
pub trait MachineBackend<const N: usize>: Send {
    /// The latest measurement.
    fn measure(&mut self) -> Result<Measured<N>, BackendFault>;
    /// Drives the valves for the next `dt_s` (the simulated backend advances its simulation).
    fn command(&mut self, valves: Valves<'_, N>, dt_s: f64) -> Result<(), BackendFault>;
    /// Makes a sensor fail as `kind` for the next `duration_s` (training; simulated machines
    /// only). `false`: this backend takes no injected faults, or has too many already.
    fn inject_fault(&mut self, _channel: Channel, _kind: FaultKind, _duration_s: f64) -> bool {
        false
    }
    /// Works the felling head ([`crate::live::HeadAction`]; simulated feller-buncher among
    /// trees). `false`: this backend has no head to work.
    fn head(&mut self, _action: crate::live::HeadAction) -> bool {
        false
    }
    /// Puts the machine and its world back as they were at the start (a scenario restarted;
    /// simulated machines only). `false`: this backend cannot.
    fn restart(&mut self) -> bool {
        false
    }
    /// The true state, where the backend knows it (simulated machines).
    fn truth(&self) -> Option<Truth<N>> {
        None
    }
    /// The link to the machine's counters and health, where there is one (hardware).
    fn link(&self) -> Option<LinkReport> {
        None
    }
    /// What the machine's side reports wrong now (hardware: the link lost, the machine's own
    /// e-stop, its valves unpowered while driven, a restart), for the session to latch.
    fn machine_fault(&mut self) -> Option<MachineFault> {
        None
    }
    /// The oldest machine event not taken yet (simulated machines: stops, tip-overs, a fall).
    fn take_event(&mut self) -> Option<MachineEvent> {
        None
    }
}

/// The operator's handle as the loop reads it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HandleInput {
    /// x, y, z (m), rx, ry, rz (rad).
    pub pose: [f64; 6],
    /// Their rates.
    pub velocity: [f64; 6],
    /// The deadman is held.
    pub deadman: bool,
}

/// A physical joystick at the session (a gateway over UDP): read each tick, and told each
/// tick what the operator should feel.
pub trait JoystickDevice: Send {
    /// The newest handle state received since the last call, if any.
    fn poll(&mut self) -> Option<HandleInput>;
    /// Sends `[stiffness, damping, offset]` per axis.
    fn command(&mut self, laws: &[[f64; 3]; 6]);
    /// The link to the device's counters and health, where there is one (a UDP gateway).
    fn link(&self) -> Option<LinkReport> {
        None
    }
}

/// Injected faults a simulated session holds at once (room reserved up front: the loop does
/// not allocate).
pub const MAX_INJECTED_FAULTS: usize = 32;

/// Machine events a simulated session holds until the loop takes them (room reserved up
/// front; the loop takes them every tick, so more than a few never wait).
pub const MAX_PENDING_EVENTS: usize = 16;

/// The simulated machine as a backend.
pub struct SimBackend<const N: usize> {
    /// The simulation (public for scenarios' actions and for tests).
    pub sim: MachineSim<N>,
    /// Its events not taken yet, oldest first (the oldest give way when it is full).
    events: VecDeque<MachineEvent>,
    /// Builds the simulation as it was at the start, for a restart (`None`: none).
    fresh: Option<Box<dyn Fn() -> Option<MachineSim<N>> + Send>>,
}

impl<const N: usize> SimBackend<N> {
    /// Holds `event` in `events` for the loop; the oldest gives way when the queue is full (its room is
    /// reserved: no allocation).
    fn hold(events: &mut VecDeque<MachineEvent>, event: MachineEvent) {
        if events.len() == MAX_PENDING_EVENTS {
            events.pop_front();
        }
        events.push_back(event);
    }
}

impl<const N: usize> MachineBackend<N> for SimBackend<N> {
    fn measure(&mut self) -> Result<Measured<N>, BackendFault> {
        let (joints_rad, pressures_pa) = self.sim.measure();
        Ok(Measured {
            joints_rad,
            pressures_pa,
        })
    }

    fn command(&mut self, valves: Valves<'_, N>, dt_s: f64) -> Result<(), BackendFault> {
        let stepped = match valves {
            Valves::Track(setpoints) => self.sim.step(setpoints, dt_s)?,
            Valves::Neutral => self.sim.step_neutral(dt_s)?,
        };
        for event in MachineEvent::of_step(&self.sim, &stepped) {
            Self::hold(&mut self.events, event);
        }
        Ok(())
    }

    fn head(&mut self, action: crate::live::HeadAction) -> bool {
        use crate::live::HeadAction;
        if self.sim.environment.trees.is_empty() {
            return false;
        }
        let world = match action {
            HeadAction::Grab => self.sim.grab(),
            HeadAction::Release => self.sim.release(),
            HeadAction::SawOn | HeadAction::SawOff => {
                self.sim.environment.saw_running = action == HeadAction::SawOn;
                None
            }
        };
        if let Some(event) = world {
            let tool_m = self.sim.tool_point().into();
            Self::hold(&mut self.events, MachineEvent::World { event, tool_m });
        }
        true
    }

    fn inject_fault(&mut self, channel: Channel, kind: FaultKind, duration_s: f64) -> bool {
        let now = self.sim.time_s();
        let faults = &mut self.sim.sensors.faults;
        faults.retain(|f| f.end_s > now);
        if faults.len() >= MAX_INJECTED_FAULTS || !(duration_s.is_finite() && duration_s > 0.0) {
            return false;
        }
        faults.push(Fault {
            channel,
            kind,
            start_s: now,
            end_s: now + duration_s,
        });
        true
    }

    fn restart(&mut self) -> bool {
        let Some(sim) = self.fresh.as_ref().and_then(|fresh| fresh()) else {
            return false;
        };
        self.sim = sim;
        self.events.clear();
        true
    }

    fn truth(&self) -> Option<Truth<N>> {
        Some(Truth {
            contact_joint_torque: self.sim.contact_joint_torque(),
            tip_over_margin_m: self.sim.tip_over().margin_m,
            pump: *self.sim.pump(),
            base_tilt: self.sim.base_tilt(),
            fallen: self.sim.fallen(),
            joints_rad: *self.sim.joints_rad(),
            rates_rad_per_s: *self.sim.joint_rates(),
            pressures_pa: self.sim.pressures_pa(),
            tool_m: self.sim.tool_point().into(),
            contact: *self.sim.contact(),
            spools: self.sim.spools(),
            at_stop: self.sim.at_stop_signal(),
            payload_kg: self.sim.payload_kg(),
            energy: *self.sim.energy(),
            environment_held_j: self.sim.environment_energy_j(),
        })
    }

    fn take_event(&mut self) -> Option<MachineEvent> {
        self.events.pop_front()
    }
}

impl<const N: usize> SimBackend<N> {
    /// The simulated machine, with room for [`MAX_INJECTED_FAULTS`] injected faults.
    pub fn new(mut sim: MachineSim<N>) -> Self {
        sim.sensors
            .faults
            .reserve(MAX_INJECTED_FAULTS.saturating_sub(sim.sensors.faults.len()));
        Self {
            sim,
            events: VecDeque::with_capacity(MAX_PENDING_EVENTS),
            fresh: None,
        }
    }

    /// The same, able to restart: `fresh` builds the simulation as it was at the start.
    pub fn restartable(mut self, fresh: Box<dyn Fn() -> Option<MachineSim<N>> + Send>) -> Self {
        self.fresh = Some(fresh);
        self
    }
}
