//! What a recording and a stream say of their machine, so that they describe themselves: the
//! machine file as it was read, the URDF and the twin's GLB (in its world) as MCAP
//! attachments, `/tf`, the URDF's links posed, and `/scene`, what Foxglove's 3D panel draws.

use crate::machines;
use control_core::machine::Machine;
use control_core::sim::Environment;
use hydrotwin_record::{Attachment, topics};
use hydrotwin_scene::urdf::Frames;
use hydrotwin_scene::{Model, Overlays, environment, gltf, urdf};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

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

/// `/scene` (`foxglove.SceneUpdate`) of a machine in its world, for Foxglove's 3D panel, with
/// `/tf` posing the URDF's links.
///
/// - [`Scene::fixed`]: what stands still in its frame — each URDF link's model (its GLB,
///   frame-locked to the link), and in `ground` the world's ground, rocks and trees as they
///   stand at its start. A stream sends it to each client that subscribes; a recording first,
///   and then every [`Scene::FIXED_EVERY_NS`] so that a player that seeks finds it.
/// - [`Scene::moving`]: what moves besides the links, in `undercarriage` (C0), with every
///   frame — the cylinders and the bucket's four-bar (a cylinder each, between their pins),
///   the contact-force arrow at the tool with its size in kN, the commanded target's ghost
///   ([`Overlays`], as the renderer draws them).
pub struct Scene {
    model: Model,
    machine: Machine,
    /// Each URDF link with a visual and its GLB.
    links: Vec<(String, Vec<u8>)>,
    /// The world's solids in the ground frame.
    world: Vec<hydrotwin_scene::world::Solid>,
    /// Each linkage piece's diameter, m.
    piece_diameters_m: Vec<f64>,
    /// The undercarriage's node (C0).
    base_node: usize,
}

/// The base colour of the scene's material `index` (grey for one it does not have).
fn material_color(index: usize) -> [f32; 4] {
    hydrotwin_scene::MATERIALS
        .get(index)
        .map_or([0.5; 4], |m| m.base_color)
}

/// A material's colour as Foxglove's.
fn color(rgba: [f32; 4]) -> topics::Color {
    let [r, g, b, a] = rgba.map(|c| micro(f64::from(c)));
    topics::Color { r, g, b, a }
}

/// `v` to 6 decimals (µm, and a millionth of a unit quaternion): `/scene` is for the eye,
/// and its recorded size is mostly the digits past that.
fn micro(v: f64) -> f64 {
    (v * 1e6).round() / 1e6 + 0.0
}

/// `pose` as Foxglove's, to 6 decimals.
fn pose(pose: &Isometry3<f64>) -> topics::Pose {
    let (t, q) = (pose.translation.vector, pose.rotation);
    topics::Pose {
        position: topics::Vector3 {
            x: micro(t.x),
            y: micro(t.y),
            z: micro(t.z),
        },
        orientation: topics::Quaternion {
            x: micro(q.i),
            y: micro(q.j),
            z: micro(q.k),
            w: micro(q.w),
        },
    }
}

/// A cylinder of `diameter_m` along the segment `from → to` (Foxglove's runs along its Z,
/// centred), its diameter scaled by `from_scale` at `from` and `to_scale` at `to`.
fn cylinder(
    from: &Point3<f64>,
    to: &Point3<f64>,
    diameter_m: f64,
    scales: (f64, f64),
    rgba: [f32; 4],
) -> topics::CylinderPrimitive {
    let axis = to - from;
    let turn = UnitQuaternion::rotation_between(&Vector3::z(), &axis).unwrap_or_else(|| {
        // Straight down.
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    });
    let centre = Translation3::from(nalgebra::center(from, to).coords);
    topics::CylinderPrimitive {
        pose: pose(&Isometry3::from_parts(centre, turn)),
        size: topics::Vector3 {
            x: micro(diameter_m),
            y: micro(diameter_m),
            z: micro(axis.norm()),
        },
        bottom_scale: micro(scales.0),
        top_scale: micro(scales.1),
        color: color(rgba),
    }
}

impl Scene {
    /// How often a recording repeats [`Scene::fixed`], ns.
    pub const FIXED_EVERY_NS: u64 = 10_000_000_000;

    /// The scene of `machine` in `world`.
    pub fn new(machine: &Machine, world: &Environment) -> Self {
        let model = Model::build(machine);
        let links = urdf::urdf(machine, &model, "")
            .link_meshes()
            .map(|(link, glb)| (link.to_owned(), glb.to_vec()))
            .collect();
        let piece_diameters_m = model
            .pieces
            .iter()
            .map(|piece| {
                piece.mesh.1.bounds().map_or(0.1, |(lo, hi)| {
                    f64::from((hi[1] - lo[1]).max(hi[2] - lo[2]))
                })
            })
            .collect();
        let base_node = model
            .nodes
            .iter()
            .position(|n| n.name == urdf::BASE)
            .unwrap_or(0);
        Self {
            world: hydrotwin_scene::world::solids(world, machine.undercarriage.base_height_m, 25.0),
            model,
            machine: machine.clone(),
            links,
            piece_diameters_m,
            base_node,
        }
    }

    /// The machine's link models and the world at Unix time `stamp_ns`.
    pub fn fixed(&self, stamp_ns: u64) -> topics::SceneUpdate {
        use hydrotwin_scene::world::Shape;
        let at = topics::Time::from_unix_ns(stamp_ns);
        let mut entities: Vec<topics::SceneEntity> = self
            .links
            .iter()
            .map(|(link, glb)| {
                let mut e = topics::SceneEntity::new(
                    &format!("link/{link}"),
                    link,
                    at,
                    &[
                        ("what", "the machine's link"),
                        ("machine", &self.machine.id),
                    ],
                );
                e.models.push(topics::ModelPrimitive {
                    pose: pose(&Isometry3::identity()),
                    scale: topics::Vector3 {
                        x: 1.0,
                        y: 1.0,
                        z: 1.0,
                    },
                    color: color([1.0; 4]),
                    override_color: false,
                    url: String::new(),
                    media_type: "model/gltf-binary".into(),
                    data: glb.clone(),
                });
                e
            })
            .collect();
        let mut world = topics::SceneEntity::new(
            "world",
            urdf::ROOT,
            at,
            &[(
                "what",
                "the ground, rocks and trees as they stand at the start",
            )],
        );
        for solid in &self.world {
            let rgba = material_color(solid.material);
            match solid.shape {
                Shape::Cuboid { min, max } => world.cubes.push(topics::SolidPrimitive {
                    pose: pose(&Isometry3::translation(
                        (min[0] + max[0]) / 2.0,
                        (min[1] + max[1]) / 2.0,
                        (min[2] + max[2]) / 2.0,
                    )),
                    size: topics::Vector3 {
                        x: max[0] - min[0],
                        y: max[1] - min[1],
                        z: max[2] - min[2],
                    },
                    color: color(rgba),
                }),
                Shape::Sphere { centre, radius_m } => world.spheres.push(topics::SolidPrimitive {
                    pose: pose(&Isometry3::translation(centre.x, centre.y, centre.z)),
                    size: topics::Vector3 {
                        x: 2.0 * radius_m,
                        y: 2.0 * radius_m,
                        z: 2.0 * radius_m,
                    },
                    color: color(rgba),
                }),
                Shape::Frustum {
                    from,
                    to,
                    from_radius_m,
                    to_radius_m,
                } => {
                    let widest = from_radius_m.max(to_radius_m).max(f64::MIN_POSITIVE);
                    world.cylinders.push(cylinder(
                        &from,
                        &to,
                        2.0 * widest,
                        (from_radius_m / widest, to_radius_m / widest),
                        rgba,
                    ));
                }
            }
        }
        entities.push(world);
        topics::SceneUpdate {
            deletions: Vec::new(),
            entities,
        }
    }

    /// What moves besides the links at joints `q_rad` (measured), with `overlays` (the force
    /// estimate and the target, [`Overlays::from_state`]), at Unix time `stamp_ns`.
    pub fn moving(&self, q_rad: &[f64], overlays: &Overlays, stamp_ns: u64) -> topics::SceneUpdate {
        use hydrotwin_scene::overlays::{ForceArrow, GHOST_COLOR, GHOST_RADIUS_M};
        let at = topics::Time::from_unix_ns(stamp_ns);
        let posed = self.model.pose(q_rad);
        let c0 = posed
            .nodes
            .get(self.base_node)
            .copied()
            .unwrap_or_else(Isometry3::identity)
            .inverse();
        let mut linkage = topics::SceneEntity::new(
            "linkage",
            urdf::BASE,
            at,
            &[("what", "the cylinders and the four-bar, between their pins")],
        );
        for ((piece, at_pin), diameter) in self
            .model
            .pieces
            .iter()
            .zip(&posed.pieces)
            .zip(&self.piece_diameters_m)
        {
            let placed = c0 * at_pin;
            let rgba = material_color(piece.mesh.0);
            linkage.cylinders.push(cylinder(
                &(placed * Point3::origin()),
                &(placed * Point3::new(piece.length_m, 0.0, 0.0)),
                *diameter,
                (1.0, 1.0),
                rgba,
            ));
        }
        let mut force = topics::SceneEntity::new(
            "force",
            urdf::BASE,
            at,
            &[(
                "what",
                "the contact force's estimate at the tool, 1 m per 20 kN",
            )],
        );
        let tool = self
            .model
            .joint_nodes
            .len()
            .checked_sub(1)
            .and_then(|j| self.model.mount_pose(&posed, j))
            .map(|t| c0 * Point3::from(t.translation.vector));
        if let (Some(arrow), Some(tool)) = (overlays.force_arrow(), tool) {
            let turn = UnitQuaternion::rotation_between(&Vector3::x(), &arrow.direction)
                .unwrap_or_else(|| {
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI)
                });
            let tail = Isometry3::from_parts(Translation3::from(tool.coords), turn);
            force.arrows.push(topics::ArrowPrimitive {
                pose: pose(&tail),
                shaft_length: micro(arrow.length_m * ForceArrow::SHAFT_SHARE),
                shaft_diameter: 2.0 * ForceArrow::SHAFT_RADIUS_M,
                head_length: micro(arrow.length_m * (1.0 - ForceArrow::SHAFT_SHARE)),
                head_diameter: 2.0 * ForceArrow::HEAD_RADIUS_M,
                color: color(ForceArrow::COLOR),
            });
            let tip = tool + arrow.direction.into_inner() * (arrow.length_m + 0.3);
            force.texts.push(topics::TextPrimitive {
                pose: pose(&Isometry3::translation(tip.x, tip.y, tip.z)),
                billboard: true,
                font_size: 14.0,
                scale_invariant: true,
                color: color(ForceArrow::COLOR),
                text: format!("{:.1} kN", arrow.magnitude_n / 1e3),
            });
        }
        let mut target = topics::SceneEntity::new(
            "target",
            urdf::BASE,
            at,
            &[("what", "the commanded target of the tool")],
        );
        if let Some(t) = overlays.target_m {
            let d = 2.0 * GHOST_RADIUS_M;
            target.spheres.push(topics::SolidPrimitive {
                pose: pose(&Isometry3::translation(t.x, t.y, t.z)),
                size: topics::Vector3 { x: d, y: d, z: d },
                color: color(GHOST_COLOR),
            });
        }
        topics::SceneUpdate {
            deletions: Vec::new(),
            entities: vec![linkage, force, target],
        }
    }

    /// The overlays of a session's state on this machine ([`Overlays::from_state`]).
    pub fn overlays(&self, joints_rad: &[f64], force: &[f64], target: &[f64]) -> Overlays {
        Overlays::from_state(&self.machine, joints_rad, force, target, None)
    }
}
