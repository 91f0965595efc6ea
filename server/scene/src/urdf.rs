//! The machine as URDF, the robot description ROS tools, RViz and Foxglove read: one link per
//! body of the scene's tree and one joint per DH joint, so that posing the URDF is the
//! kinematics (`ⁱ⁻¹Tᵢ = Rz(θᵢ)·Tz(dᵢ)·Tx(aᵢ)·Rx(αᵢ)`, thesis tables 2.1/2.2).
//!
//! - `ground` (the root, z = 0) → fixed `undercarriage_joint` at the base height → link
//!   `undercarriage`, whose frame is C0.
//! - Joint i (`<name>_joint`, about its Z) turns link `<name>`, whose frame is
//!   `Cᵢ₋₁·Rz(θᵢ)`; joint i + 1's origin in it is the DH link's fixed part
//!   `Tz(dᵢ)·Tx(aᵢ)·Rx(αᵢ)`, so the origin of joint i + 1 is Cᵢ; the fixed `tool_joint` puts
//!   link `tool` at Cₙ (the bucket tip, the felling head's centre).
//! - Limits: the joint's range (the swing is `continuous`), its largest rate, and as effort
//!   the largest torque its actuator gives at the port relief over the range.
//! - Inertials from the machine file: each body's mass, centre of mass and inertia (given in
//!   Cᵢ, so placed by the DH link's fixed part).
//! - Visuals: the scene's meshes of each body as one GLB each, named `<prefix><link>.glb`.
//!   The cylinders and the bucket's four-bar are not in it: their motion is no linear
//!   function of one joint, which is all a URDF `mimic` joint can say (the whole GLB,
//!   `model.glb`, has them).

use super::mesh::Mesh;
use super::{Model, gltf, mount};
use control_core::machine::Machine;
use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use std::fmt::Write as _;

/// The root link: the ground under the machine, z = 0.
pub const ROOT: &str = "ground";
/// The undercarriage's link, whose frame is C0 (the scene's node of the same name).
pub const BASE: &str = "undercarriage";
/// The tool's link, at Cₙ.
const TOOL: &str = "tool";

/// A machine's URDF and the meshes it names.
#[derive(Clone, Debug, PartialEq)]
pub struct Urdf {
    /// The URDF document.
    pub xml: String,
    /// Each mesh the URDF names: its file name (without the prefix) and its GLB.
    pub meshes: Vec<(String, Vec<u8>)>,
}

impl Urdf {
    /// Each link that has a visual, with its GLB (the mesh file named after the link).
    pub fn link_meshes(&self) -> impl Iterator<Item = (&str, &[u8])> {
        self.meshes.iter().filter_map(|(file, glb)| {
            file.strip_suffix(MESH_SUFFIX)
                .map(|link| (link, glb.as_slice()))
        })
    }
}

/// A link's mesh file is its name with this suffix.
const MESH_SUFFIX: &str = ".glb";

/// `<origin xyz rpy>` of `pose` (URDF's rpy: `R = Rz(y)·Ry(p)·Rx(r)`), rounding's dust
/// (under 1e-12) written as 0.
fn origin(pose: &Isometry3<f64>) -> String {
    let t = pose.translation.vector;
    let (r, p, y) = pose.rotation.euler_angles();
    let [x, yy, z, r, p, y] = [t.x, t.y, t.z, r, p, y].map(clean);
    format!("<origin xyz=\"{x} {yy} {z}\" rpy=\"{r} {p} {y}\"/>")
}

/// `v`, or 0 for anything under 1e-12 (no `-0`, no `1.1e-16`).
fn clean(v: f64) -> f64 {
    if v.abs() < 1e-12 { 0.0 } else { v }
}

/// `text` as an XML attribute value.
fn escaped(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// `<inertial>` of a body of `mass_kg` whose centre `com` and inertia `inertia` (about the
/// centre) are given in the frame `frame` of the link's frame.
fn inertial(
    mass_kg: f64,
    com: &Vector3<f64>,
    inertia: &Matrix3<f64>,
    frame: &Isometry3<f64>,
) -> String {
    let at = Isometry3::from_parts(
        Translation3::from((frame * Point3::from(*com)).coords),
        frame.rotation,
    );
    let i = inertia;
    format!(
        "    <inertial>\n      {}\n      <mass value=\"{mass_kg}\"/>\n      <inertia ixx=\"{}\" ixy=\"{}\" ixz=\"{}\" iyy=\"{}\" iyz=\"{}\" izz=\"{}\"/>\n    </inertial>\n",
        origin(&at),
        i[(0, 0)],
        i[(0, 1)],
        i[(0, 2)],
        i[(1, 1)],
        i[(1, 2)],
        i[(2, 2)]
    )
}

/// The largest torque joint `j`'s actuator gives at the port relief, pushing or pulling,
/// over its range (101 angles; anywhere for a continuous joint), N·m: `τ = F·dl/dθ` with
/// `F = p·A_h` or `−p·A_r` (a swing motor: `p·D·i`).
pub fn effort_nm(machine: &Machine, j: usize) -> f64 {
    let (Some(joint), Some(actuator)) = (machine.joints.get(j), machine.actuators.get(j)) else {
        return 0.0;
    };
    let relief = machine.hydraulics.relief_pressure_pa;
    let tank = machine.hydraulics.tank_pressure_pa;
    let (lo, hi) = if joint.limit.continuous {
        (0.0, 0.0)
    } else {
        (joint.limit.min_rad, joint.limit.max_rad)
    };
    (0..=100)
        .map(|k| lo + (hi - lo) * f64::from(k) / 100.0)
        .flat_map(|q| [(q, relief, tank), (q, tank, relief)])
        .filter_map(|(q, first, second)| actuator.load(q, first, second).ok())
        .map(|load| load.joint_torque_nm.abs())
        .fold(0.0, f64::max)
}

/// The URDF of `machine` from its scene `model`, its meshes named `<mesh_prefix><link>.glb`
/// (e.g. `meshes/`, beside the URDF).
pub fn urdf(machine: &Machine, model: &Model, mesh_prefix: &str) -> Urdf {
    let links = machine.arm.links();
    let mut meshes = Vec::new();
    let mut xml = format!(
        "<?xml version=\"1.0\"?>\n<!-- {} by hydrotwin {}: frames after the DH tables (ARCHITECTURE.md, the URDF). -->\n<robot name=\"{}\">\n",
        escaped(&machine.name),
        env!("CARGO_PKG_VERSION"),
        escaped(&machine.id)
    );
    let mut link = |xml: &mut String, name: &str, parts: &[(usize, Mesh)], inertial: &str| {
        let _ = writeln!(xml, "  <link name=\"{}\">", escaped(name));
        xml.push_str(inertial);
        if parts.iter().any(|(_, m)| !m.indices.is_empty()) {
            let file = format!("{name}{MESH_SUFFIX}");
            let _ = writeln!(
                xml,
                "    <visual>\n      <origin xyz=\"0 0 0\" rpy=\"0 0 0\"/>\n      <geometry>\n        <mesh filename=\"{}\"/>\n      </geometry>\n    </visual>",
                escaped(&format!("{mesh_prefix}{file}"))
            );
            meshes.push((file, gltf::part_glb(name, parts)));
        }
        xml.push_str("  </link>\n");
    };
    let fixed = |xml: &mut String, name: &str, parent: &str, child: &str, pose: &Isometry3<f64>| {
        let _ = writeln!(
            xml,
            "  <joint name=\"{}\" type=\"fixed\">\n    <parent link=\"{}\"/>\n    <child link=\"{}\"/>\n    {}\n  </joint>",
            escaped(name),
            escaped(parent),
            escaped(child),
            origin(pose)
        );
    };
    link(&mut xml, ROOT, &[], "");
    let u = &machine.undercarriage;
    let base = model.nodes.iter().find(|n| n.name == BASE);
    link(
        &mut xml,
        BASE,
        base.map_or(&[][..], |n| &n.meshes),
        &inertial(
            u.mass_kg,
            &u.com_in_base_m,
            &u.inertia_kg_m2,
            &Isometry3::identity(),
        ),
    );
    fixed(
        &mut xml,
        "undercarriage_joint",
        ROOT,
        BASE,
        &Isometry3::translation(0.0, 0.0, u.base_height_m),
    );
    let mut parent = BASE.to_owned();
    let mut joint_origin = Isometry3::identity();
    for (i, (dh, joint)) in links.iter().zip(&machine.joints).enumerate() {
        let name = joint.name.clone();
        let node = model.joint_nodes.get(i).map(|n| &model.nodes[*n]);
        let body = machine.links.get(i).map_or_else(String::new, |b| {
            inertial(
                b.mass_kg,
                &b.com_in_link_m,
                &b.inertia_about_com_kg_m2,
                &mount(dh),
            )
        });
        link(&mut xml, &name, node.map_or(&[][..], |n| &n.meshes), &body);
        let kind = if joint.limit.continuous {
            "continuous"
        } else {
            "revolute"
        };
        let bounds = if joint.limit.continuous {
            String::new()
        } else {
            format!(
                "lower=\"{}\" upper=\"{}\" ",
                joint.limit.min_rad, joint.limit.max_rad
            )
        };
        let _ = writeln!(
            xml,
            "  <joint name=\"{}_joint\" type=\"{kind}\">\n    <parent link=\"{}\"/>\n    <child link=\"{}\"/>\n    {}\n    <axis xyz=\"0 0 1\"/>\n    <limit {bounds}effort=\"{}\" velocity=\"{}\"/>\n  </joint>",
            escaped(&name),
            escaped(&parent),
            escaped(&name),
            origin(&joint_origin),
            effort_nm(machine, i),
            joint.max_rate_rad_per_s
        );
        joint_origin = mount(dh);
        parent = name;
    }
    link(&mut xml, TOOL, &[], "");
    fixed(&mut xml, "tool_joint", &parent, TOOL, &joint_origin);
    xml.push_str("</robot>\n");
    Urdf { xml, meshes }
}

/// The URDF's tree posed: each moving or fixed joint as the pose of its child link in its
/// parent, for `/tf` (`foxglove.FrameTransforms`).
#[derive(Clone, Debug, PartialEq)]
pub struct Frames {
    /// Link names: `ground`, `undercarriage`, one per joint, `tool`.
    links: Vec<String>,
    /// Each DH link's fixed part `Tz(d)·Tx(a)·Rx(α)`, by joint.
    mounts: Vec<Isometry3<f64>>,
    /// Height of C0 above the ground, m.
    base_height_m: f64,
}

/// A link's pose in its parent.
#[derive(Clone, Debug, PartialEq)]
pub struct LinkPose<'a> {
    /// The parent link.
    pub parent: &'a str,
    /// The child link.
    pub child: &'a str,
    /// The child's frame in the parent's.
    pub pose: Isometry3<f64>,
}

impl Frames {
    /// The tree of `machine`'s URDF.
    pub fn of(machine: &Machine) -> Self {
        let mut links = vec![ROOT.to_owned(), BASE.to_owned()];
        links.extend(machine.joints.iter().map(|j| j.name.clone()));
        links.push(TOOL.into());
        Self {
            links,
            mounts: machine.arm.links().iter().map(mount).collect(),
            base_height_m: machine.undercarriage.base_height_m,
        }
    }

    /// Every link's pose in its parent at joints `q_rad` (one per joint; a missing or
    /// non-finite angle leaves the result empty) with the base rocked by
    /// `(roll, pitch, heave)` on its tracks (rad, rad, m; `R = Ry(pitch)·Rx(roll)` about
    /// the point on the ground below C0): ground → undercarriage → the joints' links → tool.
    pub fn poses(&self, q_rad: &[f64], base: Option<(f64, f64, f64)>) -> Vec<LinkPose<'_>> {
        let dof = self.mounts.len();
        if q_rad.len() < dof || !q_rad[..dof].iter().all(|q| q.is_finite()) {
            return Vec::new();
        }
        let (roll, pitch, heave) = base
            .filter(|(r, p, h)| r.is_finite() && p.is_finite() && h.is_finite())
            .unwrap_or((0.0, 0.0, 0.0));
        let tilt = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), roll);
        let mut poses = Vec::with_capacity(dof + 2);
        poses.push(LinkPose {
            parent: &self.links[0],
            child: &self.links[1],
            pose: Isometry3::translation(0.0, 0.0, heave)
                * Isometry3::from_parts(Translation3::identity(), tilt)
                * Isometry3::translation(0.0, 0.0, self.base_height_m),
        });
        let mut origin = Isometry3::identity();
        for (j, q) in q_rad[..dof].iter().enumerate() {
            poses.push(LinkPose {
                parent: &self.links[j + 1],
                child: &self.links[j + 2],
                pose: origin * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), *q),
            });
            origin = self.mounts[j];
        }
        poses.push(LinkPose {
            parent: &self.links[dof + 1],
            child: &self.links[dof + 2],
            pose: origin,
        });
        poses
    }
}
