//! `hydrotwin mcap`: tools for recordings.

use super::Failure;
use hydrotwin_record::recover;
use serde_json::{Value, json};
use std::path::PathBuf;

#[derive(Debug, clap::Subcommand)]
pub(super) enum McapCommand {
    /// Rebuild a recording cut short (a crash, `kill -9`) as a complete, indexed file.
    Recover {
        /// The cut file.
        file: PathBuf,
        /// Where to write (default: FILE with `.recovered.mcap`).
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

pub(super) fn run(command: McapCommand) -> Result<Value, Failure> {
    match command {
        McapCommand::Recover { file, out } => {
            let out = out.unwrap_or_else(|| file.with_extension("recovered.mcap"));
            if out == file {
                return Err(Failure::usage("--out must differ from the input"));
            }
            let r = recover(&file, &out).map_err(|e| Failure::input("recording", e.to_string()))?;
            Ok(json!({
                "input": file.display().to_string(),
                "output": out.display().to_string(),
                "messages": r.messages,
                "truncated": r.truncated,
                "skipped": r.skipped,
            }))
        }
    }
}
