//! The joystick's part of the machine file: the maglev joystick (table 6.5), its gain
//! profiles (tables 6.7, 6.9) and detents, the force saturation and the axis map.

use super::{
    DescriptionError, HUNDRED_NM, HUNDRED_URAD, KILO, MM, MachineFile, fail, finite, non_negative,
    positive, provenance,
};
use crate::machine::{
    AxisGains, AxisMapping, DEFAULT_GAIN_PROFILE, DetentAxis, GainProfile, JOYSTICK_AXES, Joystick,
    Provenance,
};
use nalgebra::Vector3;
use serde::Deserialize;

/// The maglev joystick's physical data.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JoystickFile {
    /// Where the numbers come from.
    pub source: String,
    /// Which fields are assumed.
    #[serde(default)]
    pub assumed: Vec<String>,
    /// ± translation range, mm.
    pub translation_range_mm: f64,
    /// ± rotation range, degrees.
    pub rotation_range_deg: f64,
    /// Flotor mass, kg.
    pub flotor_mass_kg: f64,
    /// Flotor principal inertias, kg·m².
    pub flotor_inertia_kg_m2: [f64; 3],
    /// The largest stiffness the joystick renders on a translation axis, N/mm (left out: no
    /// bound but finite).
    #[serde(default)]
    pub max_kp_n_per_mm: Option<f64>,
    /// The largest damping on a translation axis, N·s/mm.
    #[serde(default)]
    pub max_kd_n_s_per_mm: Option<f64>,
    /// The largest stiffness on a rotation axis, 100 N·m/rad.
    #[serde(default)]
    pub max_kp_100nm_per_rad: Option<f64>,
    /// The largest damping on a rotation axis, 100 N·m/(rad/s).
    #[serde(default)]
    pub max_kd_100nm_s_per_rad: Option<f64>,
}

/// A translation row of tables 6.7 / 6.9.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TranslationGainsFile {
    /// Kp max, N/mm.
    pub kp_max_n_per_mm: f64,
    /// Kp nom, N/mm.
    pub kp_nom_n_per_mm: f64,
    /// Kp min, N/mm.
    pub kp_min_n_per_mm: f64,
    /// Kd, N/(mm/s).
    pub kd_n_s_per_mm: f64,
    /// Deadband, mm.
    pub deadband_mm: f64,
}

/// A rotation row of tables 6.7 / 6.9.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RotationGainsFile {
    /// Kp max, 100 N·m/rad.
    pub kp_max_100nm_per_rad: f64,
    /// Kp nom, 100 N·m/rad.
    pub kp_nom_100nm_per_rad: f64,
    /// Kp min, 100 N·m/rad.
    pub kp_min_100nm_per_rad: f64,
    /// Kd, 100 N·m/(rad/s).
    pub kd_100nm_s_per_rad: f64,
    /// Deadband, 0.0001 rad.
    pub deadband_100urad: f64,
}

/// Tables 6.7 / 6.9.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JoystickGainsFile {
    /// Where the numbers come from.
    pub source: String,
    /// Which fields are assumed.
    #[serde(default)]
    pub assumed: Vec<String>,
    /// X row.
    pub x: TranslationGainsFile,
    /// Y row.
    pub y: TranslationGainsFile,
    /// Z row.
    pub z: TranslationGainsFile,
    /// X rotation row.
    pub rx: RotationGainsFile,
    /// Y rotation row.
    pub ry: RotationGainsFile,
    /// Z rotation row.
    pub rz: RotationGainsFile,
}

/// Tables 6.8 / 6.10 (whose header repeats "X Rotation" three times; the columns are the X,
/// Y and Z rotations in order).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForceSaturationFile {
    /// Where the numbers come from.
    pub source: String,
    /// Which fields are assumed.
    #[serde(default)]
    pub assumed: Vec<String>,
    /// kN.
    pub x_kn: f64,
    /// kN.
    pub y_kn: f64,
    /// kN.
    pub z_kn: f64,
    /// kN·m.
    pub rx_knm: f64,
    /// kN·m.
    pub ry_knm: f64,
    /// kN·m.
    pub rz_knm: f64,
}

/// A translation column of table 6.11.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TranslationDetentFile {
    /// Force drop, N.
    pub force_drop_n: f64,
    /// Kp, N/mm.
    pub kp_n_per_mm: f64,
    /// Kp1, N/mm.
    pub kp1_n_per_mm: f64,
}

/// A rotation column of table 6.11.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RotationDetentFile {
    /// Force drop, N·m.
    pub force_drop_nm: f64,
    /// Kp, 100 N·m/rad.
    pub kp_100nm_per_rad: f64,
    /// Kp1, 100 N·m/rad.
    pub kp1_100nm_per_rad: f64,
}

/// Table 6.11.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetentFile {
    /// Where the numbers come from.
    pub source: String,
    /// Which fields are assumed.
    #[serde(default)]
    pub assumed: Vec<String>,
    /// X column.
    pub x: TranslationDetentFile,
    /// Y column.
    pub y: TranslationDetentFile,
    /// Z column.
    pub z: TranslationDetentFile,
    /// X rotation column.
    pub rx: RotationDetentFile,
    /// Y rotation column.
    pub ry: RotationDetentFile,
    /// Z rotation column.
    pub rz: RotationDetentFile,
}

/// Joystick axes to task coordinates.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisMapFile {
    /// Where the numbers come from.
    pub source: String,
    /// Which fields are assumed.
    #[serde(default)]
    pub assumed: Vec<String>,
    /// One entry per task coordinate.
    pub map: Vec<AxisMapEntryFile>,
}

/// One joystick axis driving one task coordinate.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisMapEntryFile {
    /// `x`, `y`, `z`, `rx`, `ry` or `rz`.
    pub joystick_axis: String,
    /// `r`, `theta`, `z`, `bucket_angle` (excavator), `pitch`, `roll` (feller-buncher).
    pub task: String,
    /// Rate at full deflection for `r` and `z`, m/s (negative inverts).
    pub full_scale_rate_m_per_s: Option<f64>,
    /// Rate at full deflection for the angles, degrees per second (negative inverts).
    pub full_scale_rate_deg_per_s: Option<f64>,
}

impl MachineFile {
    pub(super) fn convert_joystick(
        &self,
        sources: &mut Vec<Provenance>,
    ) -> Result<Joystick, DescriptionError> {
        let j = &self.joystick;
        sources.push(provenance("joystick".into(), &j.source, &j.assumed)?);
        let gains = axis_gains("joystick_gains", &self.joystick_gains, sources)?;
        let profiles = self.gain_profiles(sources)?;
        let detent = self.detent(&gains, sources)?;
        let inertia = j.flotor_inertia_kg_m2;
        for (k, v) in inertia.iter().enumerate() {
            positive(&format!("joystick.flotor_inertia_kg_m2[{k}]"), *v)?;
        }
        let limit = |name: &str, value: Option<f64>, unit: f64| match value {
            None => Ok(f64::INFINITY),
            Some(v) => positive(&format!("joystick.{name}"), v).map(|v| v * unit),
        };
        let max_gains = [
            [
                limit("max_kp_n_per_mm", j.max_kp_n_per_mm, 1.0 / MM)?,
                limit("max_kd_n_s_per_mm", j.max_kd_n_s_per_mm, 1.0 / MM)?,
            ],
            [
                limit("max_kp_100nm_per_rad", j.max_kp_100nm_per_rad, HUNDRED_NM)?,
                limit(
                    "max_kd_100nm_s_per_rad",
                    j.max_kd_100nm_s_per_rad,
                    HUNDRED_NM,
                )?,
            ],
        ];
        for (profile, axes) in std::iter::once(("joystick_gains", &gains))
            .chain(profiles.iter().map(|p| (p.name.as_str(), &p.gains)))
        {
            for (a, g) in axes.iter().enumerate() {
                let [kp, kd] = max_gains[usize::from(a >= 3)];
                if g.kp_max > kp || g.kd > kd {
                    return fail(
                        format!("{profile}.{}", JOYSTICK_AXES[a]),
                        format!(
                            "kp_max {} and kd {} beyond what the joystick renders ({kp}, {kd})",
                            g.kp_max, g.kd
                        ),
                    );
                }
            }
        }
        Ok(Joystick {
            max_gains,
            translation_range_m: positive("joystick.translation_range_mm", j.translation_range_mm)?
                * MM,
            rotation_range_rad: positive("joystick.rotation_range_deg", j.rotation_range_deg)?
                .to_radians(),
            flotor_mass_kg: positive("joystick.flotor_mass_kg", j.flotor_mass_kg)?,
            flotor_inertia_kg_m2: Vector3::from(inertia),
            gains,
            profiles,
            detent,
        })
    }

    /// `[joystick_gain_profiles.NAME]`: the machine file's other gain sets, each named in
    /// lower case and not `default`.
    fn gain_profiles(
        &self,
        sources: &mut Vec<Provenance>,
    ) -> Result<Vec<GainProfile>, DescriptionError> {
        let mut profiles = Vec::new();
        for (name, g) in &self.joystick_gain_profiles {
            let section = format!("joystick_gain_profiles.{name}");
            if name.is_empty()
                || !name
                    .chars()
                    .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-')
            {
                return fail(
                    section,
                    "a profile's name is lower-case letters, digits and `-`",
                );
            }
            if name == DEFAULT_GAIN_PROFILE {
                return fail(
                    section,
                    "`default` is the name of [joystick_gains]; give this profile another",
                );
            }
            profiles.push(GainProfile {
                name: name.clone(),
                source: g.source.clone(),
                gains: axis_gains(&section, g, sources)?,
            });
        }
        Ok(profiles)
    }

    /// `[detent]`: fig 6.51's notch at each axis's deadband edge, in SI; its outer slope
    /// within the inner one and its drop within the force at the edge (`gains`' deadband).
    fn detent(
        &self,
        gains: &[AxisGains; 6],
        sources: &mut Vec<Provenance>,
    ) -> Result<Option<[DetentAxis; 6]>, DescriptionError> {
        Ok(match &self.detent {
            None => None,
            Some(d) => {
                sources.push(provenance("detent".into(), &d.source, &d.assumed)?);
                let t = |name: &str, f: &TranslationDetentFile| {
                    (
                        name.to_owned(),
                        f.force_drop_n,
                        f.kp_n_per_mm * KILO,
                        f.kp1_n_per_mm * KILO,
                    )
                };
                let r = |name: &str, f: &RotationDetentFile| {
                    (
                        name.to_owned(),
                        f.force_drop_nm,
                        f.kp_100nm_per_rad * HUNDRED_NM,
                        f.kp1_100nm_per_rad * HUNDRED_NM,
                    )
                };
                let rows = [
                    t("x", &d.x),
                    t("y", &d.y),
                    t("z", &d.z),
                    r("rx", &d.rx),
                    r("ry", &d.ry),
                    r("rz", &d.rz),
                ];
                let mut out = [DetentAxis {
                    force_drop: 0.0,
                    kp: 0.0,
                    kp1: 0.0,
                }; 6];
                for (k, (axis, drop, kp, kp1)) in rows.into_iter().enumerate() {
                    let at = |field: &str| format!("detent.{axis}.{field}");
                    let (drop_name, kp_name, kp1_name) = if k < 3 {
                        ("force_drop_n", "kp_n_per_mm", "kp1_n_per_mm")
                    } else {
                        ("force_drop_nm", "kp_100nm_per_rad", "kp1_100nm_per_rad")
                    };
                    let drop = non_negative(&at(drop_name), drop)?;
                    let kp = positive(&at(kp_name), kp)?;
                    let kp1 = positive(&at(kp1_name), kp1)?;
                    if kp1 > kp {
                        return fail(
                            at(kp1_name),
                            "the outer slope must not exceed the inner slope kp (fig 6.51)",
                        );
                    }
                    let edge_force = kp * gains[k].deadband;
                    if drop > edge_force {
                        return fail(
                            at(drop_name),
                            format!(
                                "the drop {drop} exceeds the force at the deadband edge, kp·deadband = {edge_force}"
                            ),
                        );
                    }
                    out[k] = DetentAxis {
                        force_drop: drop,
                        kp,
                        kp1,
                    };
                }
                Some(out)
            }
        })
    }

    pub(super) fn convert_saturation(
        &self,
        sources: &mut Vec<Provenance>,
    ) -> Result<[f64; 6], DescriptionError> {
        let s = &self.force_saturation;
        sources.push(provenance(
            "force_saturation".into(),
            &s.source,
            &s.assumed,
        )?);
        Ok([
            positive("force_saturation.x_kn", s.x_kn)? * KILO,
            positive("force_saturation.y_kn", s.y_kn)? * KILO,
            positive("force_saturation.z_kn", s.z_kn)? * KILO,
            positive("force_saturation.rx_knm", s.rx_knm)? * KILO,
            positive("force_saturation.ry_knm", s.ry_knm)? * KILO,
            positive("force_saturation.rz_knm", s.rz_knm)? * KILO,
        ])
    }

    pub(super) fn convert_axis_map(
        &self,
        joystick: &Joystick,
        sources: &mut Vec<Provenance>,
    ) -> Result<Vec<AxisMapping>, DescriptionError> {
        let m = &self.axis_map;
        sources.push(provenance("axis_map".into(), &m.source, &m.assumed)?);
        let coordinates = self.kind.task_coordinates();
        let mut out: Vec<AxisMapping> = Vec::with_capacity(m.map.len());
        for (i, entry) in m.map.iter().enumerate() {
            let at = |field: &str| format!("axis_map.map[{i}].{field}");
            let Some(axis) = JOYSTICK_AXES.iter().position(|a| *a == entry.joystick_axis) else {
                return fail(
                    at("joystick_axis"),
                    format!("{:?} is not one of {JOYSTICK_AXES:?}", entry.joystick_axis),
                );
            };
            let Some(task) = coordinates.iter().copied().find(|c| c.name() == entry.task) else {
                let names: Vec<_> = coordinates.iter().map(|c| c.name()).collect();
                return fail(
                    at("task"),
                    format!(
                        "{:?} is not a task coordinate of a {:?}: {names:?}",
                        entry.task, self.kind
                    ),
                );
            };
            let rate = match (
                task.is_linear(),
                entry.full_scale_rate_m_per_s,
                entry.full_scale_rate_deg_per_s,
            ) {
                (true, Some(rate), None) => finite(&at("full_scale_rate_m_per_s"), rate)?,
                (false, None, Some(rate)) => {
                    finite(&at("full_scale_rate_deg_per_s"), rate)?.to_radians()
                }
                (true, _, _) => {
                    return fail(
                        at("full_scale_rate_m_per_s"),
                        format!(
                            "{} is a length: give only full_scale_rate_m_per_s",
                            task.name()
                        ),
                    );
                }
                (false, _, _) => {
                    return fail(
                        at("full_scale_rate_deg_per_s"),
                        format!(
                            "{} is an angle: give only full_scale_rate_deg_per_s",
                            task.name()
                        ),
                    );
                }
            };
            if rate == 0.0 {
                let unit = if task.is_linear() {
                    "full_scale_rate_m_per_s"
                } else {
                    "full_scale_rate_deg_per_s"
                };
                return fail(at(unit), "must not be zero");
            }
            if out.iter().any(|o| o.joystick_axis == axis) {
                return fail(
                    at("joystick_axis"),
                    format!("axis {:?} is mapped twice", entry.joystick_axis),
                );
            }
            if out.iter().any(|o| o.task == task) {
                return fail(at("task"), format!("{:?} is mapped twice", entry.task));
            }
            let range = if axis < 3 {
                joystick.translation_range_m
            } else {
                joystick.rotation_range_rad
            };
            if joystick.gains[axis].deadband >= range {
                return fail(
                    at("joystick_axis"),
                    format!(
                        "axis {:?} cannot command: its deadband is not smaller than its range",
                        entry.joystick_axis
                    ),
                );
            }
            out.push(AxisMapping {
                joystick_axis: axis,
                task,
                full_scale_rate: rate,
            });
        }
        if let Some(missing) = coordinates
            .iter()
            .find(|c| !out.iter().any(|o| o.task == **c))
        {
            return fail(
                "axis_map.map",
                format!("no joystick axis commands {:?}", missing.name()),
            );
        }
        Ok(out)
    }
}

pub(super) fn gains(
    section: &str,
    names: [&str; 5],
    raw: [f64; 5],
    scale: [f64; 5],
) -> Result<AxisGains, DescriptionError> {
    let mut v = [0.0; 5];
    for k in 0..5 {
        v[k] = non_negative(&format!("{section}.{}", names[k]), raw[k])? * scale[k];
    }
    let [kp_max, kp_nom, kp_min, kd, deadband] = v;
    if kp_min <= 0.0 {
        return fail(
            format!("{section}.{}", names[2]),
            "must be positive: Theorem 4-2 needs K_min > 0",
        );
    }
    if !(kp_min <= kp_nom && kp_nom <= kp_max) {
        return fail(
            format!("{section}.{}", names[1]),
            "needs kp_min ≤ kp_nom ≤ kp_max",
        );
    }
    Ok(AxisGains {
        kp_max,
        kp_nom,
        kp_min,
        kd,
        deadband,
    })
}

/// The six rows of a `[joystick_gains]`-shaped section, its provenance kept.
pub(super) fn axis_gains(
    section: &str,
    g: &JoystickGainsFile,
    sources: &mut Vec<Provenance>,
) -> Result<[AxisGains; 6], DescriptionError> {
    sources.push(provenance(section.to_owned(), &g.source, &g.assumed)?);
    Ok([
        translation_gains(&format!("{section}.x"), &g.x)?,
        translation_gains(&format!("{section}.y"), &g.y)?,
        translation_gains(&format!("{section}.z"), &g.z)?,
        rotation_gains(&format!("{section}.rx"), &g.rx)?,
        rotation_gains(&format!("{section}.ry"), &g.ry)?,
        rotation_gains(&format!("{section}.rz"), &g.rz)?,
    ])
}

pub(super) fn translation_gains(
    section: &str,
    g: &TranslationGainsFile,
) -> Result<AxisGains, DescriptionError> {
    gains(
        section,
        [
            "kp_max_n_per_mm",
            "kp_nom_n_per_mm",
            "kp_min_n_per_mm",
            "kd_n_s_per_mm",
            "deadband_mm",
        ],
        [
            g.kp_max_n_per_mm,
            g.kp_nom_n_per_mm,
            g.kp_min_n_per_mm,
            g.kd_n_s_per_mm,
            g.deadband_mm,
        ],
        [KILO, KILO, KILO, KILO, MM],
    )
}

pub(super) fn rotation_gains(
    section: &str,
    g: &RotationGainsFile,
) -> Result<AxisGains, DescriptionError> {
    gains(
        section,
        [
            "kp_max_100nm_per_rad",
            "kp_nom_100nm_per_rad",
            "kp_min_100nm_per_rad",
            "kd_100nm_s_per_rad",
            "deadband_100urad",
        ],
        [
            g.kp_max_100nm_per_rad,
            g.kp_nom_100nm_per_rad,
            g.kp_min_100nm_per_rad,
            g.kd_100nm_s_per_rad,
            g.deadband_100urad,
        ],
        [HUNDRED_NM, HUNDRED_NM, HUNDRED_NM, HUNDRED_NM, HUNDRED_URAD],
    )
}
