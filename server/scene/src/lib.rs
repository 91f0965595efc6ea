//! The twin's scene, built once from a machine's description: a tree of nodes whose joint
//! nodes turn about their local Z by the joint angle, exactly as the DH chain does
//! (`ⁱ⁻¹Tᵢ = Rz(θᵢ)·[Tz(dᵢ)·Tx(aᵢ)·Rx(αᵢ)]`: the joint node carries `Rz(θᵢ)`, its child
//! `<joint>_mount` the fixed rest), so a client poses the machine by setting the joint nodes'
//! rotations; procedural meshes hang on the nodes (tracks, turntable and cab, boom, stick,
//! bucket with teeth or felling head with saw and grab arms). Hydraulic cylinders and the
//! bucket's four-bar are [`Linkage`] pieces whose poses follow the joints through the
//! linkage geometry ([`Model::pose`]). The world is Z-up in metres with the ground at z = 0;
//! glTF export turns it Y-up.

pub mod gltf;
mod materials;
pub mod mesh;
pub mod overlays;
mod parts;
pub mod urdf;
pub mod world;

pub use materials::{MATERIALS, Material, material};
pub use overlays::Overlays;
use parts::{link_meshes, undercarriage};
pub use world::{TreeMeshes, WorldMeshes, environment};

use control_core::hydraulics::{Actuator, Linkage};
use control_core::kinematics::DhChain;
use control_core::machine::{Arm, Machine};
use mesh::Mesh;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

/// One node of the tree.
#[derive(Clone, Debug, PartialEq)]
pub struct Node {
    /// Its name: a joint's name for a joint node.
    pub name: String,
    /// Its parent (`None`: the root).
    pub parent: Option<usize>,
    /// Its rest transform in the parent (a joint node's is the identity; its rotation is
    /// `Rz(θ)`).
    pub local: Isometry3<f64>,
    /// The joint it turns with (index from 0), for joint nodes.
    pub joint: Option<usize>,
    /// Meshes with their material index.
    pub meshes: Vec<(usize, Mesh)>,
}

/// What moves with a linkage.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PieceKind {
    /// A cylinder's barrel, from its base pin towards its rod pin.
    Barrel,
    /// A cylinder's rod, from its rod pin towards the barrel.
    Rod,
    /// A link bar of the four-bar (side link, H-link).
    Bar,
}

/// A linkage piece: its mesh is modelled along +X from the origin; [`Model::pose`] places it.
#[derive(Clone, Debug, PartialEq)]
pub struct Piece {
    /// Its name, e.g. `boom_cylinder_barrel`.
    pub name: String,
    /// The node whose frame it is placed in.
    pub parent: usize,
    /// What it is.
    pub kind: PieceKind,
    /// The joint whose actuator it belongs to.
    pub joint: usize,
    /// Length of the mesh along X, m.
    pub length_m: f64,
    /// Its mesh and material.
    pub mesh: (usize, Mesh),
}

/// Where a joint's cylinder pins are, for the two-bar layout: the base pin at `base_m` in
/// the joint's parent (mount) frame, the rod pin at `rod_m` in the joint node's frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TwoBarPins {
    /// The base pin in the mount frame (the frame before `Rz(θ)`), m.
    pub base_m: Point3<f64>,
    /// The rod pin in the joint's frame, m.
    pub rod_m: Point3<f64>,
}

/// How a joint is actuated, for the scene.
#[derive(Clone, Debug, PartialEq)]
pub enum Linkage3d {
    /// No linkage to draw (the swing motor, the head rotator).
    None,
    /// A cylinder across the joint.
    TwoBar(TwoBarPins),
    /// A cylinder driving the joint through the four-bar of `hydraulics` (pins in the mount
    /// frame, in its XY plane).
    FourBar(control_core::hydraulics::FourBar),
}

/// A machine's scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Model {
    /// Machine id.
    pub machine: String,
    /// The nodes, parents before children; node 0 is the root (the ground under the machine).
    pub nodes: Vec<Node>,
    /// The linkage pieces.
    pub pieces: Vec<Piece>,
    /// Each joint's linkage, by joint.
    pub linkages: Vec<Linkage3d>,
    /// The node of each joint, by joint.
    pub joint_nodes: Vec<usize>,
    /// The joints' rest angles, rad.
    pub home_rad: Vec<f64>,
}

/// The world pose of every node and of every piece at some joint angles.
#[derive(Clone, Debug, PartialEq)]
pub struct Posed {
    /// By node.
    pub nodes: Vec<Isometry3<f64>>,
    /// By piece: its world pose (the barrel at its base pin and the rod at its rod pin, each
    /// along the line between the pins, so the rod slides out of the barrel).
    pub pieces: Vec<Isometry3<f64>>,
}

fn add(nodes: &mut Vec<Node>, name: &str, parent: usize, local: Isometry3<f64>) -> usize {
    nodes.push(Node {
        name: name.to_owned(),
        parent: Some(parent),
        local,
        joint: None,
        meshes: Vec::new(),
    });
    nodes.len() - 1
}

fn p(x: f64, y: f64, z: f64) -> Point3<f64> {
    Point3::new(x, y, z)
}

/// The fixed part of a DH link, `Tz(d)·Tx(a)·Rx(α)`: where the next joint is in a link's
/// frame.
pub(crate) fn mount(link: &control_core::kinematics::DhLink) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(link.a_m, 0.0, link.d_m),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), link.alpha_rad),
    )
}

/// A rotation taking +X to `direction`.
fn aim(direction: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(&Vector3::x(), direction).unwrap_or_else(|| {
        // Opposite to +X: half a turn about Z.
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI)
    })
}

impl Model {
    /// Builds the scene of `machine`.
    pub fn build(machine: &Machine) -> Model {
        let links = machine.arm.links();
        let u = &machine.undercarriage;
        let mut nodes = vec![Node {
            name: "ground".into(),
            parent: None,
            local: Isometry3::identity(),
            joint: None,
            meshes: Vec::new(),
        }];
        // C0: on the swing axis at the boom-foot height.
        let base = add(
            &mut nodes,
            "undercarriage",
            0,
            Isometry3::translation(0.0, 0.0, u.base_height_m),
        );
        nodes[base].meshes = undercarriage(machine);
        let mut parent = base;
        let mut joint_nodes = Vec::new();
        for (i, link) in links.iter().enumerate() {
            let name = machine
                .joints
                .get(i)
                .map_or_else(|| format!("joint{}", i + 1), |j| j.name.clone());
            let joint = add(&mut nodes, &name, parent, Isometry3::identity());
            nodes[joint].joint = Some(i);
            joint_nodes.push(joint);
            let m = add(&mut nodes, &format!("{name}_mount"), joint, mount(link));
            parent = m;
        }
        let excavator = matches!(machine.arm, Arm::Excavator(_));
        for (i, joint) in joint_nodes.iter().enumerate() {
            nodes[*joint].meshes = link_meshes(machine, links, i, excavator);
        }
        let mut model = Model {
            machine: machine.id.clone(),
            nodes,
            pieces: Vec::new(),
            linkages: Vec::new(),
            joint_nodes,
            home_rad: machine.home_rad(),
        };
        model.add_linkages(machine, links);
        model
    }

    fn add_linkages(&mut self, machine: &Machine, links: &[control_core::kinematics::DhLink]) {
        for (i, actuator) in machine.actuators.iter().enumerate() {
            let linkage = match actuator {
                Actuator::Cylinder {
                    linkage: Linkage::TwoBar(t),
                    cylinder,
                } if i > 0 && i < 3 => {
                    // Side a on the joint's own link, side b on its parent: the boom's rod pin
                    // out along the boom (0°), the stick's on its lever behind the pivot
                    // (180°); the base pin where β(θ) = β₀ + dir·θ puts it (assumed layout:
                    // the description gives the sides and β, not their directions).
                    let psi_rod = if i == 1 { 0.0 } else { std::f64::consts::PI };
                    let psi_base = if t.beta_direction >= 0.0 {
                        psi_rod - t.beta_at_zero_rad
                    } else {
                        psi_rod + t.beta_at_zero_rad
                    };
                    // Lateral offset: between the joint's link and its parent's.
                    let z = links[i].d_m * 0.5;
                    let pins = TwoBarPins {
                        base_m: p(t.b_m * psi_base.cos(), t.b_m * psi_base.sin(), z),
                        rod_m: p(t.a_m * psi_rod.cos(), t.a_m * psi_rod.sin(), z),
                    };
                    self.add_cylinder(i, cylinder, self.mount_of(i), self.joint_nodes[i]);
                    Linkage3d::TwoBar(pins)
                }
                Actuator::Cylinder {
                    linkage: Linkage::FourBar(f),
                    cylinder,
                } => {
                    let mount = self.mount_of(i);
                    self.add_cylinder(i, cylinder, mount, mount);
                    let name = self.nodes[self.joint_nodes[i]].name.clone();
                    for (bar, length) in [("side_link", f.r_m[1]), ("h_link", f.r_m[2])] {
                        let mut mesh = Mesh::beam(
                            p(0.0, 0.0, 0.0),
                            p(length, 0.0, 0.0),
                            Vector3::y(),
                            (0.12, 0.12),
                            (0.08, 0.08),
                        );
                        mesh.append(&Mesh::cylinder(
                            p(0.0, 0.0, -0.12),
                            p(0.0, 0.0, 0.12),
                            0.05,
                            12,
                        ));
                        self.pieces.push(Piece {
                            name: format!("{name}_{bar}"),
                            parent: mount,
                            kind: PieceKind::Bar,
                            joint: i,
                            length_m: length,
                            mesh: (material::PAINT, mesh),
                        });
                    }
                    Linkage3d::FourBar(f.clone())
                }
                _ => Linkage3d::None,
            };
            self.linkages.push(linkage);
        }
    }

    /// The node a joint turns in (its parent: the previous link's mount, or the base).
    fn mount_of(&self, joint: usize) -> usize {
        self.nodes[self.joint_nodes[joint]].parent.unwrap_or(0)
    }

    fn add_cylinder(
        &mut self,
        joint: usize,
        cylinder: &control_core::hydraulics::Cylinder,
        barrel_parent: usize,
        rod_parent: usize,
    ) {
        let name = self.nodes[self.joint_nodes[joint]].name.clone();
        let radius = (cylinder.head_area_m2 / std::f64::consts::PI).sqrt();
        let stroke = cylinder.max_length_m - cylinder.min_length_m;
        let barrel_length = cylinder.min_length_m.max(0.1);
        let mut barrel = Mesh::cylinder(
            p(0.0, 0.0, 0.0),
            p(barrel_length, 0.0, 0.0),
            radius + 0.03,
            20,
        );
        barrel.append(&Mesh::cylinder(
            p(0.0, 0.0, -0.1 - radius),
            p(0.0, 0.0, 0.1 + radius),
            0.05,
            12,
        ));
        let rod_radius = (radius * 0.55).max(0.02);
        let mut rod = Mesh::cylinder(
            p(0.0, 0.0, 0.0),
            p(stroke.max(0.1), 0.0, 0.0),
            rod_radius,
            16,
        );
        rod.append(&Mesh::cylinder(
            p(0.0, 0.0, -0.1 - radius),
            p(0.0, 0.0, 0.1 + radius),
            0.05,
            12,
        ));
        // Parallel cylinders (count > 1) share their pins: drawn as one.
        self.pieces.push(Piece {
            name: format!("{name}_cylinder_barrel"),
            parent: barrel_parent,
            kind: PieceKind::Barrel,
            joint,
            length_m: barrel_length,
            mesh: (material::PAINT, barrel),
        });
        self.pieces.push(Piece {
            name: format!("{name}_cylinder_rod"),
            parent: rod_parent,
            kind: PieceKind::Rod,
            joint,
            length_m: stroke.max(0.1),
            mesh: (material::CHROME, rod),
        });
    }

    /// The world pose of every node and piece at `q_rad` (one angle per joint; missing or
    /// non-finite angles take the rest pose).
    pub fn pose(&self, q_rad: &[f64]) -> Posed {
        let angle = |j: usize| {
            q_rad
                .get(j)
                .copied()
                .filter(|q| q.is_finite())
                .or_else(|| self.home_rad.get(j).copied())
                .unwrap_or(0.0)
        };
        let mut world: Vec<Isometry3<f64>> = Vec::with_capacity(self.nodes.len());
        for node in &self.nodes {
            let local = match node.joint {
                Some(j) => {
                    node.local * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle(j))
                }
                None => node.local,
            };
            let parent = node.parent.map_or(Isometry3::identity(), |i| world[i]);
            world.push(parent * local);
        }
        let mut pieces = Vec::with_capacity(self.pieces.len());
        for piece in &self.pieces {
            let frame = world[piece.parent];
            let joint_frame = world[self.joint_nodes[piece.joint]];
            let mount = world[self.mount_of(piece.joint)];
            let pose = match &self.linkages[piece.joint] {
                Linkage3d::TwoBar(pins) => {
                    let base = mount * pins.base_m;
                    let rod = joint_frame * pins.rod_m;
                    match piece.kind {
                        PieceKind::Rod => at(&rod, &(base - rod)),
                        _ => at(&base, &(rod - base)),
                    }
                }
                Linkage3d::FourBar(f) => match f.pins(angle(piece.joint)) {
                    Ok([a, c, d, e]) => {
                        let z = 0.0;
                        let w = |q: [f64; 2]| mount * p(q[0], q[1], z);
                        let (a, c, d, e) = (w(a), w(c), w(d), w(e));
                        match (piece.kind, piece.name.ends_with("h_link")) {
                            (PieceKind::Barrel, _) => at(&e, &(c - e)),
                            (PieceKind::Rod, _) => at(&c, &(e - c)),
                            (PieceKind::Bar, false) => at(&a, &(c - a)),
                            (PieceKind::Bar, true) => at(&c, &(d - c)),
                        }
                    }
                    Err(_) => frame,
                },
                Linkage3d::None => frame,
            };
            pieces.push(pose);
        }
        Posed {
            nodes: world,
            pieces,
        }
    }
}

/// A frame at `origin` with +X along `direction`.
fn at(origin: &Point3<f64>, direction: &Vector3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(origin.coords), aim(direction))
}

impl Model {
    /// The world pose of joint `i`'s mount node, the DH frame Cᵢ₊₁ lifted to the scene.
    pub fn mount_pose(&self, posed: &Posed, joint: usize) -> Option<Isometry3<f64>> {
        let node = self.joint_nodes.get(joint)? + 1;
        posed.nodes.get(node).copied()
    }
}

/// Whether the model's mount frames are the chain's DH frames at `q` (lifted by the base
/// height): the check that posing nodes by joint angle is the kinematics.
pub fn frames_match<const N: usize>(
    model: &Model,
    chain: &DhChain<N>,
    q: &[f64; N],
    base_height_m: f64,
) -> bool {
    let posed = model.pose(q);
    let lift = Isometry3::translation(0.0, 0.0, base_height_m);
    chain.frames(q).iter().enumerate().all(|(i, f)| {
        let expected = lift
            * Isometry3::from_parts(
                Translation3::from(f.translation.vector),
                UnitQuaternion::from_rotation_matrix(&f.rotation),
            );
        model.mount_pose(&posed, i).is_some_and(|m| {
            (m.translation.vector - expected.translation.vector).norm() < 1e-9
                && m.rotation.angle_to(&expected.rotation) < 1e-9
        })
    })
}
