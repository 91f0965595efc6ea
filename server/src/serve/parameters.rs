//! A session's parameters as `foxglove.websocket.v1` serves them: each joystick axis's gains,
//! `joystick.{axis}.{kp_max|kp_nom|kp_min|kd|deadband}` (axis x, y, z, rx, ry, rz; N/m, N·s/m
//! and m on translation axes, N·m/rad, N·m·s/rad and rad on rotation axes), settable, and
//! the read-only `joystick.{axis}.certificate_margin` (the smaller margin of (4.14), alone and
//! with the hand) and `joystick.{axis}.largest_certified_kp_max`. A setting that breaks the
//! certificate `B² − 4·M·K_max > 0` is refused with the numbers; the others go to the loop.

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

/// A session's gains, shared by its connections.
pub struct Parameters {
    joystick: Joystick,
    hand: HandModel,
    gains: watch::Sender<[AxisGains; 6]>,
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
    /// The machine's joystick with its described gains; `hand` as the controller's.
    pub fn new(joystick: Joystick, hand: HandModel) -> Self {
        let (gains, _) = watch::channel(joystick.gains);
        Self {
            joystick,
            hand,
            gains,
        }
    }

    /// Follows changes.
    pub fn subscribe(&self) -> watch::Receiver<[AxisGains; 6]> {
        self.gains.subscribe()
    }

    /// The stability headroom of the stiffness feedback, the smallest over the axes of
    /// `1 − K_max / K_max,certified` ((4.14), with the hand): 0.25 means K_max could rise by a
    /// third before the certificate breaks; negative means it is broken.
    pub fn stability_margin(&self) -> f64 {
        let gains = *self.gains.borrow();
        (0..JOYSTICK_AXES.len())
            .map(|a| {
                let c = certify_gains(&self.joystick, &self.hand, a, &gains[a]);
                1.0 - gains[a].kp_max / c.largest_certified_k_max
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// Every parameter name.
    pub fn names() -> Vec<String> {
        JOYSTICK_AXES
            .iter()
            .flat_map(|a| {
                FIELDS
                    .iter()
                    .chain(DERIVED.iter())
                    .map(move |f| format!("joystick.{a}.{f}"))
            })
            .collect()
    }

    /// The values of `names` (empty: all); unknown names are left out.
    pub fn values(&self, names: &[String]) -> Vec<(String, Value)> {
        let gains = *self.gains.borrow();
        let all = Self::names();
        let wanted: Vec<&String> = if names.is_empty() {
            all.iter().collect()
        } else {
            names.iter().collect()
        };
        wanted
            .into_iter()
            .filter_map(|name| {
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

    /// Checks `settings` axis by axis: an axis whose new gains are consistent and certified
    /// is returned with them (and becomes the current value); the others are refused, each
    /// with the reason.
    pub fn set(&self, settings: &[ParameterSetting]) -> (Vec<(usize, AxisGains)>, Vec<String>) {
        let mut refused = Vec::new();
        let current = *self.gains.borrow();
        let mut proposed: [Option<AxisGains>; 6] = [None; 6];
        for s in settings {
            let Some((a, f)) = parse_name(&s.name) else {
                refused.push(format!("{}: no such parameter", s.name));
                continue;
            };
            if DERIVED.contains(&f) {
                refused.push(format!("{}: read-only", s.name));
                continue;
            }
            let Some(value) = s.value.as_ref().and_then(Value::as_f64) else {
                refused.push(format!("{}: expected a number", s.name));
                continue;
            };
            set_field(proposed[a].get_or_insert(current[a]), f, value);
        }
        let mut accepted = Vec::new();
        for (a, g) in proposed.iter().enumerate() {
            let Some(g) = g else { continue };
            let axis = JOYSTICK_AXES[a];
            let values = [g.kp_max, g.kp_nom, g.kp_min, g.kd, g.deadband];
            if values.iter().any(|v| !v.is_finite() || *v < 0.0) {
                refused.push(format!(
                    "joystick.{axis}: every gain must be finite and ≥ 0"
                ));
                continue;
            }
            if !(g.kp_min <= g.kp_nom && g.kp_nom <= g.kp_max) {
                refused.push(format!(
                    "joystick.{axis}: expected kp_min ≤ kp_nom ≤ kp_max, got {} ≤ {} ≤ {}",
                    g.kp_min, g.kp_nom, g.kp_max
                ));
                continue;
            }
            let c = certify_gains(&self.joystick, &self.hand, a, g);
            if !c.certified {
                refused.push(format!(
                    "joystick.{axis}: kp_max {} with kd {} breaks the stability certificate B² − 4·M·K_max > 0 (4.14): margin {:.4} alone, {:.4} with the hand; the largest certified kp_max for this kd is {:.4}",
                    g.kp_max, g.kd, c.margin, c.margin_with_hand, c.largest_certified_k_max
                ));
                continue;
            }
            accepted.push((a, *g));
        }
        if !accepted.is_empty() {
            self.gains.send_modify(|gains| {
                for (a, g) in &accepted {
                    gains[*a] = *g;
                }
            });
        }
        (accepted, refused)
    }
}
