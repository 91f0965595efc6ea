//! Scenarios: thesis experiments reproduced in simulation, with their metrics. A scenario is
//! loaded from a built-in name or a file, run by [`run`] as fast as the machine allows, and
//! judged by the bounds its file gives each metric.

mod attempt;
mod build;
pub mod compare;
mod file;
mod metrics;
mod recording;
mod run;
mod simulate;
mod tick;

pub use attempt::Attempt;
pub use build::{fault, parse_fault};
pub use file::{BUILTIN, FaultKindName, MetricKind, ScenarioFile};
pub use metrics::{EnergyBooks, EventRecord, MachineSignals, MetricResult, Trace};
pub use run::run;
pub use simulate::{RunOptions, RunResult};
pub use tick::{Labels, TickRecord};

use crate::input::{FileError, Named, builtin_or_file, parse_toml};
use crate::machines;
use control_core::machine::Machine;

/// Why a scenario cannot be loaded or run.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// Neither a built-in name nor a readable file.
    #[error(
        "unknown scenario {spec:?}: not a built-in ({known}) and not a readable file: {reason}"
    )]
    Unknown {
        /// What was asked for.
        spec: String,
        /// The built-in names.
        known: String,
        /// Why the file could not be read.
        reason: String,
    },
    /// The file is not a valid scenario.
    #[error(transparent)]
    Invalid(#[from] FileError),
    /// Its machine cannot be loaded.
    #[error(transparent)]
    Machine(#[from] machines::MachineLoadError),
    /// The simulation could not start or continue.
    #[error("simulation: {0}")]
    Simulation(String),
    /// Recording failed.
    #[error(transparent)]
    Record(#[from] hydrotwin_record::RecordError),
}

/// A loaded scenario.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// The file form.
    pub file: ScenarioFile,
    /// Where it came from (a built-in name's file or a path).
    pub origin: String,
}

impl Scenario {
    /// The machine it names (or `machine`, overriding it).
    pub fn machine(&self, machine: Option<&str>) -> Result<Machine, ScenarioError> {
        Ok(machines::load(machine.unwrap_or(&self.file.machine))?)
    }

    /// Its world (ground, rocks, trees) for `machine`.
    pub fn world(&self, machine: &Machine) -> control_core::sim::Environment {
        build::environment(&self.file, machine)
    }

    /// Its start pose, rad (`None`: the machine's home).
    pub fn start_rad(&self) -> Option<Vec<f64>> {
        self.file
            .start_joints_deg
            .as_ref()
            .map(|q| q.iter().map(|d| d.to_radians()).collect())
    }
}

/// Loads a built-in scenario by name, or a TOML file by path.
pub fn load(spec: &str) -> Result<Scenario, ScenarioError> {
    let named =
        builtin_or_file(spec, &BUILTIN.map(|(n, _)| n)).map_err(|u| ScenarioError::Unknown {
            spec: spec.to_owned(),
            known: u.known,
            reason: u.reason,
        })?;
    match named {
        Named::Builtin(index) => {
            let (name, text) = BUILTIN[index];
            parse(&format!("assets/scenarios/{name}.toml"), text)
        }
        Named::File(text) => parse(spec, &text),
    }
}

/// Parses and checks one scenario file; `file` names it in errors.
pub fn parse(file: &str, text: &str) -> Result<Scenario, ScenarioError> {
    let parsed: ScenarioFile = parse_toml(file, text)?;
    run::check(&parsed)
        .map_err(|(field, reason)| FileError::new(file, text, None, field, reason))?;
    Ok(Scenario {
        file: parsed,
        origin: file.to_owned(),
    })
}
