//! `hydrotwin sim`: run a scenario on the simulated machine as fast as it goes and judge its
//! metrics; list the built-in scenarios.

use super::Failure;
use hydrotwin_sim::identify::LoadModelChoice;
use hydrotwin_sim::scenario::{self, BUILTIN, RunOptions, RunResult, ScenarioError};
use serde_json::{Value, json};
use std::path::PathBuf;

#[derive(Debug, clap::Subcommand)]
pub(super) enum SimCommand {
    /// Run a scenario and print its metrics (exit 4 when a metric is out of bounds).
    Run(RunArgs),
    /// List the built-in scenarios.
    List(ListArgs),
}

#[derive(Debug, clap::Args)]
pub(super) struct RunArgs {
    /// A built-in scenario name (see `sim list`) or a scenario TOML file.
    #[arg(long)]
    scenario: String,
    /// Machine ID or file instead of the scenario's.
    #[arg(long)]
    machine: Option<String>,
    /// Seed of sensor noise and operator tremor instead of the scenario's.
    #[arg(long)]
    seed: Option<u64>,
    /// Record the run to this MCAP file.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write the per-tick trace of every metric signal to this file: a NumPy array (one named
    /// float64 field per signal) when it ends in `.npy`, else CSV.
    #[arg(long)]
    trace: Option<PathBuf>,
    /// The force estimate's free-motion model instead of the scenario's: dynamic, static, or
    /// an identified set (`identify --out FILE.json`).
    #[arg(long)]
    load_model: Option<String>,
    /// Print the result as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, clap::Args)]
pub(super) struct ListArgs {
    /// Print the list as JSON.
    #[arg(long)]
    json: bool,
}

/// What to print and the exit code.
pub(super) struct Printed {
    /// Printed on stdout.
    pub text: String,
    /// The exit code.
    pub code: u8,
}

fn failure(error: ScenarioError) -> Failure {
    let kind = match error {
        ScenarioError::Unknown { .. } => "scenario",
        ScenarioError::Invalid { .. } => "scenario_file",
        ScenarioError::Machine(_) => "machine_description",
        ScenarioError::Simulation(_) => "simulation",
        ScenarioError::Record(_) => "recording",
    };
    Failure::input(kind, error.to_string())
}

pub(super) fn run(command: SimCommand) -> Result<Printed, Failure> {
    match command {
        SimCommand::Run(args) => {
            let loaded = scenario::load(&args.scenario).map_err(failure)?;
            let load_model = args
                .load_model
                .as_deref()
                .map(|name| {
                    LoadModelChoice::parse(name)
                        .map_err(|why| Failure::usage(format!("--load-model: {why}")))
                })
                .transpose()?;
            let options = RunOptions {
                machine: args.machine,
                seed: args.seed,
                out: args.out,
                trace: args.trace,
                load_model,
                keep_trace: false,
            };
            let result = scenario::run(&loaded, &options).map_err(failure)?;
            let code = if result.passed() { 0 } else { 4 };
            let text = if args.json {
                result.to_json().to_string()
            } else {
                summary(&result)
            };
            Ok(Printed { text, code })
        }
        SimCommand::List(args) => {
            let mut list = Vec::new();
            for (name, _) in BUILTIN {
                let s = scenario::load(name).map_err(failure)?;
                list.push(json!({"name": name, "title": s.file.title, "reproduces": s.file.reproduces, "machine": s.file.machine, "duration_s": s.file.duration_s}));
            }
            let text = if args.json {
                Value::from(list).to_string()
            } else {
                list.iter()
                    .map(|s| {
                        format!(
                            "{:<26} {}  ({})",
                            s["name"].as_str().unwrap_or_default(),
                            s["title"].as_str().unwrap_or_default(),
                            s["reproduces"].as_str().unwrap_or_default()
                        )
                    })
                    .collect::<Vec<_>>()
                    .join("\n")
            };
            Ok(Printed { text, code: 0 })
        }
    }
}

fn summary(r: &RunResult) -> String {
    let mut lines = vec![format!(
        "{}: {:.1} s simulated in {:.2} s ({:.0}× real time): {}",
        r.scenario,
        r.sim_time_s,
        r.wall_time_s,
        r.sim_time_s / r.wall_time_s.max(1e-9),
        if r.passed() { "passed" } else { "FAILED" }
    )];
    for m in &r.metrics {
        let bound = match (m.min, m.max) {
            (Some(lo), Some(hi)) => format!("in [{lo}, {hi}]"),
            (Some(lo), None) => format!("≥ {lo}"),
            (None, Some(hi)) => format!("≤ {hi}"),
            (None, None) => String::new(),
        };
        lines.push(format!(
            "  {} {:<34} {:>14.6} {}",
            if m.passed { "ok  " } else { "FAIL" },
            m.name,
            m.value,
            bound
        ));
    }
    for e in &r.events {
        lines.push(format!("  event {:>9.3} s {} {}", e.t_s, e.kind, e.detail));
    }
    if let Some(rec) = r.recorded {
        lines.push(format!(
            "  recorded {} messages ({} dropped)",
            rec.messages, rec.dropped
        ));
    }
    lines.join("\n")
}
