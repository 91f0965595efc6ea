//! The general teleoperator two-port after Lawrence (thesis 3.2, fig 3.13), evaluated at
//! complex frequency s. Blocks (3.9): `Z_m = M_m·s + B_mc + K_mc/s`, `C_m = B_m + K_m/s`,
//! likewise the slave; hand `Z_h` and environment `Z_e` as mass–damper–springs; channels
//! C1..C4 per structure.

use super::rational::Rational;
use nalgebra::Complex;
use std::f64::consts::PI;
use std::ops::{Add, Div, Mul, Neg, Sub};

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

/// What the block formulas need of a number: a field with real constants — a complex
/// frequency for the responses, a [`Rational`] in s for the loop gains' poles.
trait Field:
    Clone
    + From<f64>
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
}

impl<T> Field for T where
    T: Clone
        + From<f64>
        + Add<Output = T>
        + Sub<Output = T>
        + Mul<Output = T>
        + Div<Output = T>
        + Neg<Output = T>
{
}

/// The blocks at one s.
#[derive(Clone, Debug)]
struct Blocks<T> {
    zm: T,
    cm: T,
    zs: T,
    cs: T,
    zh: T,
    ze: T,
    c: [T; 4],
}

fn mass_damper_spring<T: Field>(s: &T, m: f64, b: f64, k: f64) -> T {
    s.clone() * T::from(m) + T::from(b) + T::from(k) / s.clone()
}

impl TwoPortParams {
    fn blocks<T: Field>(&self, structure: Structure, s: &T) -> Blocks<T> {
        let r = |v: f64| T::from(v);
        let zm = mass_damper_spring(s, self.Mm, self.Bmc, self.Kmc);
        let zs = mass_damper_spring(s, self.Ms, self.Bsc, self.Ksc);
        let cm_local = r(self.Bm) + r(self.Km) / s.clone();
        let cs = r(self.Bs) + r(self.Ks) / s.clone();
        let kv_s = s.clone() * r(self.Kv);
        let (cm, c) = match structure {
            Structure::PositionPosition => {
                (cm_local.clone(), [cs.clone(), r(0.0), r(0.0), -cm_local])
            }
            Structure::RatePosition => (
                cm_local.clone() / kv_s.clone(),
                [cs.clone() / kv_s, r(0.0), r(0.0), -cm_local],
            ),
            Structure::PositionForce => (
                cm_local,
                [cs.clone() / r(self.Kp), r(self.Kf), r(0.0), r(0.0)],
            ),
            Structure::RateForce => (cm_local, [cs.clone() / kv_s, r(self.Kf), r(0.0), r(0.0)]),
            Structure::TransparentPosition => (
                cm_local.clone(),
                [
                    zs.clone() + cs.clone(),
                    r(1.0),
                    r(1.0),
                    -(zm.clone() + cm_local),
                ],
            ),
            Structure::Intervenient => (cm_local.clone(), [cs.clone(), r(1.0), r(1.0), -cm_local]),
            Structure::TransparentRate => (
                cm_local.clone() / kv_s.clone(),
                [
                    cs.clone() / kv_s.clone(),
                    kv_s.clone(),
                    r(1.0) / kv_s,
                    -cm_local,
                ],
            ),
            Structure::DelayLine => (cm_local, [r(0.0), r(0.0), r(0.0), r(0.0)]),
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
        let b = self.blocks(structure, &s);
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
        let ze = mass_damper_spring(&s, self.Me, self.Be, self.Ke);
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
        self.loop_gains_of(structure, &s)
    }

    /// The loop gains (3.13) as rational functions of s (their poles and those of the
    /// closed loop, counted directly).
    pub fn loop_gain_rationals(&self, structure: Structure) -> (Rational, Rational) {
        let (lg1, lg2) = self.loop_gains_of(structure, &Rational::s());
        (lg1.reduced_at_origin(), lg2.reduced_at_origin())
    }

    /// `LG1 = C4·(C1 − Z_h·C3)/((Z_m + C_m + Z_h)(Z_s + C_s))`,
    /// `LG2 = Z_e·(Z_m + C_m + Z_h·(1 − C2·C3) + C1·C2)/((Z_m + C_m + Z_h)(Z_s + C_s) − C4·(Z_h·C3 − C1))`.
    fn loop_gains_of<T: Field>(&self, structure: Structure, s: &T) -> (T, T) {
        let b = self.blocks(structure, s);
        let [c1, c2, c3, c4] = b.c;
        let master = b.zm.clone() + b.cm.clone() + b.zh.clone();
        let slave = b.zs + b.cs;
        let lg1 = c4.clone() * (c1.clone() - b.zh.clone() * c3.clone())
            / (master.clone() * slave.clone());
        let lg2 = b.ze
            * (b.zm
                + b.cm
                + b.zh.clone() * (T::from(1.0) - c2.clone() * c3.clone())
                + c1.clone() * c2)
            / (master * slave - c4 * (b.zh * c3 - c1));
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
        let passive = frequencies_hz
            .iter()
            .zip(&scattering)
            .all(|(f, n)| n.is_finite() && *n <= 1.0 + self.passivity_tolerance(structure, at(*f)));
        let (lg1, lg2) = if structure == Structure::DelayLine {
            (None, None)
        } else {
            let (r1, r2) = self.loop_gain_rationals(structure);
            (
                Some(LoopVerdict::of(|s| self.loop_gains(structure, s).0, &r1)),
                Some(LoopVerdict::of(|s| self.loop_gains(structure, s).1, &r2)),
            )
        };
        TwoPortResponse {
            transmitted,
            scattering,
            passive,
            lg1,
            lg2,
        }
    }

    /// How far above 1 a computed ‖S(s)‖ may lie and the network still be passive: the
    /// rounding of H by (3.10)–(3.11) (each entry's terms, which cancel for a lossless
    /// network, `δH ≈ 64·ε·Σ|term|/|d|`) carried through `S = (H − I)(H + I)⁻¹`
    /// (`‖δS‖ ≤ ‖I − S‖·‖δH‖·‖(H + I)⁻¹‖ ≤ 2‖δH‖/σ_min(H + I)`), plus the inverse's own
    /// `64·ε·κ(H + I)`. A lossless network computes to 1 within it.
    pub fn passivity_tolerance(&self, structure: Structure, s: C) -> f64 {
        let h = self.hybrid(structure, s);
        let one = C::from(1.0);
        let sum = [[h[0][0] + one, h[0][1]], [h[1][0], h[1][1] + one]];
        let largest = largest_singular_value(&sum);
        let smallest = (sum[0][0] * sum[1][1] - sum[0][1] * sum[1][0]).norm() / largest;
        let rounding = 64.0 * f64::EPSILON;
        let delta_h = if structure == Structure::DelayLine {
            rounding
        } else {
            let b = self.blocks(structure, &s);
            let [c1, c2, c3, c4] = b.c;
            let (master, slave) = ((b.zm + b.cm).norm(), (b.zs + b.cs).norm());
            let d = (b.zs + b.cs - c3 * c4).norm();
            let d_size = slave + (c3 * c4).norm();
            let terms = [
                master * slave + (c1 * c4).norm(),
                (c2 * (b.zs + b.cs)).norm() + c4.norm(),
                (c3 * (b.zm + b.cm)).norm() + c1.norm(),
                1.0 + (c2 * c3).norm(),
            ];
            let entries = [h[0][0], h[0][1], h[1][0], h[1][1]];
            rounding
                * terms
                    .iter()
                    .zip(entries)
                    .map(|(t, e)| {
                        let size = t / d + e.norm() * d_size / d;
                        size * size
                    })
                    .sum::<f64>()
                    .sqrt()
        };
        let tolerance = 2.0 * delta_h / smallest + rounding * largest / smallest;
        if tolerance.is_finite() {
            tolerance
        } else {
            0.0
        }
    }
}

/// One loop gain's stability by Nyquist (thesis 3.3): the open-loop poles in the right half
/// plane P (roots of the loop gain's denominator), the clockwise encirclements of −1 N, and
/// the closed-loop poles there Z = N + P — cross-checked against the closed-loop poles found
/// directly (the roots of denominator + numerator, the zeros of 1 + LG).
#[derive(Clone, Debug, PartialEq)]
pub struct LoopVerdict {
    /// P: open-loop poles with Re s > 0.
    pub open_loop_rhp_poles: usize,
    /// N: clockwise encirclements of −1.
    pub encirclements: i32,
    /// Z = N + P: closed-loop poles with Re s > 0 by Nyquist.
    pub closed_loop_rhp_poles: i32,
    /// The closed-loop poles computed directly, rad/s.
    pub closed_loop_poles: Vec<C>,
    /// How many of those have Re s > 0.
    pub closed_loop_rhp_direct: usize,
    /// How many lie on the imaginary axis away from the origin (within rounding): marginal,
    /// not stable.
    pub closed_loop_on_axis: usize,
    /// `Z = 0` and no closed-loop pole on the imaginary axis.
    pub stable: bool,
    /// Nyquist's Z equals the direct count.
    pub agrees: bool,
}

/// Where a root lies: `1` right half plane, `0` on the imaginary axis (within
/// `1e-9·max(1, |s|)`), `−1` left.
fn side(root: &C) -> i8 {
    let tolerance = 1e-9 * root.norm().max(1.0);
    if root.re > tolerance {
        1
    } else if root.re < -tolerance {
        -1
    } else {
        0
    }
}

/// A root at the origin (within rounding): an integrator, the contour keeps it outside.
fn at_origin(root: &C) -> bool {
    root.norm() <= 1e-9
}

impl LoopVerdict {
    /// The verdict on `loop_gain` (evaluated at complex s for the Nyquist count) whose
    /// rational form is `rational` (for the poles). The contour's radii are set from the
    /// poles: ε below the smallest non-zero one, R above the largest; where open-loop poles
    /// lie on the imaginary axis the contour passes right of them (by a thousandth of the
    /// smallest), as the usual indentation does. A closed-loop pole at the origin (the
    /// slave's position under rate control) is an integrator, not an instability; one
    /// elsewhere on the axis is marginal — not stable.
    pub fn of(loop_gain: impl Fn(C) -> C, rational: &Rational) -> Self {
        if rational.num.0.iter().all(|c| *c == 0.0) {
            // LG ≡ 0: no loop to close.
            return Self {
                open_loop_rhp_poles: 0,
                encirclements: 0,
                closed_loop_rhp_poles: 0,
                closed_loop_poles: Vec::new(),
                closed_loop_rhp_direct: 0,
                closed_loop_on_axis: 0,
                stable: true,
                agrees: true,
            };
        }
        let open = rational.den.roots();
        let closed = rational.characteristic().roots();
        let magnitudes = open.iter().chain(&closed).map(|r| r.norm());
        let largest = magnitudes.clone().fold(0.0, f64::max);
        let smallest = magnitudes
            .filter(|m| *m > 1e-9)
            .fold(f64::INFINITY, f64::min);
        let radius = (10.0 * largest).max(1e5);
        let epsilon = (0.1 * smallest).min(1e-4);
        let shift = if open.iter().any(|r| side(r) == 0 && !at_origin(r)) {
            1e-3 * smallest
        } else {
            0.0
        };
        let encirclements = encirclements_on_contour(loop_gain, epsilon, radius, shift);
        let p = open.iter().filter(|r| side(r) > 0).count();
        let direct = closed.iter().filter(|r| side(r) > 0).count();
        let on_axis = closed
            .iter()
            .filter(|r| side(r) == 0 && !at_origin(r))
            .count();
        let z = encirclements + p as i32;
        Self {
            open_loop_rhp_poles: p,
            encirclements,
            closed_loop_rhp_poles: z,
            closed_loop_poles: closed,
            closed_loop_rhp_direct: direct,
            closed_loop_on_axis: on_axis,
            stable: z == 0 && on_axis == 0,
            agrees: z == direct as i32,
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
    /// The inner loop LG1's verdict (none for the delay line).
    pub lg1: Option<LoopVerdict>,
    /// The outer loop LG2's verdict.
    pub lg2: Option<LoopVerdict>,
}

/// σ_max of a complex 2×2 A, the larger eigenvalue of the Hermitian `A·Aᴴ = [[p, r], [r̄, q]]`:
/// `σ² = (p + q)/2 + √(((p − q)/2)² + |r|²)` — no cancellation, so a unitary A gives 1 to
/// rounding (the form `(‖A‖_F² + √(‖A‖_F⁴ − 4|det A|²))/2` loses half the digits there).
fn largest_singular_value(m: &[[C; 2]; 2]) -> f64 {
    let p = m[0][0].norm_sqr() + m[0][1].norm_sqr();
    let q = m[1][0].norm_sqr() + m[1][1].norm_sqr();
    let r = (m[0][0] * m[1][0].conj() + m[0][1] * m[1][1].conj()).norm();
    let half_gap = 0.5 * (p - q);
    (0.5 * (p + q) + (half_gap * half_gap + r * r).sqrt()).sqrt()
}

/// Net clockwise encirclements of −1 by `loop_gain` along the Nyquist contour: up the
/// imaginary axis from jε to jR, round the right half plane at radius R, up from −jR to −jε,
/// and round the origin at radius ε (so integrators at s = 0 are kept outside), with
/// ε = 1e-4 rad/s and R = 1e5 rad/s. The phase of 1 + LG is unwrapped with steps refined until
/// each changes by less than a quarter turn.
pub fn encirclements_of_minus_one(loop_gain: impl Fn(C) -> C) -> i32 {
    encirclements_on_contour(loop_gain, 1e-4, 1e5, 0.0)
}

/// [`encirclements_of_minus_one`] on the contour of radii `epsilon` and `radius` (rad/s),
/// moved right by `shift` (rad/s, ≥ 0: poles on the imaginary axis stay outside).
pub fn encirclements_on_contour(
    loop_gain: impl Fn(C) -> C,
    epsilon: f64,
    radius: f64,
    shift: f64,
) -> i32 {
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
    let f = |s: C| C::from(1.0) + loop_gain(s + shift);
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
