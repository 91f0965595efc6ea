//! The machine file form: every thesis table with its source, in the table's own units
//! (named in each field), and its one conversion to the SI [`Machine`].
//!
//! The file form derives `Deserialize` only; parsing TOML text and naming the file is the
//! server's job. Validation reports the field path and the reason.

mod actuators;
mod joystick;

pub use actuators::{ActuatorFile, CylinderFile, FourBarFile, SwingMotorFile, TwoBarFile};
pub use joystick::{
    AxisMapEntryFile, AxisMapFile, DetentFile, ForceSaturationFile, JoystickFile,
    JoystickGainsFile, RotationDetentFile, RotationGainsFile, TranslationDetentFile,
    TranslationGainsFile,
};

use crate::kinematics::{DhChain, DhLink, Excavator, FellerBuncher, JointLimit};
use crate::machine::{
    Actuator, Arm, AxisMapping, HydraulicCircuit, Joint, LinkInertia, Machine, Provenance, Pump,
    TaskCoordinate, Undercarriage, ValveDrive,
};
use nalgebra::{DMatrix, Matrix3, SymmetricEigen, Vector3};
use serde::Deserialize;
use std::f64::consts::PI;

const MM: f64 = 1e-3;
const IN2_TO_M2: f64 = 0.0254 * 0.0254;
/// Tables 6.7–6.11 give rotational stiffness in units of 100 N·m/rad.
const HUNDRED_NM: f64 = 100.0;
/// Tables 6.7 and 6.9 give rotational deadbands in units of 0.0001 rad.
const HUNDRED_URAD: f64 = 1e-4;
const KILO: f64 = 1e3;

/// A field that failed validation.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct DescriptionError {
    /// Path of the field, e.g. `joints[2].min_deg`.
    pub field: String,
    /// Why it is rejected.
    pub reason: String,
}

fn fail<T>(field: impl Into<String>, reason: impl Into<String>) -> Result<T, DescriptionError> {
    Err(DescriptionError {
        field: field.into(),
        reason: reason.into(),
    })
}

fn finite(field: &str, value: f64) -> Result<f64, DescriptionError> {
    if value.is_finite() {
        Ok(value)
    } else {
        fail(field, format!("must be finite, got {value}"))
    }
}

fn positive(field: &str, value: f64) -> Result<f64, DescriptionError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        fail(field, format!("must be a positive number, got {value}"))
    }
}

fn non_negative(field: &str, value: f64) -> Result<f64, DescriptionError> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        fail(field, format!("must be zero or positive, got {value}"))
    }
}

/// Machine class.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum MachineKind {
    /// 4-DOF excavator, DH table 2.1.
    Excavator,
    /// 5-DOF feller-buncher, DH table 2.2.
    FellerBuncher,
}

impl MachineKind {
    fn dof(self) -> usize {
        match self {
            Self::Excavator => 4,
            Self::FellerBuncher => 5,
        }
    }

    fn task_coordinates(self) -> &'static [TaskCoordinate] {
        use TaskCoordinate::*;
        match self {
            Self::Excavator => &[R, Theta, Z, BucketAngle],
            Self::FellerBuncher => &[R, Theta, Z, Pitch, Roll],
        }
    }
}

/// A whole machine file.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MachineFile {
    /// Stable identifier: lower-case letters, digits and `-`.
    pub id: String,
    /// Human-readable name.
    pub name: String,
    /// Machine class.
    pub kind: MachineKind,
    /// One per joint, base to tip: DH row, limits, rate, home.
    pub joints: Vec<JointFile>,
    /// One per joint: mass properties of the link it moves.
    pub links: Vec<LinkFile>,
    /// One per joint: what drives it.
    pub actuators: Vec<ActuatorFile>,
    /// The maglev joystick.
    pub joystick: JoystickFile,
    /// Tables 6.7 / 6.9: the default gains.
    pub joystick_gains: JoystickGainsFile,
    /// Other named gain sets, `[joystick_gain_profiles.NAME]`, each as `[joystick_gains]`.
    #[serde(default)]
    pub joystick_gain_profiles: std::collections::BTreeMap<String, JoystickGainsFile>,
    /// Tables 6.8 / 6.10.
    pub force_saturation: ForceSaturationFile,
    /// Table 6.11, where used.
    #[serde(default)]
    pub detent: Option<DetentFile>,
    /// Joystick axes to task coordinates.
    pub axis_map: AxisMapFile,
    /// The hydraulic circuit (for the simulator).
    pub hydraulics: HydraulicsFile,
    /// The undercarriage (for the tip-over margin).
    pub undercarriage: UndercarriageFile,
}

/// The hydraulic circuit: the pumps and their engine, the reliefs, the oil.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HydraulicsFile {
    /// Where the numbers come from.
    pub source: String,
    /// Which fields are assumed.
    #[serde(default)]
    pub assumed: Vec<String>,
    /// How the pumps' flow reaches the valves: `load_sensing_flow_sharing` (the one modelled:
    /// a load-sensing pump and post-compensated valves that share a short flow alike).
    pub circuit: String,
    /// Number of main pumps.
    pub pump_count: u32,
    /// Displacement of one pump, cm³/rev.
    pub pump_displacement_cm3_per_rev: f64,
    /// Pump (engine) speed at the rated point, rpm.
    pub pump_speed_rpm: f64,
    /// Engine power, kW.
    pub engine_power_kw: f64,
    /// Overall pump efficiency (hydraulic power out over shaft power in), 0–1.
    pub pump_efficiency: f64,
    /// Load-sensing standby pressure, MPa.
    pub standby_pressure_mpa: f64,
    /// Load-sensing margin (pump pressure above the highest load), MPa.
    pub load_sensing_margin_mpa: f64,
    /// Pressure cut-off / main relief, MPa.
    pub max_pressure_mpa: f64,
    /// Port-relief setting, MPa.
    pub relief_pressure_mpa: f64,
    /// Tank pressure, MPa.
    pub tank_pressure_mpa: f64,
    /// Effective bulk modulus, MPa.
    pub bulk_modulus_mpa: f64,
    /// Oil density, kg/m³.
    pub oil_density_kg_m3: f64,
}

/// The undercarriage.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UndercarriageFile {
    /// Where the numbers come from.
    pub source: String,
    /// Which fields are assumed.
    #[serde(default)]
    pub assumed: Vec<String>,
    /// Mass, kg.
    pub mass_kg: f64,
    /// Centre of mass in C0, mm.
    pub com_mm: [f64; 3],
    /// Inertia about the centre of mass `[Ixx, Iyy, Izz]`, C0 axes, kg·m².
    pub inertia_kg_m2: [f64; 3],
    /// Track footprint length, mm.
    pub track_length_mm: f64,
    /// Track gauge (centre to centre), mm.
    pub track_gauge_mm: f64,
    /// Shoe width, mm.
    pub shoe_width_mm: f64,
    /// Height of C0 above the ground, mm.
    pub base_height_mm: f64,
    /// Vertical stiffness of the tracks on the ground, the whole footprint, kN/mm.
    pub ground_stiffness_kn_per_mm: f64,
    /// Vertical damping of the tracks on the ground, the whole footprint, kN·s/m.
    pub ground_damping_kn_s_per_m: f64,
}

/// The valve drive of one actuator.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveFile {
    /// Flow at full opening and the rated drop, per metering edge, L/min.
    pub rated_flow_l_per_min: f64,
    /// Rated drop, MPa.
    pub rated_drop_mpa: f64,
    /// The meter-out edges' size as a share of the meter-in edges' (below 1: the outlet
    /// throttles a load that would run ahead of the oil, as a boom-down notch does).
    pub meter_out_ratio: f64,
    /// Spool time constant, ms.
    pub spool_time_constant_ms: f64,
    /// Oil volume per chamber (motor port) and hose at zero stroke, L.
    pub dead_volume_l: f64,
    /// Cross-port leakage, L/min per MPa.
    pub leakage_l_per_min_per_mpa: f64,
    /// Coulomb friction at the rod, N (cylinders).
    pub coulomb_friction_n: Option<f64>,
    /// Viscous friction at the rod, N·s/m (cylinders).
    pub viscous_friction_n_s_per_m: Option<f64>,
    /// Coulomb friction at the joint, N·m (swing motor).
    pub coulomb_friction_nm: Option<f64>,
    /// Viscous friction at the joint, N·m·s/rad (swing motor).
    pub viscous_friction_nm_s_per_rad: Option<f64>,
    /// Joint servo: spool opening (fraction of full) per degree of set-point error.
    pub servo_gain_per_deg: f64,
    /// Joint servo: spool closing per MPa of high-passed load pressure.
    pub servo_pressure_feedback_per_mpa: f64,
    /// Joint servo: spool opening per unit of rate error over the rate a full spool gives
    /// (default 0).
    #[serde(default)]
    pub servo_rate_feedback: f64,
    /// Joint servo: natural frequency of the critically damped filter that shapes the
    /// set-point the servo tracks (its acceleration stays continuous, so the oil column is
    /// not struck), Hz.
    pub servo_reference_hz: f64,
}

/// One DH row (standard convention, `Rz(θ) Tz(d) Tx(a) Rx(α)`) with its joint's limits.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointFile {
    /// Joint name.
    pub name: String,
    /// Where the numbers come from.
    pub source: String,
    /// Which fields are assumed.
    #[serde(default)]
    pub assumed: Vec<String>,
    /// aᵢ, mm.
    pub a_mm: f64,
    /// αᵢ, degrees.
    pub alpha_deg: f64,
    /// dᵢ, mm.
    pub d_mm: f64,
    /// Lower limit, degrees.
    pub min_deg: f64,
    /// Upper limit, degrees.
    pub max_deg: f64,
    /// Turns without end (limits ignored).
    #[serde(default)]
    pub continuous: bool,
    /// Largest speed, degrees per second.
    pub max_rate_deg_per_s: f64,
    /// Rest angle, degrees.
    pub home_deg: f64,
}

/// Mass properties of one link in its DH frame.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkFile {
    /// The joint that moves this link.
    pub joint: String,
    /// Where the numbers come from.
    pub source: String,
    /// Which fields are assumed.
    #[serde(default)]
    pub assumed: Vec<String>,
    /// Mass, kg.
    pub mass_kg: f64,
    /// Centre of mass in the link's DH frame, mm.
    pub com_mm: [f64; 3],
    /// Inertia about the centre of mass `[Ixx, Iyy, Izz, Ixy, Ixz, Iyz]`, kg·m².
    pub inertia_kg_m2: [f64; 6],
}

/// An entry of a per-joint section (`links`, `actuators`): the joint it is for and where
/// its numbers come from.
trait JointEntry {
    fn joint(&self) -> &str;
    fn source(&self) -> &str;
    fn assumed(&self) -> &[String];
}

/// [`JointEntry`] for the per-joint sections' entries, whose fields say it alike.
macro_rules! joint_entries {
    ($($entry:ty),*) => {$(
        impl JointEntry for $entry {
            fn joint(&self) -> &str {
                &self.joint
            }
            fn source(&self) -> &str {
                &self.source
            }
            fn assumed(&self) -> &[String] {
                &self.assumed
            }
        }
    )*};
}
joint_entries!(LinkFile, ActuatorFile);

/// What every per-joint section must be: one entry per joint, in joint order (entry i names
/// joint i); each entry's provenance is kept.
fn per_joint<E: JointEntry>(
    section: &str,
    entries: &[E],
    joints: &[Joint],
    sources: &mut Vec<Provenance>,
) -> Result<(), DescriptionError> {
    if entries.len() != joints.len() {
        return fail(
            section,
            format!(
                "needs one entry per joint ({}), got {}",
                joints.len(),
                entries.len()
            ),
        );
    }
    for (i, (entry, joint)) in entries.iter().zip(joints).enumerate() {
        sources.push(provenance(
            format!("{section}[{i}]"),
            entry.source(),
            entry.assumed(),
        )?);
        if entry.joint() != joint.name {
            return fail(
                format!("{section}[{i}].joint"),
                format!(
                    "entry {i} must be for joint {:?}, got {:?}",
                    joint.name,
                    entry.joint()
                ),
            );
        }
    }
    Ok(())
}

fn provenance(
    section: String,
    source: &str,
    assumed: &[String],
) -> Result<Provenance, DescriptionError> {
    if source.trim().is_empty() {
        return fail(
            format!("{section}.source"),
            "must name the thesis table or say `assumed: …`",
        );
    }
    for (i, name) in assumed.iter().enumerate() {
        if name.trim().is_empty() {
            return fail(format!("{section}.assumed[{i}]"), "must name a field");
        }
    }
    Ok(Provenance {
        section,
        source: source.to_owned(),
        assumed: assumed.to_vec(),
    })
}

impl MachineFile {
    /// Validates every field and converts to SI once.
    pub fn into_machine(self) -> Result<Machine, DescriptionError> {
        let mut sources = Vec::new();
        if self.id.is_empty()
            || !self
                .id
                .chars()
                .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-')
        {
            return fail(
                "id",
                format!(
                    "must be lower-case letters, digits and '-', got {:?}",
                    self.id
                ),
            );
        }
        if self.name.trim().is_empty() {
            return fail("name", "must not be empty");
        }
        let dof = self.kind.dof();
        if self.joints.len() != dof {
            return fail(
                "joints",
                format!(
                    "a {:?} has {dof} joints, the file lists {}",
                    self.kind,
                    self.joints.len()
                ),
            );
        }
        let (joints, dh) = self.convert_joints(&mut sources)?;
        let arm = build_arm(self.kind, &dh, &joints)?;
        let links = self.convert_links(&joints, &mut sources)?;
        let actuators = self.convert_actuators(&joints, &mut sources)?;
        let drives = self.convert_drives()?;
        let hydraulics = self.convert_hydraulics(&mut sources)?;
        check_rates(&joints, &actuators, &drives, &hydraulics)?;
        let undercarriage = self.convert_undercarriage(&mut sources)?;
        let joystick = self.convert_joystick(&mut sources)?;
        let force_saturation = self.convert_saturation(&mut sources)?;
        let axis_map = self.convert_axis_map(&joystick, &mut sources)?;
        check_task_rates(&arm, &joints, &axis_map)?;
        Ok(Machine {
            id: self.id,
            name: self.name,
            arm,
            joints,
            links,
            actuators,
            drives,
            hydraulics,
            undercarriage,
            joystick,
            force_saturation,
            axis_map,
            provenance: sources,
        })
    }

    fn convert_joints(
        &self,
        sources: &mut Vec<Provenance>,
    ) -> Result<(Vec<Joint>, Vec<DhLink>), DescriptionError> {
        let mut joints = Vec::with_capacity(self.joints.len());
        let mut dh = Vec::with_capacity(self.joints.len());
        for (i, j) in self.joints.iter().enumerate() {
            let at = |field: &str| format!("joints[{i}].{field}");
            sources.push(provenance(format!("joints[{i}]"), &j.source, &j.assumed)?);
            if j.name.trim().is_empty() {
                return fail(at("name"), "must not be empty");
            }
            if self.joints[..i].iter().any(|other| other.name == j.name) {
                return fail(at("name"), format!("duplicate joint name {:?}", j.name));
            }
            dh.push(DhLink {
                a_m: finite(&at("a_mm"), j.a_mm)? * MM,
                alpha_rad: finite(&at("alpha_deg"), j.alpha_deg)?.to_radians(),
                d_m: finite(&at("d_mm"), j.d_mm)? * MM,
            });
            let (min, max) = (
                finite(&at("min_deg"), j.min_deg)?,
                finite(&at("max_deg"), j.max_deg)?,
            );
            if min >= max {
                return fail(
                    at("max_deg"),
                    format!("must exceed min_deg ({min}), got {max}"),
                );
            }
            if !j.continuous && max - min > 360.0 {
                return fail(
                    at("max_deg"),
                    "a bounded joint's range must not exceed 360°; set `continuous = true`",
                );
            }
            let home = finite(&at("home_deg"), j.home_deg)?;
            if !j.continuous && !(min..=max).contains(&home) {
                return fail(
                    at("home_deg"),
                    format!("{home}° is outside the limits {min}° to {max}°"),
                );
            }
            joints.push(Joint {
                name: j.name.clone(),
                limit: JointLimit {
                    min_rad: min.to_radians(),
                    max_rad: max.to_radians(),
                    continuous: j.continuous,
                },
                max_rate_rad_per_s: positive(&at("max_rate_deg_per_s"), j.max_rate_deg_per_s)?
                    .to_radians(),
                home_rad: home.to_radians(),
            });
        }
        Ok((joints, dh))
    }

    fn convert_links(
        &self,
        joints: &[Joint],
        sources: &mut Vec<Provenance>,
    ) -> Result<Vec<LinkInertia>, DescriptionError> {
        per_joint("links", &self.links, joints, sources)?;
        let mut links = Vec::with_capacity(joints.len());
        for (i, link) in self.links.iter().enumerate() {
            let at = |field: &str| format!("links[{i}].{field}");
            let mass_kg = positive(&at("mass_kg"), link.mass_kg)?;
            let com = link.com_mm;
            for (k, c) in com.iter().enumerate() {
                finite(&at(&format!("com_mm[{k}]")), *c)?;
            }
            let [ixx, iyy, izz, ixy, ixz, iyz] = link.inertia_kg_m2;
            for (k, v) in link.inertia_kg_m2.iter().enumerate() {
                finite(&at(&format!("inertia_kg_m2[{k}]")), *v)?;
            }
            #[rustfmt::skip]
            let inertia = Matrix3::new(
                ixx, ixy, ixz,
                ixy, iyy, iyz,
                ixz, iyz, izz,
            );
            let mut principal = SymmetricEigen::new(inertia).eigenvalues;
            principal.as_mut_slice().sort_by(f64::total_cmp);
            let [small, middle, large] = [principal[0], principal[1], principal[2]];
            if small <= 0.0 || small + middle < large * (1.0 - 1e-9) {
                return fail(
                    at("inertia_kg_m2"),
                    format!(
                        "not a physical inertia: principal moments {small:.4}, {middle:.4}, {large:.4} kg·m² \
                         must be positive and obey the triangle inequality"
                    ),
                );
            }
            links.push(LinkInertia {
                mass_kg,
                com_in_link_m: Vector3::new(com[0], com[1], com[2]) * MM,
                inertia_about_com_kg_m2: inertia,
            });
        }
        Ok(links)
    }

    fn convert_drives(&self) -> Result<Vec<ValveDrive>, DescriptionError> {
        const L_PER_MIN: f64 = 1e-3 / 60.0;
        let mut drives = Vec::with_capacity(self.actuators.len());
        for (i, a) in self.actuators.iter().enumerate() {
            let d = &a.drive;
            let at = |field: &str| format!("actuators[{i}].drive.{field}");
            let motor = a.swing_motor.is_some();
            let friction = (
                d.coulomb_friction_n,
                d.viscous_friction_n_s_per_m,
                d.coulomb_friction_nm,
                d.viscous_friction_nm_s_per_rad,
            );
            let (coulomb, viscous) = match (motor, friction) {
                (false, (Some(c), Some(v), None, None)) => (
                    non_negative(&at("coulomb_friction_n"), c)?,
                    non_negative(&at("viscous_friction_n_s_per_m"), v)?,
                ),
                (true, (None, None, Some(c), Some(v))) => (
                    non_negative(&at("coulomb_friction_nm"), c)?,
                    non_negative(&at("viscous_friction_nm_s_per_rad"), v)?,
                ),
                (false, _) => {
                    return fail(
                        at("coulomb_friction_n"),
                        "a cylinder's drive gives coulomb_friction_n and viscous_friction_n_s_per_m (at the rod)",
                    );
                }
                (true, _) => {
                    return fail(
                        at("coulomb_friction_nm"),
                        "a swing motor's drive gives coulomb_friction_nm and viscous_friction_nm_s_per_rad (at the joint)",
                    );
                }
            };
            drives.push(ValveDrive {
                rated_flow_m3_per_s: positive(&at("rated_flow_l_per_min"), d.rated_flow_l_per_min)?
                    * L_PER_MIN,
                rated_drop_pa: positive(&at("rated_drop_mpa"), d.rated_drop_mpa)? * 1e6,
                meter_out_ratio: positive(&at("meter_out_ratio"), d.meter_out_ratio)?,
                spool_time_constant_s: positive(
                    &at("spool_time_constant_ms"),
                    d.spool_time_constant_ms,
                )? * 1e-3,
                dead_volume_m3: positive(&at("dead_volume_l"), d.dead_volume_l)? * 1e-3,
                leakage_m3_per_s_per_pa: non_negative(
                    &at("leakage_l_per_min_per_mpa"),
                    d.leakage_l_per_min_per_mpa,
                )? * L_PER_MIN
                    / 1e6,
                coulomb_friction: coulomb,
                viscous_friction: viscous,
                servo_gain_per_rad: positive(&at("servo_gain_per_deg"), d.servo_gain_per_deg)?
                    .to_degrees(),
                servo_pressure_feedback_per_pa: non_negative(
                    &at("servo_pressure_feedback_per_mpa"),
                    d.servo_pressure_feedback_per_mpa,
                )? * 1e-6,
                servo_rate_feedback: non_negative(
                    &at("servo_rate_feedback"),
                    d.servo_rate_feedback,
                )?,
                servo_reference_rad_per_s: positive(
                    &at("servo_reference_hz"),
                    d.servo_reference_hz,
                )? * 2.0
                    * PI,
            });
        }
        Ok(drives)
    }

    fn convert_hydraulics(
        &self,
        sources: &mut Vec<Provenance>,
    ) -> Result<HydraulicCircuit, DescriptionError> {
        const CIRCUIT: &str = "load_sensing_flow_sharing";
        let h = &self.hydraulics;
        sources.push(provenance("hydraulics".into(), &h.source, &h.assumed)?);
        if h.circuit != CIRCUIT {
            return fail(
                "hydraulics.circuit",
                format!(
                    "{:?} is not modelled; the one circuit is {CIRCUIT:?} (a load-sensing pump, post-compensated valves)",
                    h.circuit
                ),
            );
        }
        if h.pump_count == 0 {
            return fail("hydraulics.pump_count", "must be at least 1");
        }
        let efficiency = positive("hydraulics.pump_efficiency", h.pump_efficiency)?;
        if efficiency > 1.0 {
            return fail("hydraulics.pump_efficiency", "must be at most 1");
        }
        let mpa = |field: &str, value: f64| -> Result<f64, DescriptionError> {
            Ok(positive(&format!("hydraulics.{field}"), value)? * 1e6)
        };
        let standby = mpa("standby_pressure_mpa", h.standby_pressure_mpa)?;
        let margin = mpa("load_sensing_margin_mpa", h.load_sensing_margin_mpa)?;
        let max_pressure = mpa("max_pressure_mpa", h.max_pressure_mpa)?;
        let relief = mpa("relief_pressure_mpa", h.relief_pressure_mpa)?;
        let tank = non_negative("hydraulics.tank_pressure_mpa", h.tank_pressure_mpa)? * 1e6;
        if !(tank < standby && standby < max_pressure && margin < max_pressure) {
            return fail(
                "hydraulics.max_pressure_mpa",
                "needs tank < standby < max pressure and a margin below the max pressure",
            );
        }
        if relief < max_pressure {
            return fail(
                "hydraulics.relief_pressure_mpa",
                "the port reliefs must be set at or above the pump's max pressure (they guard the chambers against outside loads)",
            );
        }
        let displacement_m3 = positive(
            "hydraulics.pump_displacement_cm3_per_rev",
            h.pump_displacement_cm3_per_rev,
        )? * 1e-6;
        let speed_rev_per_s = positive("hydraulics.pump_speed_rpm", h.pump_speed_rpm)? / 60.0;
        Ok(HydraulicCircuit {
            pump: Pump {
                max_flow_m3_per_s: f64::from(h.pump_count) * displacement_m3 * speed_rev_per_s,
                max_power_w: positive("hydraulics.engine_power_kw", h.engine_power_kw)?
                    * 1e3
                    * efficiency,
                standby_pressure_pa: standby,
                margin_pa: margin,
                max_pressure_pa: max_pressure,
            },
            relief_pressure_pa: relief,
            tank_pressure_pa: tank,
            bulk_modulus_pa: positive("hydraulics.bulk_modulus_mpa", h.bulk_modulus_mpa)? * 1e6,
            oil_density_kg_m3: positive("hydraulics.oil_density_kg_m3", h.oil_density_kg_m3)?,
        })
    }

    fn convert_undercarriage(
        &self,
        sources: &mut Vec<Provenance>,
    ) -> Result<Undercarriage, DescriptionError> {
        let u = &self.undercarriage;
        sources.push(provenance("undercarriage".into(), &u.source, &u.assumed)?);
        for (k, c) in u.com_mm.iter().enumerate() {
            finite(&format!("undercarriage.com_mm[{k}]"), *c)?;
        }
        let mut inertia = [0.0; 3];
        for (k, i) in u.inertia_kg_m2.iter().enumerate() {
            inertia[k] = positive(&format!("undercarriage.inertia_kg_m2[{k}]"), *i)?;
        }
        Ok(Undercarriage {
            mass_kg: positive("undercarriage.mass_kg", u.mass_kg)?,
            com_in_base_m: Vector3::from(u.com_mm) * MM,
            inertia_kg_m2: Matrix3::from_diagonal(&Vector3::from(inertia)),
            track_length_m: positive("undercarriage.track_length_mm", u.track_length_mm)? * MM,
            track_gauge_m: positive("undercarriage.track_gauge_mm", u.track_gauge_mm)? * MM,
            shoe_width_m: positive("undercarriage.shoe_width_mm", u.shoe_width_mm)? * MM,
            base_height_m: positive("undercarriage.base_height_mm", u.base_height_mm)? * MM,
            ground_stiffness_n_per_m: positive(
                "undercarriage.ground_stiffness_kn_per_mm",
                u.ground_stiffness_kn_per_mm,
            )? * 1e6,
            ground_damping_n_s_per_m: positive(
                "undercarriage.ground_damping_kn_s_per_m",
                u.ground_damping_kn_s_per_m,
            )? * 1e3,
        })
    }
}

fn build_arm(kind: MachineKind, dh: &[DhLink], joints: &[Joint]) -> Result<Arm, DescriptionError> {
    let limits: Vec<JointLimit> = joints.iter().map(|j| j.limit).collect();
    let structure = |reason: &str| {
        fail(
            "joints",
            format!("{reason}; the closed-form inverse kinematics needs it"),
        )
    };
    match kind {
        MachineKind::Excavator => {
            let (Ok(links), Ok(limits)) = (
                <[DhLink; 4]>::try_from(dh),
                <[JointLimit; 4]>::try_from(limits.as_slice()),
            ) else {
                return structure("an excavator has 4 joints");
            };
            Excavator::new(DhChain::new(links), limits)
                .map(Arm::Excavator)
                .or_else(structure)
        }
        MachineKind::FellerBuncher => {
            let (Ok(links), Ok(limits)) = (
                <[DhLink; 5]>::try_from(dh),
                <[JointLimit; 5]>::try_from(limits.as_slice()),
            ) else {
                return structure("a feller-buncher has 5 joints");
            };
            FellerBuncher::new(DhChain::new(links), limits)
                .map(Arm::FellerBuncher)
                .or_else(structure)
        }
    }
}

/// Each full-scale task rate is one the joints give at the home pose: the coordinate moved
/// alone at full deflection needs `q̇ = J⁻¹·e_k·|v_k|` (J the controller's task Jacobian at
/// home, [`Excavator::task_jacobian`] of the bucket tip or
/// [`FellerBuncher::task_jacobian_approach1`]), and every `|q̇_j|` must be within joint j's
/// rate limit — otherwise the controller slows that axis below its full scale from the start.
fn check_task_rates(
    arm: &Arm,
    joints: &[Joint],
    axis_map: &[AxisMapping],
) -> Result<(), DescriptionError> {
    let home: Vec<f64> = joints.iter().map(|j| j.home_rad).collect();
    let shape = || DescriptionError {
        field: "joints".into(),
        reason: format!("the arm needs one home angle per joint, got {}", home.len()),
    };
    let (jacobian, coordinates) = match arm {
        Arm::Excavator(e) => {
            let q = <[f64; 4]>::try_from(home.as_slice()).map_err(|_| shape())?;
            let j = e.task_jacobian(&q, e.bucket_tip_offset());
            (
                DMatrix::from_column_slice(4, 4, j.as_slice()),
                MachineKind::Excavator.task_coordinates(),
            )
        }
        Arm::FellerBuncher(f) => {
            let q = <[f64; 5]>::try_from(home.as_slice()).map_err(|_| shape())?;
            let j = f.task_jacobian_approach1(&q);
            (
                DMatrix::from_column_slice(5, 5, j.as_slice()),
                MachineKind::FellerBuncher.task_coordinates(),
            )
        }
    };
    let Some(inverse) = jacobian.try_inverse() else {
        return fail(
            "joints",
            "the home pose is a singularity of the task Jacobian: no task rate can be commanded there",
        );
    };
    for (i, mapping) in axis_map.iter().enumerate() {
        let Some(row) = coordinates.iter().position(|c| *c == mapping.task) else {
            continue;
        };
        let rate = mapping.full_scale_rate.abs();
        let needed = inverse.column(row) * rate;
        for (j, joint) in joints.iter().enumerate() {
            if needed[j].abs() > joint.max_rate_rad_per_s * (1.0 + 1e-9) {
                let (field, shown, unit) = if mapping.task.is_linear() {
                    ("full_scale_rate_m_per_s", rate, "m/s")
                } else {
                    ("full_scale_rate_deg_per_s", rate.to_degrees(), "°/s")
                };
                return fail(
                    format!("axis_map.map[{i}].{field}"),
                    format!(
                        "{} at {shown:.3} {unit} needs {} at {:.1}°/s at the home pose, more than its limit joints[{j}].max_rate_deg_per_s = {:.1}°/s",
                        mapping.task.name(),
                        joint.name,
                        needed[j].abs().to_degrees(),
                        joint.max_rate_rad_per_s.to_degrees()
                    ),
                );
            }
        }
    }
    Ok(())
}

/// Each joint's rate limit (what the controller commands at most) is one the hydraulics
/// give everywhere in its range and both ways: a full spool passes
/// `Q = Q_rated·√(Δp_LS/Δp_rated)` (the compensated drop is the load-sensing margin), at most
/// the pumps' flow, and moves the joint at `Q/(A·|dl/dθ|)` (A the area fed: head extending,
/// annulus retracting) or `Q/D` for a motor.
fn check_rates(
    joints: &[Joint],
    actuators: &[Actuator],
    drives: &[ValveDrive],
    circuit: &HydraulicCircuit,
) -> Result<(), DescriptionError> {
    const SAMPLES: usize = 240;
    const L_PER_MIN: f64 = 1e-3 / 60.0;
    for (i, ((joint, actuator), drive)) in joints.iter().zip(actuators).zip(drives).enumerate() {
        let flow = (drive.rated_flow_m3_per_s
            * (circuit.pump.margin_pa / drive.rated_drop_pa).sqrt())
        .min(circuit.pump.max_flow_m3_per_s);
        let (slowest_rad_per_s, at_rad, how) = match actuator {
            Actuator::SwingMotor {
                displacement_m3_per_rad,
                gear_ratio,
            } => (
                flow / (displacement_m3_per_rad * gear_ratio),
                joint.home_rad,
                "turning",
            ),
            Actuator::Cylinder { cylinder, linkage } => {
                let n = f64::from(cylinder.count);
                let (lo, hi) = (joint.limit.min_rad, joint.limit.max_rad);
                let mut slowest = (f64::INFINITY, lo, "extending");
                for k in 0..=SAMPLES {
                    let theta = lo + (hi - lo) * k as f64 / SAMPLES as f64;
                    let Ok(g) = linkage.geometry(theta) else {
                        continue;
                    };
                    let arm = g.dl_dtheta_m_per_rad.abs();
                    for (area, how) in [
                        (cylinder.head_area_m2, "extending"),
                        (cylinder.rod_area_m2, "retracting"),
                    ] {
                        let rate = flow / (n * area * arm);
                        if rate < slowest.0 {
                            slowest = (rate, theta, how);
                        }
                    }
                }
                slowest
            }
        };
        if joint.max_rate_rad_per_s > slowest_rad_per_s * (1.0 + 1e-9) {
            return fail(
                format!("joints[{i}].max_rate_deg_per_s"),
                format!(
                    "{:.1}°/s is more than the hydraulics give: a full spool ({:.0} L/min at the {:.1} MPa load-sensing margin) moves the joint at {:.1}°/s at {:.1}° ({how})",
                    joint.max_rate_rad_per_s.to_degrees(),
                    flow / L_PER_MIN,
                    circuit.pump.margin_pa * 1e-6,
                    slowest_rad_per_s.to_degrees(),
                    at_rad.to_degrees()
                ),
            );
        }
    }
    Ok(())
}
