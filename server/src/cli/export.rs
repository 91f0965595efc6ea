//! `hydrotwin export`: a machine in the formats other tools read.

use super::{Failure, MachineArg, load};
use hydrotwin_scene::{Model, urdf};
use serde_json::{Value, json};
use std::path::PathBuf;

#[derive(Debug, clap::Subcommand)]
pub(super) enum ExportCommand {
    /// The machine as URDF (ROS, RViz, Foxglove): one link per body, one joint per DH joint,
    /// the limits, rates, efforts and inertials of the machine file, and each body's mesh as
    /// a GLB in `meshes/` beside it.
    Urdf {
        #[command(flatten)]
        machine: MachineArg,
        /// Where to write the URDF (its meshes go to `meshes/` in the same folder); without
        /// it the URDF is printed and no mesh is written.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

/// What `run` prints: the URDF itself, or what was written.
pub(super) enum Exported {
    /// The document, for stdout.
    Document(String),
    /// The files written.
    Written(Value),
}

pub(super) fn run(command: ExportCommand) -> Result<Exported, Failure> {
    match command {
        ExportCommand::Urdf { machine, out } => {
            let machine = load(&machine)?;
            let model = Model::build(&machine);
            let described = urdf::urdf(&machine, &model, "meshes/");
            let Some(out) = out else {
                return Ok(Exported::Document(described.xml));
            };
            let write = |path: &std::path::Path, bytes: &[u8]| {
                std::fs::write(path, bytes).map_err(|e| {
                    Failure::input("output", format!("cannot write {}: {e}", path.display()))
                })
            };
            let dir = out
                .parent()
                .map(std::path::Path::to_path_buf)
                .unwrap_or_default();
            let mesh_dir = dir.join("meshes");
            std::fs::create_dir_all(&mesh_dir).map_err(|e| {
                Failure::input(
                    "output",
                    format!("cannot create {}: {e}", mesh_dir.display()),
                )
            })?;
            write(&out, described.xml.as_bytes())?;
            let mut meshes = Vec::new();
            for (name, glb) in &described.meshes {
                let path = mesh_dir.join(name);
                write(&path, glb)?;
                meshes.push(path.display().to_string());
            }
            Ok(Exported::Written(json!({
                "machine": machine.id,
                "urdf": out.display().to_string(),
                "meshes": meshes,
            })))
        }
    }
}
