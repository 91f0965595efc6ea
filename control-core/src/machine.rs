//! A machine description in SI units, as the rest of the core uses it. Built once from the
//! file form in [`crate::description`], which converts the thesis's table units.

use crate::kinematics::{Excavator, FellerBuncher, JointLimit};
use nalgebra::{Matrix3, Vector3};

/// Which machine class, with its closed-form kinematics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Arm {
    /// 4-DOF excavator (DH table 2.1).
    Excavator(Excavator),
    /// 5-DOF feller-buncher (DH table 2.2).
    FellerBuncher(FellerBuncher),
}

/// One revolute joint.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// Name, e.g. `boom`.
    pub name: String,
    /// Range of motion.
    pub limit: JointLimit,
    /// Largest joint speed, rad/s.
    pub max_rate_rad_per_s: f64,
    /// Rest pose, rad.
    pub home_rad: f64,
}

/// Mass properties of link i (the body moved by joint i), in DH frame Cᵢ.
#[derive(Clone, Debug, PartialEq)]
pub struct LinkInertia {
    /// Mass, kg.
    pub mass_kg: f64,
    /// Centre of mass in Cᵢ, m.
    pub com_in_link_m: Vector3<f64>,
    /// Inertia tensor about the centre of mass, axes of Cᵢ, kg·m².
    pub inertia_about_com_kg_m2: Matrix3<f64>,
}

/// A hydraulic cylinder (thesis 6.12: `F = P_head·A_head − P_rod·A_rod`).
#[derive(Clone, Debug, PartialEq)]
pub struct Cylinder {
    /// Piston (head-side) area, m².
    pub head_area_m2: f64,
    /// Rod-side (annulus) area, m².
    pub rod_area_m2: f64,
    /// Identical cylinders acting in parallel on the joint.
    pub count: u32,
    /// Pin-to-pin length fully retracted, m.
    pub min_length_m: f64,
    /// Pin-to-pin length fully extended, m.
    pub max_length_m: f64,
}

/// Two-bar linkage (fig 6.35): the cylinder closes a triangle with sides a and b about the
/// joint, `l(β) = √(a² + b² − 2ab·cos β)` (6.13); `β = β₀ + direction·θ`.
#[derive(Clone, Debug, PartialEq)]
pub struct TwoBar {
    /// Side a (table 6.5/6.6), m.
    pub a_m: f64,
    /// Side b (table 6.5/6.6), m.
    pub b_m: f64,
    /// β when the joint angle is zero, rad.
    pub beta_at_zero_rad: f64,
    /// +1 or −1: how β moves with the joint angle.
    pub beta_direction: f64,
}

/// Four-bar linkage (fig 6.36) of the excavator bucket and the feller-buncher tilt, with the
/// table's parameters as published (tables 6.5/6.6), converted to m.
#[derive(Clone, Debug, PartialEq)]
pub struct FourBar {
    /// Bar lengths r1..r4, m.
    pub r_m: [f64; 4],
    /// γ, rad.
    pub gamma_rad: f64,
    /// α, rad.
    pub alpha_rad: f64,
    /// L, m.
    pub l_m: f64,
    /// Joint angle at which the linkage's reference angle is zero, rad.
    pub theta_at_zero_rad: f64,
}

/// How a cylinder moves its joint.
#[derive(Clone, Debug, PartialEq)]
pub enum Linkage {
    /// Fig 6.35.
    TwoBar(TwoBar),
    /// Fig 6.36.
    FourBar(FourBar),
}

/// What drives a joint.
#[derive(Clone, Debug, PartialEq)]
pub enum Actuator {
    /// The swing: a hydraulic motor through a reduction gear.
    SwingMotor {
        /// Motor displacement, m³/rad.
        displacement_m3_per_rad: f64,
        /// Motor turns per swing turn.
        gear_ratio: f64,
    },
    /// A cylinder (or several in parallel) and its linkage.
    Cylinder {
        /// The cylinder.
        cylinder: Cylinder,
        /// Its linkage.
        linkage: Linkage,
    },
}

/// The six axes of the maglev joystick, in the order of tables 6.7–6.11.
pub const JOYSTICK_AXES: [&str; 6] = ["x", "y", "z", "rx", "ry", "rz"];

/// Gains of one joystick axis (tables 6.7, 6.9). Translation axes (x, y, z) in N/m, N·s/m
/// and m; rotation axes (rx, ry, rz) in N·m/rad, N·m·s/rad and rad.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisGains {
    /// Highest stiffness K_max.
    pub kp_max: f64,
    /// Nominal stiffness K_nom.
    pub kp_nom: f64,
    /// Lowest stiffness K_min.
    pub kp_min: f64,
    /// Damping K_d.
    pub kd: f64,
    /// Position deadband.
    pub deadband: f64,
}

/// Detent of one axis (fig 6.51, table 6.11): stiffness `kp` inside the deadband, a force
/// drop at its edge, then slope `kp1`. Units as [`AxisGains`]; the drop in N or N·m.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetentAxis {
    /// Force drop at the deadband edge, N or N·m.
    pub force_drop: f64,
    /// Slope inside the deadband.
    pub kp: f64,
    /// Slope outside the deadband.
    pub kp1: f64,
}

/// The maglev joystick (thesis chapter 5) as this machine's master.
#[derive(Clone, Debug, PartialEq)]
pub struct Joystick {
    /// Translation range of the flotor, ± m.
    pub translation_range_m: f64,
    /// Rotation range of the flotor, ± rad.
    pub rotation_range_rad: f64,
    /// Flotor mass, kg.
    pub flotor_mass_kg: f64,
    /// Flotor principal inertias, kg·m².
    pub flotor_inertia_kg_m2: Vector3<f64>,
    /// Gains per axis, in [`JOYSTICK_AXES`] order.
    pub gains: [AxisGains; 6],
    /// Detent per axis, where the machine uses one.
    pub detent: Option<[DetentAxis; 6]>,
}

/// A task coordinate the operator commands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TaskCoordinate {
    /// Radius from the swing axis, m.
    R,
    /// Azimuth about the swing axis, rad.
    Theta,
    /// Height, m.
    Z,
    /// Excavator bucket angle θ2+θ3+θ4, rad.
    BucketAngle,
    /// Feller-buncher head pitch θ = −(θ2+θ3+θ4), rad.
    Pitch,
    /// Feller-buncher head roll ψ = θ5, rad.
    Roll,
}

impl TaskCoordinate {
    /// The name used in machine files.
    pub fn name(self) -> &'static str {
        match self {
            Self::R => "r",
            Self::Theta => "theta",
            Self::Z => "z",
            Self::BucketAngle => "bucket_angle",
            Self::Pitch => "pitch",
            Self::Roll => "roll",
        }
    }

    /// `true` for a length (m), `false` for an angle (rad).
    pub fn is_linear(self) -> bool {
        matches!(self, Self::R | Self::Z)
    }
}

/// Rate control of one task coordinate by one joystick axis: beyond the deadband the
/// coordinate moves at `full_scale_rate · (|x| − deadband)/(range − deadband) · sgn x`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisMapping {
    /// Index into [`JOYSTICK_AXES`].
    pub joystick_axis: usize,
    /// The commanded coordinate.
    pub task: TaskCoordinate,
    /// Rate at full deflection, m/s or rad/s; negative inverts the axis.
    pub full_scale_rate: f64,
}

/// Where a section's numbers come from.
#[derive(Clone, Debug, PartialEq)]
pub struct Provenance {
    /// Section path in the file, e.g. `joints[1]`.
    pub section: String,
    /// The thesis table or reasoning.
    pub source: String,
    /// Fields whose values are assumed, not from the thesis.
    pub assumed: Vec<String>,
}

/// A whole machine, in SI units.
#[derive(Clone, Debug, PartialEq)]
pub struct Machine {
    /// Stable identifier, e.g. `excavator-cat215`.
    pub id: String,
    /// Human-readable name.
    pub name: String,
    /// Kinematics.
    pub arm: Arm,
    /// Joints 1..=n.
    pub joints: Vec<Joint>,
    /// Links 1..=n.
    pub links: Vec<LinkInertia>,
    /// Actuator of each joint.
    pub actuators: Vec<Actuator>,
    /// The master joystick.
    pub joystick: Joystick,
    /// Saturation of the reflected force per joystick axis (tables 6.8, 6.10): N or N·m.
    pub force_saturation: [f64; 6],
    /// Joystick axes to task coordinates.
    pub axis_map: Vec<AxisMapping>,
    /// Sources of every section.
    pub provenance: Vec<Provenance>,
}

impl Machine {
    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// Rest pose, rad.
    pub fn home_rad(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.home_rad).collect()
    }
}
