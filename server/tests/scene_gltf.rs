//! The twin's scene and its glTF: posing the joint nodes by joint angle reproduces the DH
//! kinematics; every cylinder's pins are as far apart as the linkage geometry says at every
//! angle; the GLB is valid glTF 2.0 (read back with the `gltf` crate), names every joint,
//! mount and linkage piece, carries PBR materials and accessor bounds, stands on the ground,
//! and a client that sets the joint nodes' rotations to Rz(θ) puts the tool where the forward
//! kinematics does.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use control_core::hydraulics::{Actuator, Linkage};
use control_core::machine::{Arm, Machine};
use hydrotwin::scene::{Linkage3d, Model, PieceKind, frames_match, gltf::glb};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

fn machines() -> Vec<Machine> {
    ["excavator-cat215", "feller-buncher-cat325"]
        .iter()
        .map(|id| hydrotwin::machines::load(id).unwrap())
        .collect()
}

/// Poses spread over each joint's range (the swing over a turn).
fn poses(machine: &Machine, count: usize) -> Vec<Vec<f64>> {
    (0..count)
        .map(|k| {
            machine
                .joints
                .iter()
                .enumerate()
                .map(|(j, joint)| {
                    let t = ((k * 7 + j * 3) % count) as f64 / (count - 1) as f64;
                    if joint.limit.continuous {
                        -3.0 + 6.0 * t
                    } else {
                        let l = joint.limit;
                        l.min_rad + (l.max_rad - l.min_rad) * (0.02 + 0.96 * t)
                    }
                })
                .collect()
        })
        .collect()
}

#[test]
fn joint_nodes_are_the_kinematics_and_cylinders_follow_the_linkages() {
    for machine in machines() {
        let model = Model::build(&machine);
        let base = machine.undercarriage.base_height_m;
        for q in poses(&machine, 12) {
            let ok = match &machine.arm {
                Arm::Excavator(a) => {
                    frames_match(&model, a.chain(), &q.clone().try_into().unwrap(), base)
                }
                Arm::FellerBuncher(a) => {
                    frames_match(&model, a.chain(), &q.clone().try_into().unwrap(), base)
                }
            };
            assert!(
                ok,
                "{}: the scene's frames are not the DH frames at {q:?}",
                machine.id
            );
            let posed = model.pose(&q);
            for (k, piece) in model.pieces.iter().enumerate() {
                if piece.kind != PieceKind::Barrel {
                    continue;
                }
                let Actuator::Cylinder { linkage, .. } = &machine.actuators[piece.joint] else {
                    panic!("a barrel on a joint without a cylinder");
                };
                let expected = linkage.geometry(q[piece.joint]).unwrap().length_m;
                // The rod piece follows its barrel.
                let rod = model
                    .pieces
                    .iter()
                    .position(|p| p.kind == PieceKind::Rod && p.joint == piece.joint)
                    .unwrap();
                let (b, r) = (posed.pieces[k], posed.pieces[rod]);
                let between = r.translation.vector - b.translation.vector;
                assert!(
                    (between.norm() - expected).abs() < 1e-9,
                    "{} {}: pins {} m apart, the linkage says {expected} m",
                    machine.id,
                    piece.name,
                    between.norm()
                );
                // Each along the line between the pins, towards the other.
                let axis = b.rotation * Vector3::x();
                assert!((axis - between.normalize()).norm() < 1e-9);
                let axis = r.rotation * Vector3::x();
                assert!((axis + between.normalize()).norm() < 1e-9);
                match (&model.linkages[piece.joint], linkage) {
                    (Linkage3d::TwoBar(_), Linkage::TwoBar(_))
                    | (Linkage3d::FourBar(_), Linkage::FourBar(_)) => {}
                    other => panic!("linkage kinds differ: {other:?}"),
                }
            }
        }
        let barrels = model
            .pieces
            .iter()
            .filter(|p| p.kind == PieceKind::Barrel)
            .count();
        assert_eq!(
            barrels, 3,
            "{}: boom, stick and bucket/tilt cylinders",
            machine.id
        );
    }
}

/// The world transform of glTF node `index` with joint nodes turned to `q` (as a client
/// does), composing the nodes' TRS from the root.
fn world_of(doc: &gltf::Document, index: usize, q: &[f64]) -> Isometry3<f64> {
    let mut parent = vec![None; doc.nodes().count()];
    for n in doc.nodes() {
        for c in n.children() {
            parent[c.index()] = Some(n.index());
        }
    }
    let mut chain = vec![index];
    while let Some(p) = parent[*chain.last().unwrap()] {
        chain.push(p);
    }
    let mut world = Isometry3::identity();
    for &i in chain.iter().rev() {
        let node = doc.nodes().nth(i).unwrap();
        let (t, r, _) = node.transform().decomposed();
        let mut rotation = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            f64::from(r[3]),
            f64::from(r[0]),
            f64::from(r[1]),
            f64::from(r[2]),
        ));
        if let Some(j) = node
            .extras()
            .as_ref()
            .and_then(|e| serde_json::from_str::<serde_json::Value>(e.get()).ok())
            .and_then(|e| e["joint"].as_u64())
        {
            rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), q[j as usize]);
        }
        let t = Translation3::new(f64::from(t[0]), f64::from(t[1]), f64::from(t[2]));
        world *= Isometry3::from_parts(t, rotation);
    }
    world
}

#[test]
fn the_glb_is_valid_named_and_poses_like_the_kinematics() {
    for machine in machines() {
        let model = Model::build(&machine);
        let bytes = glb(&model, &machine, &hydrotwin::scene::WorldMeshes::default());
        let file = gltf::Gltf::from_slice(&bytes).expect("valid glTF 2.0");
        let blob = file.blob.clone().expect("a binary chunk");
        let doc = &file.document;
        let names: Vec<String> = doc
            .nodes()
            .filter_map(|n| n.name().map(str::to_owned))
            .collect();
        for joint in &machine.joints {
            assert!(
                names.contains(&joint.name),
                "{}: no node {}",
                machine.id,
                joint.name
            );
            assert!(names.contains(&format!("{}_mount", joint.name)));
        }
        for piece in [
            "boom_cylinder_barrel",
            "boom_cylinder_rod",
            "stick_cylinder_barrel",
            "stick_cylinder_rod",
        ] {
            assert!(
                names.iter().any(|n| n == piece),
                "{}: no {piece}",
                machine.id
            );
        }
        let four_bar = if matches!(machine.arm, Arm::Excavator(_)) {
            "bucket"
        } else {
            "tilt"
        };
        for piece in ["side_link", "h_link", "cylinder_barrel"] {
            assert!(
                names.contains(&format!("{four_bar}_{piece}")),
                "{}: no {four_bar}_{piece}",
                machine.id
            );
        }
        assert_eq!(doc.materials().count(), 10);
        assert!(
            doc.materials()
                .all(|m| m.name().is_some()
                    && m.pbr_metallic_roughness().base_color_factor()[3] > 0.0)
        );

        // Every primitive: positions with bounds, normals of unit length, indices in range.
        let mut lowest = f64::INFINITY;
        let mut extent = (f64::INFINITY, f64::NEG_INFINITY);
        let q = model.home_rad.clone();
        for node in doc.nodes() {
            let Some(mesh) = node.mesh() else { continue };
            let world = world_of(doc, node.index(), &q);
            for primitive in mesh.primitives() {
                let position = primitive.get(&gltf::Semantic::Positions).unwrap();
                assert!(position.min().is_some() && position.max().is_some());
                let reader = primitive.reader(|_| Some(&blob[..]));
                let positions: Vec<[f32; 3]> = reader.read_positions().unwrap().collect();
                let normals: Vec<[f32; 3]> = reader.read_normals().unwrap().collect();
                assert_eq!(positions.len(), normals.len());
                assert!(normals.iter().all(|n| {
                    ((n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt() - 1.0).abs() < 1e-3
                }));
                let indices: Vec<u32> = reader.read_indices().unwrap().into_u32().collect();
                assert!(indices.iter().all(|&i| (i as usize) < positions.len()));
                for p in &positions {
                    let w = world * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
                    lowest = lowest.min(w.y); // Y is up in glTF
                    extent = (extent.0.min(w.x), extent.1.max(w.x));
                }
            }
        }
        assert!(
            lowest.abs() < 1e-3,
            "{}: the tracks stand on the ground (lowest y {lowest})",
            machine.id
        );
        assert!(
            extent.1 - extent.0 > 6.0,
            "{}: {extent:?} along the boom",
            machine.id
        );

        // A client turning the joint nodes gets the forward kinematics.
        for q in poses(&machine, 8) {
            let n = machine.joints.len();
            let last_mount = doc
                .nodes()
                .find(|node| node.name() == Some(&format!("{}_mount", machine.joints[n - 1].name)))
                .unwrap();
            let tool = world_of(doc, last_mount.index(), &q);
            let end = match &machine.arm {
                Arm::Excavator(a) => a.chain().end_in_base(&q.clone().try_into().unwrap()),
                Arm::FellerBuncher(a) => a.chain().end_in_base(&q.clone().try_into().unwrap()),
            };
            let e = end.translation.vector;
            let base = machine.undercarriage.base_height_m;
            // Z-up (x, y, z + base) is Y-up (x, z + base, −y).
            let expected = Vector3::new(e.x, e.z + base, -e.y);
            assert!(
                (tool.translation.vector - expected).norm() < 1e-4,
                "{}: tool at {:?}, FK {expected:?}",
                machine.id,
                tool.translation.vector
            );
        }
    }
}

/// Issue 22 item 3: each tree of the world is a node of its own in the GLB (`tree-{i}`,
/// `extras.tree` = i) at its trunk's foot, under the world's root, with its trunk and crown
/// about the foot — so that a client can carry or lay it — read back by the `gltf` crate.
#[test]
fn each_tree_is_a_node_at_its_foot() {
    let machine = hydrotwin::machines::load("feller-buncher-cat325").unwrap();
    let world = hydrotwin::scenario::load("tree-cutting")
        .unwrap()
        .world(&machine);
    let meshes = hydrotwin::scene::environment(&world, machine.undercarriage.base_height_m, 25.0);
    assert_eq!(meshes.trees.len(), world.trees.len());
    let model = Model::build(&machine);
    let bytes = glb(&model, &machine, &meshes);
    let file = gltf::Gltf::from_slice(&bytes).expect("valid glTF 2.0");
    let doc = &file.document;
    let tree = doc
        .nodes()
        .find(|n| n.name() == Some("tree-0"))
        .expect("a node for the tree");
    let extras: serde_json::Value =
        serde_json::from_str(tree.extras().as_ref().unwrap().get()).unwrap();
    assert_eq!(extras["tree"], 0);
    let (t, _, _) = tree.transform().decomposed();
    let foot = world.trees[0].base_m;
    assert!((f64::from(t[0]) - foot.x).abs() < 1e-6 && (f64::from(t[1]) - foot.y).abs() < 1e-6);
    // Its parent is the world's root (the glTF node under the Y-up turn).
    let root = doc.nodes().nth(1).unwrap();
    assert!(root.children().any(|c| c.index() == tree.index()));
    // Trunk and crown, about the foot: the trunk starts at the foot's height (z = 0 there).
    let mesh = tree.mesh().expect("its meshes");
    assert_eq!(mesh.primitives().count(), 2);
    let lowest = mesh
        .primitives()
        .map(|p| p.bounding_box().min[2])
        .fold(f32::INFINITY, f32::min);
    assert!(
        lowest.abs() < 1e-4,
        "the trunk's foot at the node: {lowest}"
    );
    // And the world's root carries only what stays put (the ground, rocks): no bark.
    let ground = root.mesh().unwrap();
    assert_eq!(ground.primitives().count(), meshes.fixed.len());
    let bark = tree
        .mesh()
        .unwrap()
        .primitives()
        .next()
        .unwrap()
        .material()
        .index();
    assert!(ground.primitives().all(|p| p.material().index() != bark));
}
