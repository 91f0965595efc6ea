//! The `hydrotwin` command line. Every command prints JSON on stdout. Exit codes: 0 success,
//! 1 a machine description that cannot be loaded, 2 usage errors, 3 a kinematic error.

mod kin;

use clap::{Parser, Subcommand};
use serde_json::{Value, json};
use std::process::ExitCode;

/// Force-reflecting resolved-motion teleoperation of hydraulic excavators and
/// feller-bunchers: server, digital twin and tools.
#[derive(Debug, Parser)]
#[command(name = "hydrotwin", version, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Kinematics: forward and closed-form inverse (thesis chapter 2).
    #[command(subcommand)]
    Kin(kin::KinCommand),
}

/// A command's failure: its exit code and the JSON error object.
#[derive(Debug)]
pub struct Failure {
    /// Process exit code.
    pub code: u8,
    /// `kind` in the JSON error.
    pub kind: &'static str,
    /// Human-readable explanation.
    pub message: String,
}

impl Failure {
    /// Exit 2: the arguments are wrong.
    pub fn usage(message: impl Into<String>) -> Self {
        Self {
            code: 2,
            kind: "usage",
            message: message.into(),
        }
    }
}

/// Parses `args` and runs the command, printing its JSON on stdout.
pub fn run<I, T>(args: I) -> ExitCode
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let cli = match Cli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(error) => error.exit(),
    };
    let result = match cli.command {
        Command::Kin(command) => kin::run(command),
    };
    match result {
        Ok(value) => {
            println!("{value}");
            ExitCode::SUCCESS
        }
        Err(failure) => {
            let value: Value = json!({"error": {"kind": failure.kind, "message": failure.message}});
            println!("{value}");
            ExitCode::from(failure.code)
        }
    }
}
