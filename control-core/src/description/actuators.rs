//! The actuators' part of the machine file: each joint's swing motor or cylinder (table
//! 6.3) and the linkage that turns its stroke into the joint's angle (two-bar, four-bar),
//! with the cylinders' stops checked against the joints' limits.

use super::{
    DescriptionError, DriveFile, IN2_TO_M2, MM, MachineFile, fail, finite, per_joint, positive,
};
use crate::machine::{Actuator, Cylinder, FourBar, Joint, Linkage, Provenance, TwoBar};
use serde::Deserialize;
use std::f64::consts::PI;

/// What drives one joint: a swing motor, or a cylinder with a two-bar or four-bar linkage.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorFile {
    /// The driven joint.
    pub joint: String,
    /// Where the numbers come from.
    pub source: String,
    /// Which fields are assumed (dotted, e.g. `cylinder.count`).
    #[serde(default)]
    pub assumed: Vec<String>,
    /// A hydraulic swing motor.
    pub swing_motor: Option<SwingMotorFile>,
    /// A hydraulic cylinder.
    pub cylinder: Option<CylinderFile>,
    /// Two-bar linkage (fig 6.35).
    pub two_bar: Option<TwoBarFile>,
    /// Four-bar linkage (fig 6.36).
    pub four_bar: Option<FourBarFile>,
    /// Valve, chambers, friction and joint servo (for the simulator).
    pub drive: DriveFile,
}

/// A swing motor.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwingMotorFile {
    /// Displacement, cm³ per motor revolution.
    pub displacement_cm3_per_rev: f64,
    /// Motor revolutions per swing revolution.
    pub gear_ratio: f64,
}

/// Cylinder geometry: areas as table 6.3 gives them (in²; the rod area is the rod-side
/// annulus) or diameters as table 6.4 does (mm; the rod side is the annulus between them).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CylinderFile {
    /// Head-side area, in² (table 6.3).
    pub head_area_in2: Option<f64>,
    /// Rod-side area, in² (table 6.3).
    pub rod_area_in2: Option<f64>,
    /// Bore, mm (table 6.4).
    pub head_diameter_mm: Option<f64>,
    /// Rod diameter, mm (table 6.4).
    pub rod_diameter_mm: Option<f64>,
    /// Identical cylinders in parallel.
    #[serde(default = "one")]
    pub count: u32,
    /// The areas (or diameters) given are the total of all `count` cylinders, as table 6.3's
    /// boom row is (twice the bucket row: two 4.5″ bores); default: per cylinder.
    #[serde(default)]
    pub areas_are_total: bool,
    /// Pin-to-pin length retracted, mm: the stop at one end of the joint's range.
    pub min_length_mm: f64,
    /// Pin-to-pin length extended, mm: the stop at the other end.
    pub max_length_mm: f64,
    /// End-of-stroke cushion length at each end, mm.
    pub cushion_mm: f64,
}

fn one() -> u32 {
    1
}

/// Two-bar linkage (tables 6.5, 6.6).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TwoBarFile {
    /// Side a, mm.
    pub a_mm: f64,
    /// Side b, mm.
    pub b_mm: f64,
    /// β at joint angle zero, degrees.
    pub beta_at_zero_deg: f64,
    /// +1 or −1: β = β₀ + direction·θ.
    pub beta_direction: i8,
}

/// Four-bar linkage (tables 6.5, 6.6), as published.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FourBarFile {
    /// r1, mm.
    pub r1_mm: f64,
    /// r2, mm.
    pub r2_mm: f64,
    /// r3, mm.
    pub r3_mm: f64,
    /// r4, mm.
    pub r4_mm: f64,
    /// γ, rad (the tables give radians).
    pub gamma_rad: f64,
    /// α, rad (the tables give radians).
    pub alpha_rad: f64,
    /// L, mm.
    #[serde(rename = "L_mm")]
    pub l_mm: f64,
    /// δ₀: angle of the bucket's reference line from the stick axis X3 at joint angle zero,
    /// degrees.
    pub crank_angle_at_zero_deg: f64,
    /// +1 or −1: the side of the line A→D that the rod-end pin C is on.
    pub assembly: i8,
}

impl MachineFile {
    pub(super) fn convert_actuators(
        &self,
        joints: &[Joint],
        sources: &mut Vec<Provenance>,
    ) -> Result<Vec<Actuator>, DescriptionError> {
        per_joint("actuators", &self.actuators, joints, sources)?;
        let mut actuators = Vec::with_capacity(joints.len());
        for (i, (a, joint)) in self.actuators.iter().zip(joints).enumerate() {
            let at = |field: &str| format!("actuators[{i}].{field}");
            let actuator = match (&a.swing_motor, &a.cylinder) {
                (Some(motor), None) => {
                    if a.two_bar.is_some() || a.four_bar.is_some() {
                        return fail(at("swing_motor"), "a swing motor has no linkage");
                    }
                    let displacement = positive(
                        &at("swing_motor.displacement_cm3_per_rev"),
                        motor.displacement_cm3_per_rev,
                    )?;
                    Actuator::SwingMotor {
                        displacement_m3_per_rad: displacement * 1e-6 / (2.0 * PI),
                        gear_ratio: positive(&at("swing_motor.gear_ratio"), motor.gear_ratio)?,
                    }
                }
                (None, Some(cylinder)) => {
                    let actuator = Actuator::Cylinder {
                        cylinder: convert_cylinder(cylinder, &at)?,
                        linkage: convert_linkage(a, &at)?,
                    };
                    check_cylinder_stops(&actuator, joint, &at)?;
                    actuator
                }
                _ => {
                    return fail(
                        at("cylinder"),
                        "give exactly one of `swing_motor` and `cylinder`",
                    );
                }
            };
            actuators.push(actuator);
        }
        Ok(actuators)
    }
}

/// How far beyond each stop the linkage must stay clear of dead centres, degrees: the stop's
/// compliance and a hard push cannot carry the joint there.
pub(super) const STOP_CLEARANCE_DEG: f64 = 2.0;
/// How close to its joint limit a cylinder's stroke end must stop the joint, degrees.
pub(super) const STOP_AT_LIMIT_DEG: f64 = 0.1;

/// A cylinder drives its joint over the whole range and is the joint's mechanical stop at
/// both ends: the linkage closes and keeps one sign of dl/dθ (stroke ↔ angle one-to-one)
/// from [`STOP_CLEARANCE_DEG`] before the lower limit to as far past the upper one, so no
/// push into a stop can reach a dead centre; and the stroke ends where the joint's limits
/// are (within [`STOP_AT_LIMIT_DEG`]).
pub(super) fn check_cylinder_stops(
    actuator: &Actuator,
    joint: &Joint,
    at: &dyn Fn(&str) -> String,
) -> Result<(), DescriptionError> {
    let Actuator::Cylinder { cylinder, linkage } = actuator else {
        return Ok(());
    };
    if joint.limit.continuous {
        return fail(at("cylinder"), "a cylinder cannot drive a continuous joint");
    }
    const SAMPLES: usize = 720;
    let (lo, hi) = (joint.limit.min_rad, joint.limit.max_rad);
    let clearance = STOP_CLEARANCE_DEG.to_radians();
    let (from, to) = (lo - clearance, hi + clearance);
    let mut sign = 0.0;
    for k in 0..=SAMPLES {
        let theta = from + (to - from) * k as f64 / SAMPLES as f64;
        let g = linkage.geometry(theta).or_else(|e| {
            fail(
                at("cylinder"),
                format!(
                    "over the joint range {:.1}° to {:.1}° and {STOP_CLEARANCE_DEG}° beyond each stop: {e}",
                    lo.to_degrees(),
                    hi.to_degrees()
                ),
            )
        })?;
        let s = g.dl_dtheta_m_per_rad.signum();
        if sign != 0.0 && s != sign {
            return fail(
                at("cylinder"),
                format!(
                    "dl/dθ changes sign at {:.1}° (a dead centre within {STOP_CLEARANCE_DEG}° of the range {:.1}° to {:.1}°): stroke and angle are not one-to-one",
                    theta.to_degrees(),
                    lo.to_degrees(),
                    hi.to_degrees()
                ),
            );
        }
        sign = s;
    }
    let ends = [(lo, "min_deg"), (hi, "max_deg")].map(|(theta, name)| {
        linkage
            .geometry(theta)
            .map(|g| (theta, name, g))
            .map_err(|e| DescriptionError {
                field: at("cylinder"),
                reason: e.to_string(),
            })
    });
    let [low, high] = ends;
    let (low, high) = (low?, high?);
    let (short, long) = if low.2.length_m < high.2.length_m {
        (low, high)
    } else {
        (high, low)
    };
    for ((theta, name, g), end_m, field) in [
        (short, cylinder.min_length_m, "cylinder.min_length_mm"),
        (long, cylinder.max_length_m, "cylinder.max_length_mm"),
    ] {
        let off_deg = ((end_m - g.length_m) / g.dl_dtheta_m_per_rad).to_degrees();
        if off_deg.abs() > STOP_AT_LIMIT_DEG {
            return fail(
                at(field),
                format!(
                    "the cylinder is the joint's stop: at its limit {name} = {:.1}° the linkage needs {:.1} mm, the stroke ends at {:.1} mm ({:.1}° {} the limit)",
                    theta.to_degrees(),
                    g.length_m / MM,
                    end_m / MM,
                    off_deg.abs(),
                    if (off_deg > 0.0) == (theta == hi) {
                        "beyond"
                    } else {
                        "short of"
                    }
                ),
            );
        }
    }
    Ok(())
}

pub(super) fn convert_cylinder(
    c: &CylinderFile,
    at: &dyn Fn(&str) -> String,
) -> Result<Cylinder, DescriptionError> {
    let (head_area_m2, rod_area_m2) = match (
        c.head_area_in2,
        c.rod_area_in2,
        c.head_diameter_mm,
        c.rod_diameter_mm,
    ) {
        (Some(head), Some(rod), None, None) => {
            let head = positive(&at("cylinder.head_area_in2"), head)?;
            let rod = positive(&at("cylinder.rod_area_in2"), rod)?;
            if rod >= head {
                return fail(
                    at("cylinder.rod_area_in2"),
                    format!(
                        "the rod-side annulus ({rod} in²) must be smaller than the head area ({head} in²)"
                    ),
                );
            }
            (head * IN2_TO_M2, rod * IN2_TO_M2)
        }
        (None, None, Some(bore), Some(rod)) => {
            let bore = positive(&at("cylinder.head_diameter_mm"), bore)? * MM;
            let rod = positive(&at("cylinder.rod_diameter_mm"), rod)? * MM;
            if rod >= bore {
                return fail(
                    at("cylinder.rod_diameter_mm"),
                    "the rod must be thinner than the bore",
                );
            }
            (PI / 4.0 * bore * bore, PI / 4.0 * (bore * bore - rod * rod))
        }
        _ => {
            return fail(
                at("cylinder"),
                "give either head_area_in2 and rod_area_in2 (table 6.3) or head_diameter_mm and rod_diameter_mm (table 6.4)",
            );
        }
    };
    if c.count == 0 {
        return fail(at("cylinder.count"), "must be at least 1");
    }
    let per_cylinder = if c.areas_are_total {
        1.0 / f64::from(c.count)
    } else {
        1.0
    };
    let min_length_m = positive(&at("cylinder.min_length_mm"), c.min_length_mm)? * MM;
    let max_length_m = positive(&at("cylinder.max_length_mm"), c.max_length_mm)? * MM;
    if max_length_m <= min_length_m {
        return fail(at("cylinder.max_length_mm"), "must exceed min_length_mm");
    }
    let stroke_m = max_length_m - min_length_m;
    if stroke_m >= min_length_m {
        return fail(
            at("cylinder.max_length_mm"),
            format!(
                "a stroke of {:.1} mm does not fit a cylinder {:.1} mm long retracted (barrel, piston and gland need length of their own)",
                stroke_m / MM,
                min_length_m / MM
            ),
        );
    }
    let cushion_m = positive(&at("cylinder.cushion_mm"), c.cushion_mm)? * MM;
    if cushion_m > stroke_m / 4.0 {
        return fail(
            at("cylinder.cushion_mm"),
            format!(
                "a cushion of {:.1} mm at each end is more than a quarter of the {:.1} mm stroke",
                cushion_m / MM,
                stroke_m / MM
            ),
        );
    }
    Ok(Cylinder {
        head_area_m2: head_area_m2 * per_cylinder,
        rod_area_m2: rod_area_m2 * per_cylinder,
        count: c.count,
        min_length_m,
        max_length_m,
        cushion_m,
    })
}

pub(super) fn convert_linkage(
    a: &ActuatorFile,
    at: &dyn Fn(&str) -> String,
) -> Result<Linkage, DescriptionError> {
    match (&a.two_bar, &a.four_bar) {
        (Some(t), None) => {
            if t.beta_direction != 1 && t.beta_direction != -1 {
                return fail(
                    at("two_bar.beta_direction"),
                    format!("must be 1 or -1, got {}", t.beta_direction),
                );
            }
            Ok(Linkage::TwoBar(TwoBar {
                a_m: positive(&at("two_bar.a_mm"), t.a_mm)? * MM,
                b_m: positive(&at("two_bar.b_mm"), t.b_mm)? * MM,
                beta_at_zero_rad: finite(&at("two_bar.beta_at_zero_deg"), t.beta_at_zero_deg)?
                    .to_radians(),
                beta_direction: f64::from(t.beta_direction),
            }))
        }
        (None, Some(f)) => {
            if f.assembly != 1 && f.assembly != -1 {
                return fail(
                    at("four_bar.assembly"),
                    format!("must be 1 or -1, got {}", f.assembly),
                );
            }
            Ok(Linkage::FourBar(FourBar {
                r_m: [
                    positive(&at("four_bar.r1_mm"), f.r1_mm)? * MM,
                    positive(&at("four_bar.r2_mm"), f.r2_mm)? * MM,
                    positive(&at("four_bar.r3_mm"), f.r3_mm)? * MM,
                    positive(&at("four_bar.r4_mm"), f.r4_mm)? * MM,
                ],
                gamma_rad: finite(&at("four_bar.gamma_rad"), f.gamma_rad)?,
                alpha_rad: finite(&at("four_bar.alpha_rad"), f.alpha_rad)?,
                l_m: positive(&at("four_bar.L_mm"), f.l_mm)? * MM,
                crank_angle_at_zero_rad: finite(
                    &at("four_bar.crank_angle_at_zero_deg"),
                    f.crank_angle_at_zero_deg,
                )?
                .to_radians(),
                assembly: f64::from(f.assembly),
            }))
        }
        _ => fail(
            at("two_bar"),
            "a cylinder needs exactly one of `two_bar` and `four_bar`",
        ),
    }
}
