//! The `hydrotwin` command line. Every command prints JSON on stdout (`sim` prints a summary
//! unless `--json`). Exit codes: 0 success, 1 an input that cannot be used (machine
//! description, data or scenario file, identification, a simulation that cannot continue),
//! 2 usage errors, 3 a kinematic or force error at the given joints, 4 a scenario metric out
//! of its bounds.

mod analyze;
mod export;
mod force;
mod identify;
mod kin;
mod mcap;
mod report;
mod rig;
mod serve;
mod sim;
mod snapshot;

use clap::{Args, Parser, Subcommand};
use control_core::machine::Machine;
use hydrotwin_sim::machines;
use serde_json::{Value, json};
use std::io::Write;
use std::process::ExitCode;

/// Force-reflecting resolved-motion teleoperation of hydraulic excavators and
/// feller-bunchers: server, digital twin and tools.
#[derive(Debug, Parser)]
#[command(name = "hydrotwin", version, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Usage errors as the JSON error envelope on stdout, as every other error (the default
    /// when stdout is not a terminal).
    #[arg(long, global = true)]
    json_errors: bool,
    /// How `serve`, `hub` and `rig` write their logs on stderr: `text` (`key=value`) or
    /// `json` (one object a line) [default: the config file's `log_format`, else text].
    #[arg(long, global = true, value_name = "text|json")]
    log_format: Option<hydrotwin_serve::LogFormat>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Kinematics: forward and closed-form inverse (thesis chapter 2).
    #[command(subcommand)]
    Kin(kin::KinCommand),
    /// Endpoint force from joint angles and cylinder pressures (thesis 6.1, 6.6).
    Force(force::ForceArgs),
    /// Network analysis (thesis chapter 3) and the stiffness-feedback certificate (4.14).
    #[command(subcommand)]
    Analyze(analyze::AnalyzeCommand),
    /// Identify the load-model parameters by recursive least squares from a CSV or MCAP
    /// recording (thesis 6.1.3).
    Identify(identify::IdentifyArgs),
    /// Recordings: rebuild one cut short.
    #[command(subcommand)]
    Mcap(mcap::McapCommand),
    /// The simulated machine behind the hardware protocol over UDP (for testing the hardware
    /// backend), with injectable loss, delay, duplication, corruption and freezing.
    Rig(rig::RigArgs),
    /// A new random key for a machine link (docs/hardware-protocol.md), written to a file
    /// readable by its owner only.
    LinkKey(rig::LinkKeyArgs),
    /// A PNG of the twin at given joints or at a moment of a recording (offscreen wgpu).
    Snapshot(snapshot::SnapshotArgs),
    /// Serve live sessions over HTTP and foxglove.websocket.v1 (until SIGINT / SIGTERM).
    Serve(serve::ServeArgs),
    /// Serve the site console for supervisors: every server and session of a site on its NATS
    /// bus, their telemetry relayed, e-stops over the bus (until SIGINT / SIGTERM).
    Hub(serve::HubArgs),
    /// Simulated scenarios: thesis experiments with their metrics.
    #[command(subcommand)]
    Sim(sim::SimCommand),
    /// A trainee's training report (PDF) from a server's catalog.
    Report(report::ReportArgs),
    /// A machine in the formats other tools read (URDF).
    #[command(subcommand)]
    Export(export::ExportCommand),
}

/// `--machine`.
#[derive(Debug, Args)]
pub(crate) struct MachineArg {
    /// `excavator-cat215`, `feller-buncher-cat325`, or a path to a machine TOML file.
    #[arg(long)]
    machine: String,
}

/// Loads `--machine`; exit 1 if it cannot be loaded.
fn load(arg: &MachineArg) -> Result<Machine, Failure> {
    machines::load(&arg.machine).map_err(|e| Failure {
        code: 1,
        kind: "machine_description",
        message: e.to_string(),
    })
}

/// One value per joint from a list flag; exit 2 otherwise.
fn joints<const N: usize>(
    machine: &Machine,
    values: &[f64],
    flag: &str,
) -> Result<[f64; N], Failure> {
    <[f64; N]>::try_from(values).map_err(|_| {
        Failure::usage(format!(
            "{flag} needs {N} values for {} (one per joint), got {}",
            machine.id,
            values.len()
        ))
    })
}

pub use hydrotwin_sim::failure::Failure;

/// Structured logs (tracing) on stderr for the long-running commands, as `key=value` fields
/// or one JSON object a line; `RUST_LOG` filters them (default `info`).
fn init_logging(format: hydrotwin_serve::LogFormat) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let logs = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false);
    let _ = match format {
        hydrotwin_serve::LogFormat::Text => logs
            .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
            .try_init(),
        hydrotwin_serve::LogFormat::Json => logs.json().with_ansi(false).try_init(),
    };
}

/// A usage error clap found: the JSON error envelope on stdout, exit 2, when `--json-errors`
/// is among `args` or stdout is not a terminal; else clap's own text. Help and the version
/// print as they are.
fn usage_error(error: &clap::Error, args: &[std::ffi::OsString]) -> ExitCode {
    use clap::error::ErrorKind;
    let asked = args.iter().any(|a| a == "--json-errors");
    let shown = matches!(
        error.kind(),
        ErrorKind::DisplayHelp | ErrorKind::DisplayVersion
    );
    let as_json = asked || !std::io::IsTerminal::is_terminal(&std::io::stdout());
    if shown || !as_json {
        error.exit()
    }
    let text = error.render().to_string();
    let message = text.trim().trim_start_matches("error: ");
    let value = json!({"error": {"kind": "usage", "message": message}});
    let _ = writeln!(std::io::stdout(), "{value}");
    ExitCode::from(2)
}

/// Parses `args` and runs the command, printing its JSON on stdout.
pub fn run<I, T>(args: I) -> ExitCode
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let args: Vec<std::ffi::OsString> = args.into_iter().map(Into::into).collect();
    let cli = match Cli::try_parse_from(&args) {
        Ok(cli) => cli,
        Err(error) => return usage_error(&error, &args),
    };
    let json = |value: Value| sim::Printed {
        text: value.to_string(),
        code: 0,
    };
    if matches!(cli.command, Command::Rig(_)) {
        init_logging(cli.log_format.unwrap_or_default());
    }
    let result = match cli.command {
        Command::Kin(command) => kin::run(command).map(json),
        Command::Force(args) => force::run(args).map(json),
        Command::Identify(args) => identify::run(args).map(json),
        Command::Analyze(command) => analyze::run(command).map(json),
        Command::Sim(command) => sim::run(command),
        Command::Report(args) => report::run(args).map(json),
        Command::Serve(args) => serve::run(args, cli.log_format).map(json),
        Command::Hub(args) => serve::run_hub(args, cli.log_format).map(json),
        Command::Mcap(command) => mcap::run(command).map(json),
        Command::Rig(args) => rig::run_rig(args).map(json),
        Command::LinkKey(args) => rig::new_link_key(args).map(json),
        Command::Snapshot(args) => snapshot::run(args).map(json),
        Command::Export(command) => export::run(command).map(|exported| match exported {
            export::Exported::Document(text) => sim::Printed { text, code: 0 },
            export::Exported::Written(value) => json(value),
        }),
    };
    match result {
        Ok(printed) => {
            // A closed stdout (`| head`) is not an error of the command.
            let _ = writeln!(std::io::stdout(), "{}", printed.text);
            ExitCode::from(printed.code)
        }
        Err(failure) => {
            let value: Value = json!({"error": {"kind": failure.kind, "message": failure.message}});
            let _ = writeln!(std::io::stdout(), "{value}");
            ExitCode::from(failure.code)
        }
    }
}
