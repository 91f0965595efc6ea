//! What a recording and a stream say of their machine, so that they describe themselves: the
//! machine file as it was read, the URDF and the twin's GLB (in its world) as MCAP
//! attachments, and `/tf`, the URDF's links posed.

use crate::machines;
use control_core::machine::Machine;
use control_core::sim::Environment;
use hydrotwin_record::{Attachment, topics};
use hydrotwin_scene::urdf::Frames;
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

/// `/tf` at Unix time `stamp_ns`: every URDF link of `frames` posed by joints `q_rad` and the
/// base's `(roll, pitch, heave)` (none for a file without the tilt); empty where an angle is
/// not finite.
pub fn transforms(
    frames: &Frames,
    q_rad: &[f64],
    base: Option<(f64, f64, f64)>,
    stamp_ns: u64,
) -> topics::FrameTransforms {
    let timestamp = topics::Time::from_unix_ns(stamp_ns);
    topics::FrameTransforms {
        transforms: frames
            .poses(q_rad, base)
            .into_iter()
            .map(|link| {
                let t = link.pose.translation.vector;
                let q = link.pose.rotation;
                topics::FrameTransform {
                    timestamp,
                    parent_frame_id: link.parent.to_owned(),
                    child_frame_id: link.child.to_owned(),
                    translation: topics::Vector3 {
                        x: t.x,
                        y: t.y,
                        z: t.z,
                    },
                    rotation: topics::Quaternion {
                        x: q.i,
                        y: q.j,
                        z: q.k,
                        w: q.w,
                    },
                }
            })
            .collect(),
    }
}
