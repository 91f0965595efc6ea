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
pub mod mesh;

use control_core::hydraulics::{Actuator, Linkage};
use control_core::kinematics::DhChain;
use control_core::machine::{Arm, Machine};
use mesh::Mesh;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

/// A PBR material (metallic-roughness).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    /// Its name.
    pub name: &'static str,
    /// Linear RGBA.
    pub base_color: [f32; 4],
    /// 0 dielectric … 1 metal.
    pub metallic: f32,
    /// 0 mirror … 1 matte.
    pub roughness: f32,
}

/// The scene's materials, by index.
pub const MATERIALS: [Material; 10] = [
    Material {
        name: "paint",
        base_color: [0.93, 0.62, 0.05, 1.0],
        metallic: 0.1,
        roughness: 0.5,
    },
    Material {
        name: "steel",
        base_color: [0.18, 0.18, 0.19, 1.0],
        metallic: 0.8,
        roughness: 0.6,
    },
    Material {
        name: "chrome",
        base_color: [0.85, 0.86, 0.88, 1.0],
        metallic: 1.0,
        roughness: 0.15,
    },
    Material {
        name: "glass",
        base_color: [0.12, 0.2, 0.28, 1.0],
        metallic: 0.0,
        roughness: 0.05,
    },
    Material {
        name: "rubber",
        base_color: [0.05, 0.05, 0.05, 1.0],
        metallic: 0.0,
        roughness: 0.9,
    },
    Material {
        name: "ground",
        base_color: [0.36, 0.3, 0.22, 1.0],
        metallic: 0.0,
        roughness: 1.0,
    },
    Material {
        name: "rock",
        base_color: [0.45, 0.45, 0.43, 1.0],
        metallic: 0.0,
        roughness: 0.95,
    },
    Material {
        name: "bark",
        base_color: [0.3, 0.2, 0.12, 1.0],
        metallic: 0.0,
        roughness: 0.95,
    },
    Material {
        name: "foliage",
        base_color: [0.13, 0.35, 0.12, 1.0],
        metallic: 0.0,
        roughness: 0.9,
    },
    Material {
        name: "blade",
        base_color: [0.6, 0.6, 0.62, 1.0],
        metallic: 1.0,
        roughness: 0.35,
    },
];

/// Material indices.
pub mod material {
    /// Machine paint.
    pub const PAINT: usize = 0;
    /// Dark steel (tracks, pins, teeth).
    pub const STEEL: usize = 1;
    /// Cylinder rods.
    pub const CHROME: usize = 2;
    /// Cab windows.
    pub const GLASS: usize = 3;
    /// Counterweight, hoses, seals.
    pub const RUBBER: usize = 4;
    /// Soil.
    pub const GROUND: usize = 5;
    /// Rocks.
    pub const ROCK: usize = 6;
    /// Tree trunks.
    pub const BARK: usize = 7;
    /// Tree crowns.
    pub const FOLIAGE: usize = 8;
    /// The saw disc.
    pub const BLADE: usize = 9;
}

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

/// The fixed part of a DH link: `Tz(d)·Tx(a)·Rx(α)`.
fn mount(link: &control_core::kinematics::DhLink) -> Isometry3<f64> {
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

/// Tracks, carbody and slewing ring, in C0 (z = 0 at the boom-foot height).
fn undercarriage(machine: &Machine) -> Vec<(usize, Mesh)> {
    let u = &machine.undercarriage;
    let ground = -u.base_height_m;
    let track_height = (u.base_height_m * 0.45).clamp(0.6, 1.1);
    let (half_l, shoe) = (u.track_length_m / 2.0, u.shoe_width_m);
    let mut steel = Mesh::default();
    let mut rubber = Mesh::default();
    for side in [-1.0, 1.0] {
        let y = side * u.track_gauge_m / 2.0;
        // The track: a flat-topped loop with rounded ends (idler and sprocket drums).
        let r = track_height / 2.0;
        let (z0, z1) = (ground, ground + track_height);
        steel.append(&Mesh::cuboid(
            [-half_l + r, y - shoe / 2.0, z0],
            [half_l - r, y + shoe / 2.0, z1],
        ));
        for x in [-half_l + r, half_l - r] {
            steel.append(&Mesh::cylinder(
                p(x, y - shoe / 2.0, z0 + r),
                p(x, y + shoe / 2.0, z0 + r),
                r,
                24,
            ));
        }
        // Grousers on the top run.
        let n = (u.track_length_m / 0.25) as usize;
        for k in 0..n {
            let x = -half_l + r + (u.track_length_m - 2.0 * r) * (k as f64 + 0.5) / n as f64;
            rubber.append(&Mesh::cuboid(
                [x - 0.04, y - shoe / 2.0 - 0.01, z1],
                [x + 0.04, y + shoe / 2.0 + 0.01, z1 + 0.04],
            ));
        }
        // Track frame between the runs.
        steel.append(&Mesh::cuboid(
            [-half_l + r, y - shoe * 0.35, z0 + track_height * 0.3],
            [half_l - r, y + shoe * 0.35 + 0.01, z1 + 0.01],
        ));
    }
    let mut paint = Mesh::cuboid(
        [
            -half_l * 0.45,
            -u.track_gauge_m / 2.0,
            ground + track_height * 0.35,
        ],
        [
            half_l * 0.45,
            u.track_gauge_m / 2.0,
            ground + track_height * 0.85,
        ],
    );
    // The slewing ring up to the turntable.
    paint.append(&Mesh::cylinder(
        p(0.0, 0.0, ground + track_height * 0.8),
        p(0.0, 0.0, ground + track_height + 0.2),
        (u.track_gauge_m * 0.4).min(1.2),
        32,
    ));
    vec![
        (material::STEEL, steel),
        (material::RUBBER, rubber),
        (material::PAINT, paint),
    ]
}

/// The meshes of link `i` in its joint node's frame (the arm plane is XY for links 2+).
fn link_meshes(
    machine: &Machine,
    links: &[control_core::kinematics::DhLink],
    i: usize,
    excavator: bool,
) -> Vec<(usize, Mesh)> {
    let link = &links[i];
    match i {
        0 => upper_structure(machine, link),
        1 => {
            // The boom: two tapered boxes with a hump, foot to stick pivot.
            let (a, d) = (link.a_m, link.d_m);
            let knee = p(a * 0.5, a * 0.12, d * 0.5);
            let mut m = Mesh::beam(
                p(0.0, 0.0, 0.0),
                knee,
                Vector3::y(),
                (0.75, 0.7),
                (0.6, 0.55),
            );
            m.append(&Mesh::beam(
                knee,
                p(a, 0.0, d),
                Vector3::y(),
                (0.7, 0.4),
                (0.55, 0.4),
            ));
            let mut pins = Mesh::cylinder(p(0.0, 0.0, -0.4), p(0.0, 0.0, 0.4), 0.12, 16);
            pins.append(&Mesh::cylinder(
                p(a, 0.0, d - 0.35),
                p(a, 0.0, d + 0.35),
                0.1,
                16,
            ));
            vec![(material::PAINT, m), (material::STEEL, pins)]
        }
        2 => {
            // The stick, with the lever behind its pivot for the stick cylinder.
            let a = link.a_m;
            let mut m = Mesh::beam(
                p(-0.9, 0.1, 0.0),
                p(a, 0.0, 0.0),
                Vector3::y(),
                (0.5, 0.3),
                (0.4, 0.3),
            );
            m.append(&Mesh::beam(
                p(-0.9, 0.1, 0.0),
                p(-0.7, 0.6, 0.0),
                Vector3::x(),
                (0.3, 0.3),
                (0.4, 0.35),
            ));
            let pins = Mesh::cylinder(p(a, 0.0, -0.3), p(a, 0.0, 0.3), 0.08, 16);
            vec![(material::PAINT, m), (material::STEEL, pins)]
        }
        3 if excavator => bucket(link.a_m),
        3 => {
            // The feller-buncher's tilt bracket.
            let a = link.a_m;
            let m = Mesh::beam(
                p(0.0, 0.0, 0.0),
                p(a, 0.0, 0.0),
                Vector3::y(),
                (0.45, 0.45),
                (0.5, 0.5),
            );
            vec![(material::PAINT, m)]
        }
        _ => felling_head(link),
    }
}

/// Turntable, counterweight, engine hood, cab with windows and the boom foot, in the swing
/// node's frame (z up, x forward along the boom).
fn upper_structure(
    machine: &Machine,
    link: &control_core::kinematics::DhLink,
) -> Vec<(usize, Mesh)> {
    let u = &machine.undercarriage;
    let half_w = (u.track_gauge_m / 2.0 + u.shoe_width_m / 2.0) * 0.95;
    let deck = -0.75;
    let mut paint = Mesh::cuboid([-2.6, -half_w, deck - 0.25], [1.0, half_w, deck + 0.25]);
    // Engine hood at the back, the cab front-left.
    paint.append(&Mesh::cuboid(
        [-2.4, -half_w + 0.05, deck + 0.25],
        [-0.6, half_w - 0.05, deck + 1.05],
    ));
    let (cab_y0, cab_y1) = (half_w - 1.0, half_w - 0.05);
    paint.append(&Mesh::cuboid(
        [-0.55, cab_y0, deck + 0.25],
        [0.95, cab_y1, deck + 0.35],
    ));
    paint.append(&Mesh::cuboid(
        [-0.55, cab_y0, deck + 1.95],
        [0.95, cab_y1, deck + 2.05],
    ));
    for (x, y) in [
        (-0.55, cab_y0),
        (-0.55, cab_y1 - 0.08),
        (0.87, cab_y0),
        (0.87, cab_y1 - 0.08),
    ] {
        paint.append(&Mesh::cuboid(
            [x, y, deck + 0.35],
            [x + 0.08, y + 0.08, deck + 1.95],
        ));
    }
    // The boom foot bracket.
    paint.append(&Mesh::cuboid(
        [link.a_m - 0.5, -0.45, deck + 0.25],
        [link.a_m + 0.3, 0.45, 0.2],
    ));
    let glass = Mesh::cuboid(
        [-0.5, cab_y0 + 0.03, deck + 0.35],
        [0.9, cab_y1 - 0.03, deck + 1.95],
    );
    let counterweight = Mesh::cuboid([-3.0, -half_w, deck - 0.3], [-2.4, half_w, deck + 0.9]);
    let steel = Mesh::cylinder(p(link.a_m, -0.5, 0.0), p(link.a_m, 0.5, 0.0), 0.12, 16);
    vec![
        (material::PAINT, paint),
        (material::GLASS, glass),
        (material::RUBBER, counterweight),
        (material::STEEL, steel),
    ]
}

/// A digging bucket from its pivot (origin) to the tooth tips at (a, 0): an arced shell,
/// side plates and five teeth.
fn bucket(a: f64) -> Vec<(usize, Mesh)> {
    let width = 1.1;
    let (z0, z1) = (-width / 2.0, width / 2.0);
    // The shell's profile in the arm plane: from behind the pivot round the back to the lip.
    let profile: Vec<[f64; 2]> = (0..=8)
        .map(|k| {
            let t = f64::from(k) / 8.0;
            let angle = std::f64::consts::PI * (0.15 + 0.85 * t);
            let (cx, cy, r) = (a * 0.5, -0.05, a * 0.5);
            [cx - r * angle.cos(), cy - 0.75 * r * angle.sin()]
        })
        .collect();
    let mut shell = Mesh::default();
    for w in profile.windows(2) {
        shell.append(&Mesh::beam(
            p(w[0][0], w[0][1], 0.0),
            p(w[1][0], w[1][1], 0.0),
            Vector3::z(),
            (width, width),
            (0.04, 0.04),
        ));
    }
    let mut sides = Mesh::default();
    let mut outline = profile.clone();
    outline.push([0.0, 0.0]);
    // Convex and counter-clockwise seen from +z.
    let area: f64 = outline
        .iter()
        .zip(outline.iter().cycle().skip(1))
        .map(|(p0, p1)| p0[0] * p1[1] - p1[0] * p0[1])
        .sum();
    if area < 0.0 {
        outline.reverse();
    }
    sides.append(&Mesh::extrusion(&outline, z0 - 0.03, z0));
    sides.append(&Mesh::extrusion(&outline, z1, z1 + 0.03));
    let mut steel = Mesh::default();
    let lip = profile[profile.len() - 1];
    for k in 0..5 {
        let z = z0 + width * (f64::from(k) + 0.5) / 5.0;
        let base = p(lip[0] - 0.05, lip[1], z);
        let dir = Vector3::new(a - lip[0] + 0.05, -lip[1], 0.0);
        let tip = base + dir.normalize() * (dir.norm().max(0.18));
        steel.append(&Mesh::beam(
            base,
            tip,
            Vector3::y(),
            (0.09, 0.03),
            (0.1, 0.05),
        ));
    }
    steel.append(&Mesh::cylinder(
        p(0.0, 0.0, z0 - 0.05),
        p(0.0, 0.0, z1 + 0.05),
        0.07,
        16,
    ));
    vec![
        (material::PAINT, shell),
        (material::PAINT, sides),
        (material::STEEL, steel),
    ]
}

/// The felling head in the head node's frame: the head hangs along −Z of the tilt frame
/// (`d₅ < 0`), the saw disc at its foot, grab arms in front.
fn felling_head(link: &control_core::kinematics::DhLink) -> Vec<(usize, Mesh)> {
    let (a, d) = (link.a_m, link.d_m);
    let bottom = d.min(-0.5) - 0.2;
    // The frame: a tall box behind the stem, a horn plate in front.
    let mut frame = Mesh::cuboid([-0.35, -0.65, bottom], [0.35, 0.65, 0.3]);
    frame.append(&Mesh::cuboid([0.35, -0.2, bottom + 0.3], [0.5, 0.2, 0.1]));
    frame.append(&Mesh::cuboid(
        [0.1, -0.7, bottom + 0.05],
        [0.8, 0.7, bottom + 0.3],
    ));
    // Grab arms: two pairs of curved bars reaching forward round the stem.
    let mut arms = Mesh::default();
    for z in [bottom * 0.3, bottom * 0.65] {
        for side in [-1.0, 1.0] {
            let root = p(0.35, side * 0.55, z);
            let mid = p(0.95, side * 0.85, z);
            let tip = p(1.35, side * 0.3, z);
            arms.append(&Mesh::beam(
                root,
                mid,
                Vector3::z(),
                (0.18, 0.14),
                (0.14, 0.12),
            ));
            arms.append(&Mesh::beam(
                mid,
                tip,
                Vector3::z(),
                (0.14, 0.1),
                (0.12, 0.1),
            ));
        }
    }
    // The saw: a housing and the disc under it, and the rotator at the top.
    let (sx, radius) = (a.max(0.3), 0.85);
    let housing = Mesh::cylinder(
        p(sx, 0.0, bottom - 0.02),
        p(sx, 0.0, bottom + 0.12),
        radius,
        40,
    );
    let disc = Mesh::cylinder(
        p(sx, 0.0, bottom - 0.1),
        p(sx, 0.0, bottom - 0.02),
        radius - 0.03,
        48,
    );
    let rotator = Mesh::cylinder(p(0.0, 0.0, 0.3), p(0.0, 0.0, 0.6), 0.3, 24);
    vec![
        (material::PAINT, frame),
        (material::PAINT, housing),
        (material::STEEL, arms),
        (material::BLADE, disc),
        (material::STEEL, rotator),
    ]
}

/// The world around the machine in the scene's frame (ground at z = 0): the ground plate
/// (`extent_m` each way; at the soil's height, or under the tracks where the world has no
/// soil), rocks and trees of `world`, whose positions are in the machine's base frame C0,
/// `base_height_m` above the ground.
pub fn environment(
    world: &control_core::sim::Environment,
    base_height_m: f64,
    extent_m: f64,
) -> Vec<(usize, Mesh)> {
    let top = world
        .ground
        .as_ref()
        .map_or(0.0, |g| g.height_m + base_height_m);
    let mut out = vec![(
        material::GROUND,
        Mesh::cuboid(
            [-extent_m, -extent_m, top - 0.05],
            [extent_m, extent_m, top],
        ),
    )];
    let floor = world
        .ground
        .as_ref()
        .map_or(0.0, |g| g.height_m + base_height_m);
    let mut rocks = Mesh::default();
    for rock in &world.rocks {
        let c = rock.centre_m;
        rocks.append(&Mesh::sphere(
            p(c.x, c.y, c.z + base_height_m),
            rock.radius_m,
            10,
            16,
        ));
    }
    let (mut bark, mut foliage) = (Mesh::default(), Mesh::default());
    for tree in &world.trees {
        let (x, y) = (tree.base_m.x, tree.base_m.y);
        let r = tree.diameter_m / 2.0;
        let top = floor + tree.height_m;
        bark.append(&Mesh::frustum(p(x, y, floor), p(x, y, top), r, r * 0.4, 16));
        foliage.append(&Mesh::cone(
            p(x, y, floor + tree.height_m * 0.35),
            p(x, y, top + tree.height_m * 0.05),
            tree.height_m * 0.18,
            16,
        ));
    }
    for (m, mesh) in [
        (material::ROCK, rocks),
        (material::BARK, bark),
        (material::FOLIAGE, foliage),
    ] {
        if !mesh.indices.is_empty() {
            out.push((m, mesh));
        }
    }
    out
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
