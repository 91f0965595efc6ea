//! A machine description in SI units, as the rest of the core uses it. Built once from the
//! file form in [`crate::description`], which converts the thesis's table units.

pub use crate::hydraulics::{Actuator, Cylinder, FourBar, Linkage, TwoBar};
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

/// The six axes of the maglev joystick, in the order of tables 6.7–6.11.
pub const JOYSTICK_AXES: [&str; 6] = ["x", "y", "z", "rx", "ry", "rz"];

/// Gains of one joystick axis (tables 6.7, 6.9). Translation axes (x, y, z) in N/m, N·s/m
/// and m; rotation axes (rx, ry, rz) in N·m/rad, N·m·s/rad and rad.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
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
    /// The largest `[kp_max, kd]` the joystick renders, on translation axes (N/m, N·s/m)
    /// and on rotation axes (N·m/rad, N·m·s/rad); infinite where the machine file states
    /// none.
    pub max_gains: [[f64; 2]; 2],
    /// Gains per axis, in [`JOYSTICK_AXES`] order: the default profile, what every session
    /// and scenario starts with.
    pub gains: [AxisGains; 6],
    /// Other named gain sets a trainer may choose (the thesis's table as printed, say); the
    /// certificate (4.14) is checked when one is chosen, not here.
    pub profiles: Vec<GainProfile>,
    /// Detent per axis, where the machine uses one.
    pub detent: Option<[DetentAxis; 6]>,
}

/// The name of the gains a machine file's `[joystick_gains]` gives.
pub const DEFAULT_GAIN_PROFILE: &str = "default";

/// A named set of joystick gains from the machine file's `[joystick_gain_profiles.NAME]`.
#[derive(Clone, Debug, PartialEq)]
pub struct GainProfile {
    /// Its name: lower-case letters, digits and `-`.
    pub name: String,
    /// Where its numbers come from.
    pub source: String,
    /// Gains per axis, in [`JOYSTICK_AXES`] order.
    pub gains: [AxisGains; 6],
}

impl Joystick {
    /// The gains of profile `name` ([`DEFAULT_GAIN_PROFILE`]: [`Joystick::gains`]).
    pub fn profile(&self, name: &str) -> Option<[AxisGains; 6]> {
        if name == DEFAULT_GAIN_PROFILE {
            return Some(self.gains);
        }
        self.profiles
            .iter()
            .find(|p| p.name == name)
            .map(|p| p.gains)
    }

    /// Every profile's name, the default first.
    pub fn profile_names(&self) -> Vec<&str> {
        std::iter::once(DEFAULT_GAIN_PROFILE)
            .chain(self.profiles.iter().map(|p| p.name.as_str()))
            .collect()
    }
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
    /// Every coordinate.
    pub const ALL: [Self; 6] = [
        Self::R,
        Self::Theta,
        Self::Z,
        Self::BucketAngle,
        Self::Pitch,
        Self::Roll,
    ];

    /// The coordinate of a name ([`Self::name`]).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.name() == name)
    }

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

/// The pumps: variable-displacement, load-sensing, with a pressure cut-off and a power
/// (torque) limiter, driven by the engine at its rated speed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pump {
    /// Largest flow of all pumps together at rated speed (count · displacement · speed), m³/s.
    pub max_flow_m3_per_s: f64,
    /// Hydraulic power the engine can give the pumps (engine power · pump efficiency), W.
    pub max_power_w: f64,
    /// Pump pressure with no function working (the load-sensing standby), Pa.
    pub standby_pressure_pa: f64,
    /// Load-sensing margin: the pump holds its pressure this far above the highest load, Pa.
    pub margin_pa: f64,
    /// Pressure cut-off (the main relief): the pump never delivers above it, Pa.
    pub max_pressure_pa: f64,
}

/// The hydraulic circuit that feeds every valve: a load-sensing pump with flow sharing
/// (post-compensated valves: when the pump cannot deliver what the spools ask, every
/// function gets the same share of its demand).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HydraulicCircuit {
    /// The pumps.
    pub pump: Pump,
    /// Port-relief setting of every chamber, Pa.
    pub relief_pressure_pa: f64,
    /// Tank (return) pressure, Pa: the anti-cavitation valves refill a chamber from it.
    pub tank_pressure_pa: f64,
    /// Effective bulk modulus of oil and hoses, Pa.
    pub bulk_modulus_pa: f64,
    /// Oil density, kg/m³.
    pub oil_density_kg_m3: f64,
}

/// The valve, chambers, friction and joint servo of one actuator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ValveDrive {
    /// Flow through one metering edge at full opening and the rated drop, m³/s.
    pub rated_flow_m3_per_s: f64,
    /// The rated pressure drop, Pa.
    pub rated_drop_pa: f64,
    /// Meter-out edges' flow coefficient as a share of the meter-in edges'.
    pub meter_out_ratio: f64,
    /// Spool time constant (first order), s.
    pub spool_time_constant_s: f64,
    /// Oil volume of each chamber (or motor port) and its hose at zero stroke, m³.
    pub dead_volume_m3: f64,
    /// Cross-port leakage, m³/s per Pa.
    pub leakage_m3_per_s_per_pa: f64,
    /// Coulomb friction: N at the rod (cylinder) or N·m at the joint (motor).
    pub coulomb_friction: f64,
    /// Viscous friction: N·s/m at the rod or N·m·s/rad at the joint.
    pub viscous_friction: f64,
    /// Joint servo gain: spool opening (fraction of full) per radian of set-point error.
    pub servo_gain_per_rad: f64,
    /// Joint servo dynamic pressure feedback: spool closing per pascal of high-passed load
    /// pressure (the machine's controller damps the oil column with its transducers).
    pub servo_pressure_feedback_per_pa: f64,
    /// Joint servo rate feedback: spool opening per unit of `(q̇_r − q̇)/g`, g the joint
    /// rate a full spool gives (a big inertia such as the swing needs the valve shut before
    /// it arrives; 0 for none).
    pub servo_rate_feedback: f64,
    /// Natural frequency of the critically damped filter `r̈ = ω²(q_d − r) − 2ω·ṙ` that
    /// shapes the set-point q_d into the reference r the servo tracks (ṙ held within the
    /// joint's rate limit), rad/s.
    pub servo_reference_rad_per_s: f64,
}

/// The undercarriage: the base frame C0 rides on it, and it rests on the ground on its
/// tracks (unilateral, stiff, damped supports at the corners of the footprint).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Undercarriage {
    /// Mass of tracks and frame, kg.
    pub mass_kg: f64,
    /// Their centre of mass in C0, m.
    pub com_in_base_m: Vector3<f64>,
    /// Their inertia about that centre, C0 axes, kg·m².
    pub inertia_kg_m2: Matrix3<f64>,
    /// Length of the track footprint along X0, m.
    pub track_length_m: f64,
    /// Distance between the track centre lines along Y0, m.
    pub track_gauge_m: f64,
    /// Width of one track shoe, m.
    pub shoe_width_m: f64,
    /// Height of C0 above the ground, m.
    pub base_height_m: f64,
    /// Vertical stiffness of the tracks on the ground, all four footprint corners together, N/m.
    pub ground_stiffness_n_per_m: f64,
    /// Vertical damping of the tracks on the ground, all corners together, N·s/m.
    pub ground_damping_n_s_per_m: f64,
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
    /// Valve drive of each joint's actuator.
    pub drives: Vec<ValveDrive>,
    /// The hydraulic circuit.
    pub hydraulics: HydraulicCircuit,
    /// The undercarriage.
    pub undercarriage: Undercarriage,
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
    /// The operator's task coordinates in Jacobian row order: excavator r, θ, z, bucket
    /// angle; feller-buncher r, θ, z, pitch, roll.
    pub fn task_coordinates(&self) -> &'static [TaskCoordinate] {
        use TaskCoordinate::*;
        match self.arm {
            Arm::Excavator(_) => &[R, Theta, Z, BucketAngle],
            Arm::FellerBuncher(_) => &[R, Theta, Z, Pitch, Roll],
        }
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// Rest pose, rad.
    pub fn home_rad(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.home_rad).collect()
    }
}
