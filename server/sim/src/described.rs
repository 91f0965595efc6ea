//! What a recording keeps of its machine, so that it describes itself: the machine file as
//! it was read, the URDF and the twin's GLB (in its world), as MCAP attachments.

use crate::machines;
use control_core::machine::Machine;
use control_core::sim::Environment;
use hydrotwin_record::Attachment;
use hydrotwin_scene::{Model, environment, gltf, urdf};

/// The attachments for a recording of `machine` (named by `spec`, a built-in ID or a path)
/// in `world`: `machine.toml`, `robot.urdf` and `model.glb`. A machine file that can no
/// longer be read is left out.
pub fn machine_attachments(spec: &str, machine: &Machine, world: &Environment) -> Vec<Attachment> {
    let model = Model::build(machine);
    let mut attachments = Vec::new();
    if let Ok(text) = machines::source(spec) {
        attachments.push(Attachment {
            name: "machine.toml".into(),
            media_type: "application/toml".into(),
            data: text.into_bytes(),
        });
    }
    attachments.push(Attachment {
        name: "robot.urdf".into(),
        media_type: "application/xml".into(),
        data: urdf::urdf(machine, &model, "meshes/").xml.into_bytes(),
    });
    let meshes = environment(world, machine.undercarriage.base_height_m, 25.0);
    attachments.push(Attachment {
        name: "model.glb".into(),
        media_type: "model/gltf-binary".into(),
        data: gltf::glb(&model, machine, &meshes),
    });
    attachments
}
