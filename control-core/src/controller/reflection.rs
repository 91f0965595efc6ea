//! Force reflection per joystick axis (thesis chapters 3–4, 6): what the operator feels.
//!
//! Each mode turns the endpoint force f_e of the axis's task coordinate (saturated, tables
//! 6.8 / 6.10) into the axis's restoring law; the detent (fig 6.51, table 6.11) shapes the
//! spring where the machine has one.

use crate::estimation::{Rls, RlsConfig};
use crate::machine::{AxisGains, DetentAxis};
use crate::master::{AxisLaw, Detent};
use nalgebra::{SMatrix, SVector};

/// How an axis reflects the contact force (in files and requests by the names of
/// [`ReflectionMode::ALL`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReflectionMode {
    /// Nominal centring only.
    None,
    /// Stiffness feedback (4.1): `K_m = clamp(K_nom + f_e·K_r·sgn(x_h), K_min, K_max)`.
    Stiffness,
    /// Direct force feedback: `offset = −K_f·f_e`.
    #[serde(rename = "direct")]
    DirectForce,
    /// Coordinating force (position error, 3.52): `offset = −K_f·K_c·(target − actual)`.
    Coordinating,
    /// The thesis's transparent rate control (3.59): the coordinating force on the rate and
    /// position error (`C_m = B_c + K_c/s` with C4 = −C_m) plus the force feed-forward
    /// `C2 = K_v·s`: `offset = −K_f·(B_c·(ṫ_cmd − ṫ) + K_c·(t_cmd − t) + K_v·ḟ_e)`.
    TransparentRate,
    /// Transparency by impedance identification (3.73–3.76): RLS with forgetting on
    /// `f_e = M_e·ẍ_e + B_e·ẋ_e + K_e·x_e` from the moment of contact, reflected as
    /// `offset = −K_f·s·(M̂_e·ẍ_h·s + B̂_e·ẋ_h·s + K̂_e·x_h·s)` with s the task displacement per
    /// handle displacement.
    #[serde(rename = "impedance")]
    ImpedanceIdentification,
}

impl ReflectionMode {
    /// Every mode with its name.
    pub const ALL: [(&'static str, ReflectionMode); 6] = [
        ("none", Self::None),
        ("stiffness", Self::Stiffness),
        ("direct", Self::DirectForce),
        ("coordinating", Self::Coordinating),
        ("transparent-rate", Self::TransparentRate),
        ("impedance", Self::ImpedanceIdentification),
    ];

    /// Every name, as files and requests spell them.
    pub fn names() -> impl Iterator<Item = &'static str> {
        Self::ALL.iter().map(|(n, _)| *n)
    }

    /// By name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.iter().find(|(n, _)| *n == name).map(|(_, m)| *m)
    }

    /// The name.
    pub fn name(self) -> &'static str {
        Self::ALL
            .iter()
            .find(|(_, m)| *m == self)
            .map_or("none", |(n, _)| n)
    }
}

/// Reflection gains of one axis (not in the thesis's tables; assumed, see
/// [`ReflectionGains::for_axis`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReflectionGains {
    /// K_r: stiffness change per unit contact force, (N/m)/N or (N·m/rad)/(N·m).
    pub k_r: f64,
    /// K_f: hand force per tool force (N/N or N·m/N·m).
    pub k_f: f64,
    /// K_c: coordinating stiffness on the task error, N per task unit (m or rad).
    pub k_c: f64,
    /// B_c: coordinating damping on the task-rate error, N per task unit/s.
    pub b_c: f64,
    /// K_v: the rate gain of (3.14), `ṫ = x_h/K_v` — handle displacement per task rate, s·(handle
    /// unit/task unit).
    pub k_v: f64,
    /// s: task displacement per handle displacement (position mode), task unit/handle unit.
    pub position_scale: f64,
}

impl ReflectionGains {
    /// Defaults from the axis's gains, saturation and rate: K_r takes K_nom to K_max at the
    /// saturation force; K_f maps the saturation force to the force of the axis's spring at
    /// full deflection at K_nom; K_c reaches the saturation force at a task error of one
    /// position span (the full-scale rate times 1 s), B_c = 0.2 s·K_c; K_v = range/full-scale
    /// rate; s = full-scale rate·1 s/range.
    pub fn for_axis(gains: &AxisGains, saturation: f64, range: f64, full_scale_rate: f64) -> Self {
        let rate = full_scale_rate.abs().max(f64::MIN_POSITIVE);
        let k_c = saturation / rate;
        Self {
            k_r: (gains.kp_max - gains.kp_nom) / saturation,
            k_f: gains.kp_nom * range / saturation,
            k_c,
            b_c: 0.2 * k_c,
            k_v: range / rate,
            position_scale: rate / range,
        }
    }

    /// These gains with K_f set to `k_f` where it is given and finite.
    pub fn with_force_gain(self, k_f: Option<f64>) -> Self {
        match k_f {
            Some(k_f) if k_f.is_finite() => Self { k_f, ..self },
            _ => self,
        }
    }
}

/// What the reflection of one axis needs each tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AxisSignals {
    /// f_e of the axis's task coordinate (saturated), N or N·m.
    pub force: f64,
    /// Handle displacement and velocity.
    pub handle: (f64, f64),
    /// Commanded task coordinate and rate.
    pub commanded: (f64, f64),
    /// Actual task coordinate (from the measured joints) and rate.
    pub actual: (f64, f64),
}

/// Contact threshold of the impedance identification, as a share of the saturation force.
const CONTACT_SHARE: f64 = 0.02;

/// The reflection state of one axis.
#[derive(Clone, Debug)]
pub struct AxisReflection {
    /// The mode.
    pub mode: ReflectionMode,
    /// Its gains.
    pub gains: ReflectionGains,
    previous_force: Option<f64>,
    identifier: Option<Rls<1, 3>>,
    contact_origin: Option<f64>,
    actual_rates: (f64, f64),
    handle_accel: (f64, f64),
    saturation: f64,
}

impl AxisReflection {
    /// A reflection in `mode` with `gains`; `saturation` (N or N·m) scales the contact test.
    pub fn new(mode: ReflectionMode, gains: ReflectionGains, saturation: f64) -> Self {
        let config = RlsConfig {
            forgetting_factor: 0.995,
            batch_samples: 10,
            outlier_threshold: 1e9,
            max_variance: 1e16,
            track_noise: false,
            ..RlsConfig::default()
        };
        let identifier = Rls::new(config, None).ok();
        Self {
            mode,
            gains,
            previous_force: None,
            identifier,
            contact_origin: None,
            actual_rates: (0.0, 0.0),
            handle_accel: (0.0, 0.0),
            saturation,
        }
    }

    /// Switches the mode, clearing its memory.
    pub fn set_mode(&mut self, mode: ReflectionMode) {
        *self = Self::new(mode, self.gains, self.saturation);
    }

    /// The force saturation of the axis's coordinate, N or N·m.
    pub fn saturation(&self) -> f64 {
        self.saturation
    }

    /// The identified `[M_e, B_e, K_e]` (impedance mode), once identified.
    pub fn identified_impedance(&self) -> Option<[f64; 3]> {
        let rls = self.identifier.as_ref()?;
        rls.is_initialised().then(|| {
            let e = rls.estimate();
            [e[0], e[1], e[2]]
        })
    }

    /// The axis's law for this tick.
    pub fn law(
        &mut self,
        gains: &AxisGains,
        detent: Option<&DetentAxis>,
        signals: &AxisSignals,
        dt_s: f64,
    ) -> AxisLaw {
        let x_h = signals.handle.0;
        let mut law = AxisLaw {
            stiffness: detent.map_or(gains.kp_nom, |d| d.kp),
            damping: gains.kd,
            offset: 0.0,
            detent: detent.map(|d| Detent {
                deadband: gains.deadband,
                force_drop: d.force_drop,
                outer_stiffness: d.kp1,
            }),
        };
        let g = self.gains;
        let f_e = signals.force;
        let force_rate = self.previous_force.map_or(0.0, |p| (f_e - p) / dt_s);
        self.previous_force = Some(f_e);
        match self.mode {
            ReflectionMode::None => {}
            ReflectionMode::Stiffness => {
                let k_m =
                    (gains.kp_nom + f_e * g.k_r * x_h.signum()).clamp(gains.kp_min, gains.kp_max);
                let scale = k_m / gains.kp_nom;
                law.stiffness = k_m;
                if let Some(d) = law.detent.as_mut() {
                    d.outer_stiffness *= scale;
                }
            }
            ReflectionMode::DirectForce => law.offset = -g.k_f * f_e,
            ReflectionMode::Coordinating => {
                law.offset = -g.k_f * g.k_c * (signals.commanded.0 - signals.actual.0);
            }
            ReflectionMode::TransparentRate => {
                let coordinating = g.b_c * (signals.commanded.1 - signals.actual.1)
                    + g.k_c * (signals.commanded.0 - signals.actual.0);
                law.offset = -g.k_f * (coordinating + g.k_v * force_rate);
            }
            ReflectionMode::ImpedanceIdentification => {
                law.offset = self.identify_and_reflect(signals, dt_s);
            }
        }
        law
    }

    /// RLS on `f_e = [ẍ_e, ẋ_e, x_e]·[M_e, B_e, K_e]ᵀ` (3.74) from the moment of contact
    /// (reset and forgetting for a changing environment), then `−K_f·Ẑ_e` on the scaled
    /// handle motion (3.75).
    fn identify_and_reflect(&mut self, s: &AxisSignals, dt_s: f64) -> f64 {
        let (x, v) = s.actual;
        let filter = (dt_s / 0.02).min(1.0);
        let accel = (v - self.actual_rates.0) / dt_s;
        self.actual_rates = (
            v,
            self.actual_rates.1 + filter * (accel - self.actual_rates.1),
        );
        let handle_accel = (s.handle.1 - self.handle_accel.0) / dt_s;
        self.handle_accel = (
            s.handle.1,
            self.handle_accel.1 + filter * (handle_accel - self.handle_accel.1),
        );
        let in_contact = s.force.abs() > CONTACT_SHARE * self.saturation;
        match (in_contact, self.contact_origin) {
            (true, None) => {
                self.contact_origin = Some(x);
                if let Some(rls) = self.identifier.as_mut() {
                    rls.reset_covariance(&SVector::repeat(1e12));
                }
            }
            (false, Some(_)) => self.contact_origin = None,
            _ => {}
        }
        if let (Some(origin), Some(rls)) = (self.contact_origin, self.identifier.as_mut()) {
            let y = SMatrix::<f64, 1, 3>::new(self.actual_rates.1, v, x - origin);
            // A batch without excitation just restarts; the reflection stays off meanwhile.
            let _ = rls.update(&y, &SVector::<f64, 1>::new(s.force));
        }
        let Some([m, b, k]) = self.identified_impedance() else {
            return 0.0;
        };
        if self.contact_origin.is_none() {
            return 0.0;
        }
        let scale = self.gains.position_scale;
        -self.gains.k_f * scale * (m * self.handle_accel.1 + b * s.handle.1 + k * s.handle.0)
    }
}
