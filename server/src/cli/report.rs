//! `hydrotwin report`: a trainee's training report as a PDF, from a server's catalog.

use super::Failure;
use serde_json::{Value, json};
use std::path::PathBuf;

/// Write a trainee's training report (PDF: the attempt history, then each scenario's latest
/// attempt and its key plots) from a server's data directory.
#[derive(Debug, clap::Args)]
pub(super) struct ReportArgs {
    /// The trainee.
    #[arg(long)]
    trainee: String,
    /// Where to write the PDF.
    #[arg(long)]
    out: PathBuf,
    /// The server's data directory (its catalog `hydrotwin.sqlite`).
    #[arg(long, default_value = "data")]
    data_dir: PathBuf,
}

pub(super) fn run(args: ReportArgs) -> Result<Value, Failure> {
    let path = args.data_dir.join("hydrotwin.sqlite");
    if !path.is_file() {
        return Err(Failure::input(
            "catalog",
            format!(
                "{}: no catalog there (--data-dir names a server's data directory)",
                path.display()
            ),
        ));
    }
    let catalog = hydrotwin_serve::catalog::Catalog::open(&path)
        .map_err(|e| Failure::input("catalog", e.to_string()))?;
    let pdf =
        hydrotwin_serve::report::trainee_report(&catalog, &args.trainee).map_err(|e| match e {
            hydrotwin_serve::report::ReportError::NoTrainee(_) => {
                Failure::input("not_found", e.to_string())
            }
            other => Failure::input("report", other.to_string()),
        })?;
    std::fs::write(&args.out, &pdf)
        .map_err(|e| Failure::input("io", format!("{}: {e}", args.out.display())))?;
    Ok(json!({"trainee": args.trainee, "out": args.out, "bytes": pdf.len()}))
}
