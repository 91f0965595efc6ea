//! A session's parameters as `foxglove.websocket.v1` serves them: each joystick axis's gains,
//! `joystick.{axis}.{kp_max|kp_nom|kp_min|kd|deadband}` (axis x, y, z, rx, ry, rz; N/m, N·s/m
//! and m on translation axes, N·m/rad, N·m·s/rad and rad on rotation axes), settable, and
//! the read-only `joystick.{axis}.certificate_margin` (the smaller margin of (4.14), alone and
//! with the hand) and `joystick.{axis}.largest_certified_kp_max`. `joystick.profile` names
//! the machine file's gain profile in use (`custom` once an axis is tuned by hand) and sets
//! all six axes from one (`joystick.profiles` lists them). A setting that breaks the
//! certificate `B² − 4·M·K_max > 0` is refused with the numbers unless the same request sets
//! `joystick.force_uncertified` to true: then it goes to the loop forced, the event log keeps
//! it and the session shows itself uncertified (negative headroom). Every gain must make
//! physical sense first, forced or not: finite and ≥ 0, `kp_min ≤ kp_nom ≤ kp_max`, a
//! deadband within twice the flotor's travel (beyond its travel the axis is off already),
//! and a stiffness and damping within what the machine file says the joystick renders
//! (`[joystick] max_kp_…`, `max_kd_…`).

use crate::stream::foxglove::ParameterSetting;
use control_core::analysis::HandModel;
use control_core::controller::certify_gains;
use control_core::machine::{AxisGains, JOYSTICK_AXES, Joystick};
use serde_json::{Value, json};
use tokio::sync::watch;

/// The settable fields of an axis.
const FIELDS: [&str; 5] = ["kp_max", "kp_nom", "kp_min", "kd", "deadband"];
/// The read-only ones.
const DERIVED: [&str; 2] = ["certificate_margin", "largest_certified_kp_max"];
/// The gain profile in use, settable by name.
const PROFILE: &str = "joystick.profile";
/// The profiles there are (read-only).
const PROFILES: &str = "joystick.profiles";
/// Set to true beside uncertified gains to apply them knowingly (not kept).
const FORCE: &str = "joystick.force_uncertified";
/// What `joystick.profile` reads once an axis is tuned by hand.
const CUSTOM: &str = "custom";

/// A session's gains and the profile they came from (`None`: tuned by hand).
#[derive(Clone, Debug, PartialEq)]
pub struct Gains {
    /// Per axis, in [`JOYSTICK_AXES`] order.
    pub axes: [AxisGains; 6],
    /// The machine file's profile they are, if they are one.
    pub profile: Option<String>,
}

/// What a request to set parameters came to.
#[derive(Debug, Default)]
pub struct Settled {
    /// Each axis whose gains changed, with its new gains.
    pub accepted: Vec<(usize, AxisGains)>,
    /// The accepted gains break (4.14) and were forced.
    pub forced: bool,
    /// What was refused, each with the reason.
    pub refused: Vec<String>,
}

/// A session's gains, shared by its connections.
pub struct Parameters {
    joystick: Joystick,
    hand: HandModel,
    gains: watch::Sender<Gains>,
}

fn field(g: &AxisGains, name: &str) -> Option<f64> {
    Some(match name {
        "kp_max" => g.kp_max,
        "kp_nom" => g.kp_nom,
        "kp_min" => g.kp_min,
        "kd" => g.kd,
        "deadband" => g.deadband,
        _ => return None,
    })
}

fn set_field(g: &mut AxisGains, name: &str, value: f64) {
    match name {
        "kp_max" => g.kp_max = value,
        "kp_nom" => g.kp_nom = value,
        "kp_min" => g.kp_min = value,
        "kd" => g.kd = value,
        "deadband" => g.deadband = value,
        _ => {}
    }
}

/// `joystick.{axis}.{field}` → (axis index, field).
fn parse_name(name: &str) -> Option<(usize, &str)> {
    let rest = name.strip_prefix("joystick.")?;
    let (axis, field) = rest.split_once('.')?;
    let a = JOYSTICK_AXES.iter().position(|n| *n == axis)?;
    (FIELDS.contains(&field) || DERIVED.contains(&field)).then_some((a, field))
}

impl Parameters {
    /// The machine's joystick with the gains of its `profile`; `hand` as the controller's.
    /// `None` when the machine has no such profile.
    pub fn new(joystick: Joystick, hand: HandModel, profile: &str) -> Option<Self> {
        let axes = joystick.profile(profile)?;
        let (gains, _) = watch::channel(Gains {
            axes,
            profile: Some(profile.to_owned()),
        });
        Some(Self {
            joystick,
            hand,
            gains,
        })
    }

    /// Why axis `a`'s gains `g` make no physical sense, with the numbers; `None` when they do.
    fn implausible(&self, a: usize, g: &AxisGains) -> Option<String> {
        let axis = JOYSTICK_AXES[a];
        let values = [g.kp_max, g.kp_nom, g.kp_min, g.kd, g.deadband];
        if values.iter().any(|v| !v.is_finite() || *v < 0.0) {
            return Some(format!(
                "joystick.{axis}: every gain must be finite and ≥ 0"
            ));
        }
        if !(g.kp_min <= g.kp_nom && g.kp_nom <= g.kp_max) {
            return Some(format!(
                "joystick.{axis}: expected kp_min ≤ kp_nom ≤ kp_max, got {} ≤ {} ≤ {}",
                g.kp_min, g.kp_nom, g.kp_max
            ));
        }
        let j = &self.joystick;
        let (travel, unit, kp_unit, kd_unit) = if a < 3 {
            (j.translation_range_m, "m", "N/m", "N·s/m")
        } else {
            (j.rotation_range_rad, "rad", "N·m/rad", "N·m·s/rad")
        };
        if g.deadband > 2.0 * travel {
            return Some(format!(
                "joystick.{axis}: deadband {} {unit} is beyond twice the flotor's travel of ±{travel} {unit}",
                g.deadband
            ));
        }
        let [max_kp, max_kd] = j.max_gains[usize::from(a >= 3)];
        if g.kp_max > max_kp || g.kd > max_kd {
            return Some(format!(
                "joystick.{axis}: kp_max {} {kp_unit} and kd {} {kd_unit}: the joystick renders at most {max_kp} {kp_unit} and {max_kd} {kd_unit} (its machine file's max_kp, max_kd)",
                g.kp_max, g.kd
            ));
        }
        None
    }

    /// Follows changes.
    pub fn subscribe(&self) -> watch::Receiver<Gains> {
        self.gains.subscribe()
    }

    /// The current gains.
    pub fn current(&self) -> Gains {
        self.gains.borrow().clone()
    }

    /// Every axis of `gains` certified under (4.14), alone and with the hand; else the reason
    /// for the first that is not.
    pub fn certify(&self, gains: &[AxisGains; 6]) -> Result<(), String> {
        gains
            .iter()
            .enumerate()
            .try_for_each(|(a, g)| self.uncertified(a, g).map_or(Ok(()), Err))
    }

    /// Why axis `a` with gains `g` breaks (4.14), with the numbers; `None` when it does not.
    fn uncertified(&self, a: usize, g: &AxisGains) -> Option<String> {
        let c = certify_gains(&self.joystick, &self.hand, a, g);
        (!c.certified).then(|| {
            format!(
                "joystick.{}: kp_max {} with kd {} breaks the stability certificate B² − 4·M·K_max > 0 (4.14): margin {:.4} alone, {:.4} with the hand; the largest certified kp_max for this kd is {:.4}",
                JOYSTICK_AXES[a],
                g.kp_max,
                g.kd,
                c.margin,
                c.margin_with_hand,
                c.largest_certified_k_max
            )
        })
    }

    /// The stability headroom of the stiffness feedback, the smallest over the axes of
    /// `1 − K_max / K_max,certified` ((4.14), with the hand): 0.25 means K_max could rise by a
    /// third before the certificate breaks; negative means it is broken.
    pub fn stability_margin(&self) -> f64 {
        let gains = self.gains.borrow().axes;
        (0..JOYSTICK_AXES.len())
            .map(|a| {
                let c = certify_gains(&self.joystick, &self.hand, a, &gains[a]);
                1.0 - gains[a].kp_max / c.largest_certified_k_max
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// Every parameter name.
    pub fn names() -> Vec<String> {
        [PROFILE, PROFILES, FORCE]
            .into_iter()
            .map(String::from)
            .chain(JOYSTICK_AXES.iter().flat_map(|a| {
                FIELDS
                    .iter()
                    .chain(DERIVED.iter())
                    .map(move |f| format!("joystick.{a}.{f}"))
            }))
            .collect()
    }

    /// The values of `names` (empty: all); unknown names are left out.
    pub fn values(&self, names: &[String]) -> Vec<(String, Value)> {
        let current = self.current();
        let gains = current.axes;
        let all = Self::names();
        let wanted: Vec<&String> = if names.is_empty() {
            all.iter().collect()
        } else {
            names.iter().collect()
        };
        wanted
            .into_iter()
            .filter_map(|name| {
                match name.as_str() {
                    PROFILE => {
                        let profile = current.profile.as_deref().unwrap_or(CUSTOM);
                        return Some((name.clone(), json!(profile)));
                    }
                    PROFILES => {
                        return Some((name.clone(), json!(self.joystick.profile_names())));
                    }
                    FORCE => return Some((name.clone(), json!(false))),
                    _ => {}
                }
                let (a, f) = parse_name(name)?;
                let g = &gains[a];
                let value = match f {
                    "certificate_margin" => {
                        let c = certify_gains(&self.joystick, &self.hand, a, g);
                        c.margin.min(c.margin_with_hand)
                    }
                    "largest_certified_kp_max" => {
                        certify_gains(&self.joystick, &self.hand, a, g).largest_certified_k_max
                    }
                    _ => field(g, f)?,
                };
                Some((name.clone(), json!(value)))
            })
            .collect()
    }

    /// Checks `settings` axis by axis: a profile named by `joystick.profile` gives all six
    /// axes, the fields given change them further; an axis whose new gains are consistent and
    /// certified — or forced by `joystick.force_uncertified` — is returned with them (and
    /// becomes the current value); the others are refused, each with the reason.
    pub fn set(&self, settings: &[ParameterSetting]) -> Settled {
        let mut out = Settled::default();
        let current = self.current();
        let mut proposed: [Option<AxisGains>; 6] = [None; 6];
        let mut force = false;
        let mut profile = None;
        for s in settings
            .iter()
            .filter(|s| s.name == FORCE || s.name == PROFILE)
        {
            if s.name == FORCE {
                match s.value.as_ref().and_then(Value::as_bool) {
                    Some(f) => force = f,
                    None => out.refused.push(format!("{FORCE}: expected true or false")),
                }
                continue;
            }
            let name = s.value.as_ref().and_then(Value::as_str).unwrap_or_default();
            match self.joystick.profile(name) {
                Some(axes) => {
                    proposed = axes.map(Some);
                    profile = Some(name.to_owned());
                }
                None => out.refused.push(format!(
                    "{PROFILE}: {name:?} is not a profile of this machine ({})",
                    self.joystick.profile_names().join(", ")
                )),
            }
        }
        for s in settings
            .iter()
            .filter(|s| s.name != FORCE && s.name != PROFILE)
        {
            let Some((a, f)) = parse_name(&s.name) else {
                let why = if s.name == PROFILES {
                    "read-only"
                } else {
                    "no such parameter"
                };
                out.refused.push(format!("{}: {why}", s.name));
                continue;
            };
            if DERIVED.contains(&f) {
                out.refused.push(format!("{}: read-only", s.name));
                continue;
            }
            let Some(value) = s.value.as_ref().and_then(Value::as_f64) else {
                out.refused.push(format!("{}: expected a number", s.name));
                continue;
            };
            set_field(proposed[a].get_or_insert(current.axes[a]), f, value);
            profile = None;
        }
        for (a, g) in proposed.iter().enumerate() {
            let Some(g) = g else { continue };
            if let Some(why) = self.implausible(a, g) {
                out.refused.push(why);
                continue;
            }
            if let Some(why) = self.uncertified(a, g) {
                if !force {
                    out.refused
                        .push(format!("{why} (set {FORCE} to apply it knowingly)"));
                    continue;
                }
                out.forced = true;
            }
            out.accepted.push((a, *g));
        }
        if profile.is_some() && !out.refused.is_empty() {
            // A profile is all six axes or nothing.
            out.accepted.clear();
            out.forced = false;
        }
        if !out.accepted.is_empty() {
            self.gains.send_modify(|gains| {
                for (a, g) in &out.accepted {
                    gains.axes[*a] = *g;
                }
                // Tuned by hand, the gains stay their profile only while they equal it.
                let kept = gains
                    .profile
                    .take()
                    .filter(|p| self.joystick.profile(p) == Some(gains.axes));
                gains.profile = profile.or(kept);
            });
        }
        out
    }
}
