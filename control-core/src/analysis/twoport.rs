//! The general teleoperator two-port after Lawrence (thesis 3.2, fig 3.13), evaluated at
//! complex frequency s. Blocks (3.9): `Z_m = M_m·s + B_mc + K_mc/s`, `C_m = B_m + K_m/s`,
//! likewise the slave; hand `Z_h` and environment `Z_e` as mass–damper–springs; channels
//! C1..C4 per structure.

use nalgebra::Complex;
use std::f64::consts::PI;

type C = Complex<f64>;

/// The parameters of (3.9) by their thesis names, SI. Missing ones take these defaults: a
/// 0.6 kg flotor, a 1 t hydraulic slave, a relaxed hand, a stiff environment.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
#[allow(non_snake_case, reason = "the thesis's symbols")]
pub struct TwoPortParams {
    /// Master mass, kg.
    pub Mm: f64,
    /// Master controller damping, N·s/m.
    pub Bm: f64,
    /// Master controller stiffness, N/m.
    pub Km: f64,
    /// Master intervenient damping B_mc (3.36), N·s/m.
    pub Bmc: f64,
    /// Master intervenient stiffness K_mc (3.36), N/m.
    pub Kmc: f64,
    /// Slave mass, kg.
    pub Ms: f64,
    /// Slave controller damping, N·s/m.
    pub Bs: f64,
    /// Slave controller stiffness, N/m.
    pub Ks: f64,
    /// Slave intervenient damping B_sc (3.36), N·s/m.
    pub Bsc: f64,
    /// Slave intervenient stiffness K_sc (3.36), N/m.
    pub Ksc: f64,
    /// Hand mass, kg.
    pub Mh: f64,
    /// Hand damping, N·s/m.
    pub Bh: f64,
    /// Hand stiffness, N/m.
    pub Kh: f64,
    /// Environment mass, kg.
    pub Me: f64,
    /// Environment damping, N·s/m.
    pub Be: f64,
    /// Environment stiffness, N/m.
    pub Ke: f64,
    /// Rate gain K_v (slave velocity = master position / K_v), s.
    pub Kv: f64,
    /// Force feedback gain K_f.
    pub Kf: f64,
    /// Position gain K_p (slave position = master position / K_p).
    pub Kp: f64,
    /// Communication delay T, s.
    pub T: f64,
}

impl Default for TwoPortParams {
    fn default() -> Self {
        Self {
            Mm: 0.6,
            Bm: 60.0,
            Km: 600.0,
            Bmc: 0.0,
            Kmc: 0.0,
            Ms: 1000.0,
            Bs: 5e4,
            Ks: 5e5,
            Bsc: 0.0,
            Ksc: 0.0,
            Mh: 0.5,
            Bh: 5.0,
            Kh: 100.0,
            Me: 0.0,
            Be: 0.0,
            Ke: 1e5,
            Kv: 0.01,
            Kf: 1e-4,
            Kp: 0.01,
            T: 0.0,
        }
    }
}

/// The named structures of chapter 3.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Structure {
    /// Coordinating force, position control: C1 = C_s, C4 = −C_m (fig 3.15).
    PositionPosition,
    /// Coordinating force under rate control (3.14, fig 3.18): master controller C_m/(K_v·s),
    /// C1 = C_s/(K_v·s), C4 = −C_m.
    RatePosition,
    /// Direct force feedback, position control (3.15): C1 = C_s/K_p, C2 = K_f.
    PositionForce,
    /// Direct force feedback, rate control (3.20): C1 = C_s/(K_v·s), C2 = K_f.
    RateForce,
    /// Transparent position control (3.25–3.26): C1 = Z_s + C_s, C2 = C3 = 1,
    /// C4 = −(Z_m + C_m).
    TransparentPosition,
    /// Intervenient impedance (3.36–3.37): C1 = C_s, C2 = C3 = 1, C4 = −C_m.
    Intervenient,
    /// The thesis's transparent rate control (3.59): master controller C_m/(K_v·s),
    /// C1 = C_s/(K_v·s), C2 = K_v·s, C3 = 1/(K_v·s), C4 = −C_m.
    TransparentRate,
    /// A pure communication delay (3.8): H = [[0, e^{−sT}], [−e^{−sT}, 0]].
    DelayLine,
}

impl Structure {
    /// Every structure with its CLI name.
    pub const ALL: [(&'static str, Structure); 8] = [
        ("position-position", Self::PositionPosition),
        ("rate-position", Self::RatePosition),
        ("position-force", Self::PositionForce),
        ("rate-force", Self::RateForce),
        ("transparent-position", Self::TransparentPosition),
        ("intervenient", Self::Intervenient),
        ("transparent-rate", Self::TransparentRate),
        ("delay-line", Self::DelayLine),
    ];

    /// By CLI name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.iter().find(|(n, _)| *n == name).map(|(_, s)| *s)
    }
}

/// The blocks at one s.
#[derive(Clone, Copy, Debug)]
struct Blocks {
    zm: C,
    cm: C,
    zs: C,
    cs: C,
    zh: C,
    ze: C,
    c: [C; 4],
}

fn mass_damper_spring(s: C, m: f64, b: f64, k: f64) -> C {
    s * m + b + C::from(k) / s
}

impl TwoPortParams {
    fn blocks(&self, structure: Structure, s: C) -> Blocks {
        let zero = C::from(0.0);
        let one = C::from(1.0);
        let zm = mass_damper_spring(s, self.Mm, self.Bmc, self.Kmc);
        let zs = mass_damper_spring(s, self.Ms, self.Bsc, self.Ksc);
        let cm_local = C::from(self.Bm) + C::from(self.Km) / s;
        let cs = C::from(self.Bs) + C::from(self.Ks) / s;
        let kv_s = s * self.Kv;
        let (cm, c) = match structure {
            Structure::PositionPosition => (cm_local, [cs, zero, zero, -cm_local]),
            Structure::RatePosition => (cm_local / kv_s, [cs / kv_s, zero, zero, -cm_local]),
            Structure::PositionForce => (cm_local, [cs / self.Kp, C::from(self.Kf), zero, zero]),
            Structure::RateForce => (cm_local, [cs / kv_s, C::from(self.Kf), zero, zero]),
            Structure::TransparentPosition => (cm_local, [zs + cs, one, one, -(zm + cm_local)]),
            Structure::Intervenient => (cm_local, [cs, one, one, -cm_local]),
            Structure::TransparentRate => {
                (cm_local / kv_s, [cs / kv_s, kv_s, one / kv_s, -cm_local])
            }
            Structure::DelayLine => (cm_local, [zero; 4]),
        };
        Blocks {
            zm,
            cm,
            zs,
            cs,
            zh: mass_damper_spring(s, self.Mh, self.Bh, self.Kh),
            ze: mass_damper_spring(s, self.Me, self.Be, self.Ke),
            c,
        }
    }

    /// The hybrid matrix H(s) (3.2) by (3.10)–(3.11), or (3.8) for the delay line.
    pub fn hybrid(&self, structure: Structure, s: C) -> [[C; 2]; 2] {
        if structure == Structure::DelayLine {
            let delay = (-s * self.T).exp();
            return [[C::from(0.0), delay], [-delay, C::from(0.0)]];
        }
        let b = self.blocks(structure, s);
        let [c1, c2, c3, c4] = b.c;
        let d = b.zs + b.cs - c3 * c4;
        [
            [
                ((b.zm + b.cm) * (b.zs + b.cs) + c1 * c4) / d,
                (c2 * (b.zs + b.cs) - c4) / d,
            ],
            [-(c3 * (b.zm + b.cm) + c1) / d, (C::from(1.0) - c2 * c3) / d],
        ]
    }

    /// The impedance the operator feels (3.4): `Z_t = (h11(1 + h22·Z_e) − h21·h12·Z_e)/(1 + h22·Z_e)`.
    pub fn transmitted_impedance(&self, structure: Structure, s: C) -> C {
        let h = self.hybrid(structure, s);
        let ze = mass_damper_spring(s, self.Me, self.Be, self.Ke);
        (h[0][0] * (C::from(1.0) + h[1][1] * ze) - h[1][0] * h[0][1] * ze)
            / (C::from(1.0) + h[1][1] * ze)
    }

    /// ‖S(s)‖ with `S = diag(1, −1)·(H − I)·(H + I)⁻¹` (3.7): the largest singular value.
    pub fn scattering_norm(&self, structure: Structure, s: C) -> f64 {
        let h = self.hybrid(structure, s);
        let one = C::from(1.0);
        let (a, b, c, d) = (h[0][0] - one, h[0][1], h[1][0], h[1][1] - one);
        let (p, q, r, t) = (h[0][0] + one, h[0][1], h[1][0], h[1][1] + one);
        let det = p * t - q * r;
        let inv = [[t / det, -q / det], [-r / det, p / det]];
        let m = [
            [a * inv[0][0] + b * inv[1][0], a * inv[0][1] + b * inv[1][1]],
            [
                -(c * inv[0][0] + d * inv[1][0]),
                -(c * inv[0][1] + d * inv[1][1]),
            ],
        ];
        largest_singular_value(&m)
    }

    /// The inner and outer loop gains (3.13).
    pub fn loop_gains(&self, structure: Structure, s: C) -> (C, C) {
        let b = self.blocks(structure, s);
        let [c1, c2, c3, c4] = b.c;
        let master = b.zm + b.cm + b.zh;
        let lg1 = c4 * (c1 - b.zh * c3) / (master * (b.zs + b.cs));
        let lg2 = b.ze * (b.zm + b.cm + b.zh * (C::from(1.0) - c2 * c3) + c1 * c2)
            / (master * (b.zs + b.cs) - c4 * (b.zh * c3 - c1));
        (lg1, lg2)
    }

    /// Everything the CLI reports, over frequencies in Hz.
    pub fn response(&self, structure: Structure, frequencies_hz: &[f64]) -> TwoPortResponse {
        let at = |f: f64| C::new(0.0, 2.0 * PI * f);
        let transmitted: Vec<C> = frequencies_hz
            .iter()
            .map(|f| self.transmitted_impedance(structure, at(*f)))
            .collect();
        let scattering: Vec<f64> = frequencies_hz
            .iter()
            .map(|f| self.scattering_norm(structure, at(*f)))
            .collect();
        let passive = scattering.iter().all(|n| n.is_finite() && *n <= 1.0 + 1e-9);
        let (lg1, lg2) = if structure == Structure::DelayLine {
            (None, None)
        } else {
            (
                Some(encirclements_of_minus_one(|s| {
                    self.loop_gains(structure, s).0
                })),
                Some(encirclements_of_minus_one(|s| {
                    self.loop_gains(structure, s).1
                })),
            )
        };
        TwoPortResponse {
            transmitted,
            scattering,
            passive,
            lg1_encirclements: lg1,
            lg2_encirclements: lg2,
        }
    }
}

/// What [`TwoPortParams::response`] computes.
#[derive(Clone, Debug, PartialEq)]
pub struct TwoPortResponse {
    /// Z_t at each frequency.
    pub transmitted: Vec<C>,
    /// ‖S(jω)‖ at each frequency.
    pub scattering: Vec<f64>,
    /// ‖S‖ ≤ 1 at every frequency given (3.6).
    pub passive: bool,
    /// Clockwise encirclements of −1 by LG1 (none for the delay line).
    pub lg1_encirclements: Option<i32>,
    /// Clockwise encirclements of −1 by LG2.
    pub lg2_encirclements: Option<i32>,
}

/// σ_max of a complex 2×2: `σ² = (‖A‖_F² + √(‖A‖_F⁴ − 4|det A|²))/2`.
fn largest_singular_value(m: &[[C; 2]; 2]) -> f64 {
    let frobenius = m.iter().flatten().map(|v| v.norm_sqr()).sum::<f64>();
    let det = (m[0][0] * m[1][1] - m[0][1] * m[1][0]).norm_sqr();
    ((frobenius + (frobenius * frobenius - 4.0 * det).max(0.0).sqrt()) / 2.0).sqrt()
}

/// Net clockwise encirclements of −1 by `loop_gain` along the Nyquist contour: up the
/// imaginary axis from jε to jR, round the right half plane at radius R, up from −jR to −jε,
/// and round the origin at radius ε (so integrators at s = 0 are kept outside), with
/// ε = 1e-4 rad/s and R = 1e5 rad/s. The phase of 1 + LG is unwrapped with steps refined until
/// each changes by less than a quarter turn.
pub fn encirclements_of_minus_one(loop_gain: impl Fn(C) -> C) -> i32 {
    let (epsilon, radius): (f64, f64) = (1e-4, 1e5);
    let mut path: Vec<C> = Vec::new();
    let decades = (radius / epsilon).log10();
    let steps = 4000;
    for k in 0..=steps {
        path.push(C::new(
            0.0,
            epsilon * 10f64.powf(decades * f64::from(k) / f64::from(steps)),
        ));
    }
    for k in 1..=400 {
        let phi = PI / 2.0 - PI * f64::from(k) / 400.0;
        path.push(C::from_polar(radius, phi));
    }
    for k in 1..=steps {
        path.push(C::new(
            0.0,
            -radius * 10f64.powf(-decades * f64::from(k) / f64::from(steps)),
        ));
    }
    for k in 1..=400 {
        let phi = -PI / 2.0 + PI * f64::from(k) / 400.0;
        path.push(C::from_polar(epsilon, phi));
    }
    let f = |s: C| C::from(1.0) + loop_gain(s);
    let mut total = 0.0;
    for pair in path.windows(2) {
        total += phase_change(&f, pair[0], pair[1], 0);
    }
    // Counter-clockwise winding is positive in the phase; encirclements are counted clockwise.
    -(total / (2.0 * PI)).round() as i32
}

fn phase_change(f: &impl Fn(C) -> C, a: C, b: C, depth: u32) -> f64 {
    let (fa, fb) = (f(a), f(b));
    let delta = (fb / fa).arg();
    if delta.abs() < PI / 2.0 || depth > 30 || !delta.is_finite() {
        return if delta.is_finite() { delta } else { 0.0 };
    }
    let mid = (a + b) / 2.0;
    phase_change(f, a, mid, depth + 1) + phase_change(f, mid, b, depth + 1)
}
