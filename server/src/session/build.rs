//! Building a live session for a machine: its controller (the task space of the machine, the
//! static load model from its description) and its backend.

use super::backend::SimBackend;
use super::live::{SessionHandle, spawn};
use control_core::controller::{Approach1, Controller, ControllerConfig};
use control_core::dynamics::{ExcavatorGravity, FellerBuncherGravity, Parameterised};
use control_core::machine::{Arm, LinkInertia, Machine};
use control_core::sim::{Environment, Ground, MachineSim, Sensors};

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

/// Starts a simulated session of `machine` at its home pose on soil, with the controller at
/// `rate_hz` (sensor noise from `seed`). It starts disabled.
pub fn spawn_sim(machine: &Machine, rate_hz: f64, seed: u64) -> Result<SessionHandle, StartError> {
    let bad = |reason: &str| StartError::Machine {
        machine: machine.id.clone(),
        reason: reason.to_owned(),
    };
    let mut world = Environment::empty(match machine.arm {
        Arm::Excavator(_) => 0.1,
        Arm::FellerBuncher(_) => 0.4,
    });
    world.ground = Some(Ground {
        height_m: -machine.undercarriage.base_height_m,
        stiffness_n_per_m: 2e6,
        damping_n_s_per_m: 5e4,
        friction: 0.6,
        digging_n_per_m: 1e5,
    });
    match machine.arm {
        Arm::Excavator(arm) => {
            let q0: [f64; 4] = machine
                .home_rad()
                .try_into()
                .map_err(|_| bad("not four joints"))?;
            let links: [LinkInertia; 4] = machine
                .links
                .clone()
                .try_into()
                .map_err(|_| bad("not four links"))?;
            let model = Box::new(Parameterised {
                model: ExcavatorGravity,
                parameters: ExcavatorGravity::parameters(arm.chain(), &links),
            });
            let controller =
                Controller::new(machine, arm, arm, model, ControllerConfig::default(), q0)
                    .ok_or_else(|| bad("no controller for it"))?;
            let sim = MachineSim::new(machine, *arm.chain(), q0, world, Sensors::new(seed))
                .map_err(|e| bad(&e.to_string()))?;
            Ok(spawn(controller, Box::new(SimBackend { sim }), rate_hz)?)
        }
        Arm::FellerBuncher(arm) => {
            let q0: [f64; 5] = machine
                .home_rad()
                .try_into()
                .map_err(|_| bad("not five joints"))?;
            let links: [LinkInertia; 5] = machine
                .links
                .clone()
                .try_into()
                .map_err(|_| bad("not five links"))?;
            let parameters = FellerBuncherGravity::parameters(arm.chain(), &links)
                .map_err(|e| bad(&e.to_string()))?;
            let model = Box::new(Parameterised {
                model: FellerBuncherGravity,
                parameters,
            });
            let controller = Controller::new(
                machine,
                Approach1(arm),
                arm,
                model,
                ControllerConfig::default(),
                q0,
            )
            .ok_or_else(|| bad("no controller for it"))?;
            let sim = MachineSim::new(machine, *arm.chain(), q0, world, Sensors::new(seed))
                .map_err(|e| bad(&e.to_string()))?;
            Ok(spawn(controller, Box::new(SimBackend { sim }), rate_hz)?)
        }
    }
}
