//! The scene as binary glTF 2.0 (GLB): one node per scene node, named as in the scene
//! (joint nodes after their joints, with `extras` giving the joint index, axis, rest angle
//! and limits: a client poses the machine by setting a joint node's rotation to `Rz(θ)`),
//! linkage pieces as their own nodes at the rest pose (with `extras` naming the pins they
//! span), PBR metallic-roughness materials, and a root that turns the scene's Z-up into
//! glTF's Y-up.

use super::mesh::Mesh;
use super::{Linkage3d, MATERIALS, Model, PieceKind};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use serde_json::{Value, json};

/// Growing buffer, views and accessors.
#[derive(Default)]
struct Binary {
    bytes: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Binary {
    fn align(&mut self) {
        while !self.bytes.len().is_multiple_of(4) {
            self.bytes.push(0);
        }
    }

    fn view(&mut self, data: &[u8], target: u32) -> usize {
        self.align();
        let offset = self.bytes.len();
        self.bytes.extend_from_slice(data);
        self.views.push(
            json!({"buffer": 0, "byteOffset": offset, "byteLength": data.len(), "target": target}),
        );
        self.views.len() - 1
    }

    fn vec3(&mut self, values: &[[f32; 3]], bounds: bool) -> usize {
        let data: Vec<u8> = values
            .iter()
            .flatten()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let view = self.view(&data, 34962);
        let mut accessor = json!({"bufferView": view, "componentType": 5126, "count": values.len(), "type": "VEC3"});
        if bounds {
            let (lo, hi) = values.iter().fold(
                ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]),
                |(lo, hi), p| {
                    (
                        [lo[0].min(p[0]), lo[1].min(p[1]), lo[2].min(p[2])],
                        [hi[0].max(p[0]), hi[1].max(p[1]), hi[2].max(p[2])],
                    )
                },
            );
            accessor["min"] = json!(lo);
            accessor["max"] = json!(hi);
        }
        self.accessors.push(accessor);
        self.accessors.len() - 1
    }

    fn indices(&mut self, values: &[u32]) -> usize {
        let data: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let view = self.view(&data, 34963);
        self.accessors.push(json!({"bufferView": view, "componentType": 5125, "count": values.len(), "type": "SCALAR"}));
        self.accessors.len() - 1
    }

    /// A glTF mesh of these primitives (empty ones left out); `None` if none is left.
    fn mesh(
        &mut self,
        name: &str,
        parts: &[(usize, Mesh)],
        meshes: &mut Vec<Value>,
    ) -> Option<usize> {
        let primitives: Vec<Value> = parts
            .iter()
            .filter(|(_, m)| !m.indices.is_empty())
            .map(|(material, m)| {
                let position = self.vec3(&m.positions, true);
                let normal = self.vec3(&m.normals, false);
                let indices = self.indices(&m.indices);
                json!({"attributes": {"POSITION": position, "NORMAL": normal}, "indices": indices, "material": material, "mode": 4})
            })
            .collect();
        if primitives.is_empty() {
            return None;
        }
        meshes.push(json!({"name": name, "primitives": primitives}));
        Some(meshes.len() - 1)
    }
}

fn trs(local: &Isometry3<f64>) -> (Value, Value) {
    let t = local.translation.vector;
    let q = local.rotation;
    (json!([t.x, t.y, t.z]), json!([q.i, q.j, q.k, q.w]))
}

/// The GLB of `model` at its rest pose, with its world (world frame) if given: the ground and
/// rocks in the root node's mesh, each tree a child node `tree-{i}` at its trunk's foot
/// (`extras.tree` its index in the world), so that a client can move it.
pub fn glb(
    model: &Model,
    machine: &control_core::machine::Machine,
    world: &crate::world::WorldMeshes,
) -> Vec<u8> {
    let mut bin = Binary::default();
    let mut meshes = Vec::new();
    let posed = model.pose(&model.home_rad);
    // Node 0: Z-up → Y-up. Scene node k is glTF node k + 1; pieces follow.
    let first_piece = model.nodes.len() + 1;
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); model.nodes.len()];
    for (i, node) in model.nodes.iter().enumerate() {
        if let Some(parent) = node.parent {
            children[parent].push(i + 1);
        }
    }
    for (k, piece) in model.pieces.iter().enumerate() {
        children[piece.parent].push(first_piece + k);
    }
    let first_tree = first_piece + model.pieces.len();
    if !model.nodes.is_empty() {
        children[0].extend((0..world.trees.len()).map(|t| first_tree + t));
    }
    let up = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -std::f64::consts::FRAC_PI_2);
    let mut nodes = vec![json!({
        "name": "hydrotwin",
        "rotation": [up.i, up.j, up.k, up.w],
        "children": [1],
        "extras": {"machine": model.machine, "frame": "the scene is Z-up in metres, the ground at z = 0; this node turns it Y-up"},
    })];
    for (i, node) in model.nodes.iter().enumerate() {
        let mut local = node.local;
        let mut extras = json!({});
        if let Some(j) = node.joint {
            let home = model.home_rad.get(j).copied().unwrap_or(0.0);
            local *= UnitQuaternion::from_axis_angle(&Vector3::z_axis(), home);
            // A continuous joint (the swing) has none.
            let limits = match machine.joints.get(j).map(|joint| joint.limit) {
                Some(l) if !l.continuous => json!([l.min_rad, l.max_rad]),
                _ => Value::Null,
            };
            extras = json!({"joint": j, "axis": [0.0, 0.0, 1.0], "home_rad": home, "limits_rad": limits,
                            "pose": "set this node's rotation to Rz(θ) (radians)"});
        }
        let (translation, rotation) = trs(&local);
        let mut n = json!({"name": node.name, "translation": translation, "rotation": rotation, "extras": extras});
        let mut parts = node.meshes.clone();
        if i == 0 {
            parts.extend(world.fixed.iter().cloned());
        }
        if let Some(mesh) = bin.mesh(&node.name, &parts, &mut meshes) {
            n["mesh"] = json!(mesh);
        }
        if !children[i].is_empty() {
            n["children"] = json!(children[i]);
        }
        nodes.push(n);
    }
    for (k, piece) in model.pieces.iter().enumerate() {
        let parent_world = posed.nodes[piece.parent];
        let local = parent_world.inverse() * posed.pieces[k];
        let (translation, rotation) = trs(&local);
        let kind = match piece.kind {
            PieceKind::Barrel => "barrel",
            PieceKind::Rod => "rod",
            PieceKind::Bar => "bar",
        };
        let joint = &model.nodes[model.joint_nodes[piece.joint]].name;
        let extras = match &model.linkages[piece.joint] {
            Linkage3d::TwoBar(pins) => json!({
                "kind": kind, "joint": joint, "linkage": "two_bar",
                "base_pin_in_parent_of_joint_m": [pins.base_m.x, pins.base_m.y, pins.base_m.z],
                "rod_pin_in_joint_m": [pins.rod_m.x, pins.rod_m.y, pins.rod_m.z],
                "pose": "barrel at the base pin, rod at the rod pin, each with +X towards the other",
            }),
            Linkage3d::FourBar(f) => json!({
                "kind": kind, "joint": joint, "linkage": "four_bar",
                "r_m": f.r_m, "gamma_rad": f.gamma_rad, "alpha_rad": f.alpha_rad, "l_m": f.l_m,
                "crank_angle_at_zero_rad": f.crank_angle_at_zero_rad, "assembly": f.assembly,
                "pose": "pins A, C, D, E of the four-bar in the parent's XY plane",
            }),
            Linkage3d::None => json!({"kind": kind, "joint": joint}),
        };
        let mut n = json!({"name": piece.name, "translation": translation, "rotation": rotation, "extras": extras});
        if let Some(mesh) = bin.mesh(&piece.name, std::slice::from_ref(&piece.mesh), &mut meshes) {
            n["mesh"] = json!(mesh);
        }
        nodes.push(n);
    }
    if !model.nodes.is_empty() {
        // The root node's frame is the world's; a tree stands upright at its foot.
        for (t, tree) in world.trees.iter().enumerate() {
            let name = format!("tree-{t}");
            let mut n = json!({"name": name, "translation": tree.foot_m, "extras": {"tree": t,
                "pose": "the tree's foot; rotate about it to fell the tree"}});
            if let Some(mesh) = bin.mesh(&name, &tree.parts, &mut meshes) {
                n["mesh"] = json!(mesh);
            }
            nodes.push(n);
        }
    }
    container(&model.machine, nodes, meshes, bin)
}

/// One body's `parts` (meshes in its frame, Z-up) as a GLB of their own, under a root that
/// turns them Y-up (a URDF link's visual: [`super::urdf`]).
pub fn part_glb(name: &str, parts: &[(usize, Mesh)]) -> Vec<u8> {
    let mut bin = Binary::default();
    let mut meshes = Vec::new();
    let up = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -std::f64::consts::FRAC_PI_2);
    let mut nodes = vec![json!({
        "name": name,
        "rotation": [up.i, up.j, up.k, up.w],
        "extras": {"frame": "the link's frame is Z-up in metres; this node turns it Y-up"},
    })];
    if let Some(mesh) = bin.mesh(name, parts, &mut meshes) {
        nodes[0]["mesh"] = json!(mesh);
    }
    container(name, nodes, meshes, bin)
}

/// The scene's PBR metallic-roughness materials, by index.
fn materials() -> Vec<Value> {
    MATERIALS
        .iter()
        .map(|m| {
            json!({"name": m.name, "pbrMetallicRoughness": {
                "baseColorFactor": m.base_color, "metallicFactor": m.metallic, "roughnessFactor": m.roughness}})
        })
        .collect()
}

/// The GLB of scene `scene` whose root is node 0: the header, the JSON chunk (the document
/// with the scene's materials; space-padded) and the binary chunk.
fn container(scene: &str, nodes: Vec<Value>, meshes: Vec<Value>, mut bin: Binary) -> Vec<u8> {
    bin.align();
    let document = json!({
        "asset": {"version": "2.0", "generator": format!("hydrotwin {}", env!("CARGO_PKG_VERSION"))},
        "scene": 0,
        "scenes": [{"name": scene, "nodes": [0]}],
        "nodes": nodes,
        "meshes": meshes,
        "materials": materials(),
        "accessors": bin.accessors,
        "bufferViews": bin.views,
        "buffers": [{"byteLength": bin.bytes.len()}],
    });
    let mut text = document.to_string().into_bytes();
    while !text.len().is_multiple_of(4) {
        text.push(b' ');
    }
    let total = 12 + 8 + text.len() + 8 + bin.bytes.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(text.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&text);
    out.extend_from_slice(&(bin.bytes.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&bin.bytes);
    out
}
