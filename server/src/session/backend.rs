//! What a session drives: a machine backend (simulated, hardware over UDP, or a replay),
//! behind one interface. The joystick side is [`control_core::master::Master`].

use control_core::sim::{MachineSim, SimError};

/// One tick's measurement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measured<const N: usize> {
    /// Joint angles, rad.
    pub joints_rad: [f64; N],
    /// `[head, rod]` pressures per joint, Pa.
    pub pressures_pa: [[f64; 2]; N],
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
}

/// The simulated machine as a backend.
pub struct SimBackend<const N: usize> {
    /// The simulation (public for scenarios' actions and for tests).
    pub sim: MachineSim<N>,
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
        match valves {
            Valves::Track(setpoints) => self.sim.step(setpoints, dt_s)?,
            Valves::Neutral => self.sim.step_neutral(dt_s)?,
        };
        Ok(())
    }
}
