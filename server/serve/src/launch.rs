//! Launching a live session for a machine (above `session` and `hardware`, which it joins):
//! its controller (the task space of the machine, the free-motion model and a scenario's
//! tuning: [`ControllerSetup`]) and its backend: the simulator or a machine over UDP.

use control_core::arm::{ArmJob, ArmKind};
use control_core::controller::{Controller, ControllerConfig};
use control_core::kinematics::DhChain;
use control_core::machine::Machine;
use control_core::sim::{Environment, Ground, MachineSim, Sensors};
use hydrotwin_hardware::gateway::JoystickGateway;
use hydrotwin_hardware::machine_link::HardwareBackend;
use hydrotwin_hardware::protocol::LinkKey;
use hydrotwin_session::backend::{JoystickDevice, MachineBackend, SimBackend};
use hydrotwin_session::live::{SessionCore, SessionHandle, SessionTick, spawn};
use hydrotwin_sim::identify::LoadModelChoice;
use std::net::{Ipv4Addr, Ipv6Addr, SocketAddr};

/// Why a session cannot start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// The description does not fit a session.
    #[error("machine {machine}: {reason}")]
    Machine {
        /// Its id.
        machine: String,
        /// Why.
        reason: String,
    },
    /// The loop's thread could not start.
    #[error("the session thread: {0}")]
    Thread(#[from] std::io::Error),
}

/// Where a session's machine is.
#[derive(Clone, Debug)]
pub enum BackendChoice {
    /// The simulator in `world`, from `start_rad` (default: home), carrying `payload_kg` at
    /// the tool, sensor noise from `seed`.
    Sim {
        /// The world.
        world: Environment,
        /// The start pose, rad.
        start_rad: Option<Vec<f64>>,
        /// Mass carried at the tool from the start (a scenario's `payload_kg`), kg.
        payload_kg: f64,
        /// Sensor-noise seed.
        seed: u64,
    },
    /// A machine (or `hydrotwin rig`) over UDP at this address under the link's key
    /// (docs/hardware-protocol.md).
    Hardware {
        /// The machine's address.
        machine: SocketAddr,
        /// The machine link's key.
        key: LinkKey,
    },
}

/// How a session's controller starts: the free-motion model its force estimate subtracts,
/// and a scenario's tuning of it (as `hydrotwin sim run` tunes the scripted run's).
#[derive(Clone, Debug, Default)]
pub struct ControllerSetup {
    /// The free-motion model (an identified set, or the machine file's parameters).
    pub load_model: LoadModelChoice,
    /// Rate control's hold at contact (a scenario's `hold_at_contact`; off by default).
    pub hold_at_contact: bool,
    /// Every axis's direct-force gain K_f, hand N per tool N (a scenario's `force_gain`;
    /// default: from each axis's gains, [`control_core::controller::ReflectionGains::for_axis`]).
    pub force_gain: Option<f64>,
}

impl ControllerSetup {
    /// The controller `scenario` asks for with the free-motion model `load_model` (no
    /// scenario: the defaults with it).
    pub fn of(
        scenario: Option<&hydrotwin_sim::scenario::Scenario>,
        load_model: LoadModelChoice,
    ) -> Self {
        Self {
            load_model,
            hold_at_contact: scenario.is_some_and(|s| s.file.hold_at_contact),
            force_gain: scenario.and_then(|s| s.file.force_gain),
        }
    }
}

/// Flat soil at the tracks' level with no rocks or trees: the default world.
pub fn soil(machine: &Machine) -> Environment {
    let mut world = Environment::empty(machine.arm.tool_radius_m());
    world.ground = Some(Ground::soil(
        -machine.undercarriage.base_height_m,
        Ground::SOIL_STIFFNESS_N_PER_M,
    ));
    world
}

/// The simulator of `machine` in `scenario`'s world, start pose and payload (else on flat
/// soil at home, empty), with the sensor-noise `seed` (else the scenario's, else 1).
pub fn simulated(
    machine: &Machine,
    scenario: Option<&hydrotwin_sim::scenario::Scenario>,
    seed: Option<u64>,
) -> BackendChoice {
    BackendChoice::Sim {
        world: scenario.map_or_else(|| soil(machine), |s| s.world(machine)),
        start_rad: scenario.and_then(|s| s.start_rad()),
        payload_kg: scenario
            .and_then(|s| s.file.environment.payload_kg)
            .unwrap_or(0.0),
        seed: seed.or_else(|| scenario.map(|s| s.file.seed)).unwrap_or(1),
    }
}

/// The world of the built-in scenario `scenario` for `machine` (flat soil without one), or
/// why there is none.
pub fn world_of(machine: &Machine, scenario: Option<&str>) -> Result<Environment, String> {
    match scenario {
        Some(name) => hydrotwin_sim::scenario::load(name)
            .map(|s| s.world(machine))
            .map_err(|e| e.to_string()),
        None => Ok(soil(machine)),
    }
}

/// Any local address of `peer`'s family, any port.
fn unspecified(peer: SocketAddr) -> SocketAddr {
    let ip = if peer.is_ipv4() {
        Ipv4Addr::UNSPECIFIED.into()
    } else {
        Ipv6Addr::UNSPECIFIED.into()
    };
    SocketAddr::new(ip, 0)
}

fn backend<const N: usize>(
    machine: &Machine,
    chain: &DhChain<N>,
    q0: [f64; N],
    choice: BackendChoice,
) -> Result<Box<dyn MachineBackend<N>>, StartError> {
    Ok(match choice {
        BackendChoice::Sim {
            world,
            seed,
            payload_kg,
            ..
        } => {
            let (described, chain) = (machine.clone(), *chain);
            let build = move || -> Result<MachineSim<N>, String> {
                let mut sim =
                    MachineSim::new(&described, chain, q0, world.clone(), Sensors::new(seed))
                        .map_err(|e| e.to_string())?;
                sim.set_payload(payload_kg);
                Ok(sim)
            };
            let sim = build().map_err(|reason| StartError::Machine {
                machine: machine.id.clone(),
                reason,
            })?;
            Box::new(SimBackend::new(sim).restartable(Box::new(move || build().ok())))
        }
        BackendChoice::Hardware {
            machine: address,
            key,
        } => Box::new(HardwareBackend::<N>::connect(
            unspecified(address),
            address,
            key,
        )?),
    })
}

fn start_pose<const N: usize>(
    machine: &Machine,
    choice: &BackendChoice,
) -> Result<[f64; N], StartError> {
    let q = match choice {
        BackendChoice::Sim {
            start_rad: Some(q), ..
        } => q.clone(),
        _ => machine.home_rad(),
    };
    q.try_into().map_err(|q: Vec<f64>| StartError::Machine {
        machine: machine.id.clone(),
        reason: format!("a start pose of {} angles for {N} joints", q.len()),
    })
}

/// Starts a session of `machine` on `choice` with its controller at `rate_hz` (rate control,
/// stiffness reflection), the joystick a gateway at `joystick` when given (else the
/// operator's published input), on its own loop thread. It starts disabled.
pub fn spawn_machine(
    machine: &Machine,
    rate_hz: f64,
    choice: BackendChoice,
    joystick: Option<(SocketAddr, LinkKey)>,
) -> Result<SessionHandle, StartError> {
    spawn_machine_with(
        machine,
        rate_hz,
        choice,
        joystick,
        &ControllerSetup::default(),
    )
}

/// [`spawn_machine`] with the controller `controller` sets up: the force estimate's
/// free-motion model (its other kind, from the machine file, is the spare a trainer may
/// switch to) and a scenario's tuning.
pub fn spawn_machine_with(
    machine: &Machine,
    rate_hz: f64,
    choice: BackendChoice,
    joystick: Option<(SocketAddr, LinkKey)>,
    controller: &ControllerSetup,
) -> Result<SessionHandle, StartError> {
    Ok(spawn(session_core_with(
        machine,
        rate_hz,
        choice,
        gateway(joystick)?,
        controller,
    )?)?)
}

/// The joystick gateway at `joystick` under its link's key, if any.
fn gateway(
    joystick: Option<(SocketAddr, LinkKey)>,
) -> Result<Option<Box<dyn JoystickDevice>>, StartError> {
    Ok(match joystick {
        Some((gateway, key)) => Some(Box::new(JoystickGateway::connect(
            unspecified(gateway),
            gateway,
            key,
        )?)),
        None => None,
    })
}

/// The control tick of a session as [`spawn_machine`] would start it, for a caller that
/// drives it on its own clock (the fault campaigns run it faster than real time).
pub fn session_core(
    machine: &Machine,
    rate_hz: f64,
    choice: BackendChoice,
    joystick: Option<(SocketAddr, LinkKey)>,
) -> Result<Box<dyn SessionTick>, StartError> {
    session_core_with_device(machine, rate_hz, choice, gateway(joystick)?)
}

/// [`session_core`] with the operator's joystick as any [`JoystickDevice`] (the campaigns'
/// simulated operator station behind a delayed link), or none.
pub fn session_core_with_device(
    machine: &Machine,
    rate_hz: f64,
    choice: BackendChoice,
    device: Option<Box<dyn JoystickDevice>>,
) -> Result<Box<dyn SessionTick>, StartError> {
    session_core_with(
        machine,
        rate_hz,
        choice,
        device,
        &ControllerSetup::default(),
    )
}

/// [`session_core_with_device`] with the controller `controller` sets up.
pub fn session_core_with(
    machine: &Machine,
    rate_hz: f64,
    choice: BackendChoice,
    device: Option<Box<dyn JoystickDevice>>,
    controller: &ControllerSetup,
) -> Result<Box<dyn SessionTick>, StartError> {
    machine.on_arm(Core {
        rate_hz,
        choice,
        device,
        controller,
    })
}

/// A session's core on a machine's arm: the controller as set up (the free-motion model
/// asked for, the other kind as its spare), the backend chosen, the joystick device.
struct Core<'a> {
    rate_hz: f64,
    choice: BackendChoice,
    device: Option<Box<dyn JoystickDevice>>,
    controller: &'a ControllerSetup,
}

impl ArmJob for Core<'_> {
    type Output = Result<Box<dyn SessionTick>, StartError>;

    fn run<const N: usize, A: ArmKind<N>>(self, machine: &Machine, arm: A) -> Self::Output {
        let bad = |reason: &str| StartError::Machine {
            machine: machine.id.clone(),
            reason: reason.to_owned(),
        };
        let setup = self.controller;
        let kind = setup.load_model.kind();
        let identified = setup
            .load_model
            .parameters(machine)
            .map_err(|why| bad(&why))?;
        let q0: [f64; N] = start_pose(machine, &self.choice)?;
        let model = arm
            .free_motion(machine, kind, identified)
            .ok_or_else(|| bad("no free-motion model for it from these parameters"))?;
        let config = ControllerConfig {
            hold_at_contact: setup.hold_at_contact,
            force_gain: setup.force_gain,
            ..ControllerConfig::default()
        };
        let controller = Controller::new(machine, arm.task(), arm, model, config, q0)
            .ok_or_else(|| bad("no controller for it"))?;
        let backend = backend(machine, arm.chain(), q0, self.choice)?;
        Ok(Box::new(
            SessionCore::new(controller, backend, self.device, self.rate_hz)?
                .with_spare_model(kind, arm.free_motion(machine, kind.other(), None)),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scenario_s_controller_is_tuned_as_its_file_says() {
        let direct = hydrotwin_sim::scenario::load("ground-force-direct").expect("built-in");
        let setup = ControllerSetup::of(Some(&direct), LoadModelChoice::default());
        assert_eq!(setup.force_gain, direct.file.force_gain);
        assert!(setup.force_gain.is_some());
        let rock = hydrotwin_sim::scenario::load("rock-tracking-reflection").expect("built-in");
        assert!(ControllerSetup::of(Some(&rock), LoadModelChoice::default()).hold_at_contact);
        let plain = ControllerSetup::of(None, LoadModelChoice::default());
        assert!(!plain.hold_at_contact && plain.force_gain.is_none());
    }
}
