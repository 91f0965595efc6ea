//! Hydraulic actuators and their linkages: cylinder length l(θ) and moment arm dl/dθ for the
//! two-bar and four-bar linkages of figs 6.35 and 6.36, the inverse (stroke → joint angle),
//! cylinder force (6.12) and joint torque by virtual work, `τ = F·dl/dθ` (6.13).
//!
//! Sign conventions: a cylinder force is positive when it pushes the rod out; a joint torque
//! is positive about +Z of the joint's axis; `dl/dθ` carries the sign that links the two.

/// Joint-angle step below which a moment arm counts as vanishing, m/rad: the cylinder can
/// no longer drive the joint there (a dead centre).
pub const MIN_MOMENT_ARM_M_PER_RAD: f64 = 1e-3;
/// Length tolerance of the inverse (stroke → angle), m.
const INVERSE_TOLERANCE_M: f64 = 1e-12;

/// Why a linkage has no answer.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum LinkageError {
    /// The four-bar loop does not close at this joint angle.
    #[error("the four-bar loop does not close at joint angle {joint_angle_rad:.6} rad")]
    LoopOpen {
        /// The joint angle, rad.
        joint_angle_rad: f64,
    },
    /// The linkage is at a dead centre (the cylinder line passes through the pivot).
    #[error(
        "dead centre at joint angle {joint_angle_rad:.6} rad: the cylinder cannot drive the joint"
    )]
    DeadCentre {
        /// The joint angle, rad.
        joint_angle_rad: f64,
    },
    /// A cylinder length outside the stroke, or one the linkage cannot reach within the
    /// joint's range.
    #[error("cylinder length {length_m:.6} m is outside {min_m:.6} m to {max_m:.6} m")]
    OutsideStroke {
        /// The length, m.
        length_m: f64,
        /// Shortest admissible length, m.
        min_m: f64,
        /// Longest admissible length, m.
        max_m: f64,
    },
    /// A NaN or infinite input.
    #[error("non-finite input")]
    NonFinite,
}

/// Cylinder length and moment arm at one joint angle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CylinderGeometry {
    /// Pin-to-pin length l, m.
    pub length_m: f64,
    /// dl/dθ, m/rad: the moment arm of the cylinder force about the joint.
    pub dl_dtheta_m_per_rad: f64,
}

impl CylinderGeometry {
    /// The geometry, unless the moment arm is below [`MIN_MOMENT_ARM_M_PER_RAD`] (or NaN):
    /// then the cylinder cannot drive the joint at `theta_rad`.
    fn clear_of_dead_centre(
        length_m: f64,
        dl_dtheta: f64,
        theta_rad: f64,
    ) -> Result<Self, LinkageError> {
        if dl_dtheta.is_nan() || dl_dtheta.abs() < MIN_MOMENT_ARM_M_PER_RAD {
            return Err(LinkageError::DeadCentre {
                joint_angle_rad: theta_rad,
            });
        }
        Ok(Self {
            length_m,
            dl_dtheta_m_per_rad: dl_dtheta,
        })
    }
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
    /// Length of the end-of-stroke cushion at each end, m: over it the piston closes the
    /// cushion throttle and is braked before it meets the stop.
    pub cushion_m: f64,
}

impl Cylinder {
    /// `F = n·(P_head·A_head − P_rod·A_rod)` (6.12) for n cylinders in parallel, N; pressures
    /// in Pa (gauge).
    pub fn force_n(&self, head_pressure_pa: f64, rod_pressure_pa: f64) -> f64 {
        f64::from(self.count)
            * (head_pressure_pa * self.head_area_m2 - rod_pressure_pa * self.rod_area_m2)
    }

    /// Stroke from fully retracted, `l − l_min`, m.
    pub fn stroke_m(&self, length_m: f64) -> f64 {
        length_m - self.min_length_m
    }

    fn check_stroke(&self, length_m: f64) -> Result<(), LinkageError> {
        if length_m >= self.min_length_m && length_m <= self.max_length_m {
            Ok(())
        } else {
            Err(LinkageError::OutsideStroke {
                length_m,
                min_m: self.min_length_m,
                max_m: self.max_length_m,
            })
        }
    }
}

/// Two-bar linkage (fig 6.35, tables 6.5/6.6): the cylinder closes a triangle with the
/// joint. a runs from the joint to the pin on one link, b to the pin on the other, and β is
/// the angle between them at the joint:
///
/// ```text
///        pin ●
///           / \
///        a /   \ l = √(a² + b² − 2ab·cos β)      dl/dθ = direction · a·b·sin β / l   (6.13)
///         /  β  \
///  joint ●-------● pin          β = β₀ + direction·θ, kept inside (0, π)
///            b
/// ```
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

impl TwoBar {
    /// l(θ) and dl/dθ.
    pub fn geometry(&self, theta_rad: f64) -> Result<CylinderGeometry, LinkageError> {
        if !theta_rad.is_finite() {
            return Err(LinkageError::NonFinite);
        }
        let beta = self.beta_at_zero_rad + self.beta_direction * theta_rad;
        let (a, b) = (self.a_m, self.b_m);
        let length_m = (a * a + b * b - 2.0 * a * b * beta.cos()).sqrt();
        let dl_dtheta = self.beta_direction * a * b * beta.sin() / length_m;
        CylinderGeometry::clear_of_dead_centre(length_m, dl_dtheta, theta_rad)
    }

    /// θ(l): `β = acos((a² + b² − l²)/(2ab))` on the (0, π) branch.
    pub fn joint_angle_rad(&self, length_m: f64) -> Result<f64, LinkageError> {
        if !length_m.is_finite() {
            return Err(LinkageError::NonFinite);
        }
        let (a, b) = (self.a_m, self.b_m);
        let cos_beta = (a * a + b * b - length_m * length_m) / (2.0 * a * b);
        if !(-1.0..=1.0).contains(&cos_beta) {
            return Err(LinkageError::OutsideStroke {
                length_m,
                min_m: (a - b).abs(),
                max_m: a + b,
            });
        }
        Ok((cos_beta.acos() - self.beta_at_zero_rad) * self.beta_direction)
    }
}

/// Four-bar linkage (fig 6.36) of the excavator bucket and the feller-buncher tilt. The
/// thesis gives its numbers (tables 6.5/6.6) but cites [37] for the geometry; hydrotwin reads
/// them as follows, in the stick's frame C3 (origin B = the bucket pivot O3, X3 along the
/// stick away from the boom, Y3 a quarter turn on in the arm plane):
///
/// ```text
///                                  u = (−cos α, sin α)  (the stick's ground line, tilted α)
///   E ●━━━━━━━━━━━━━━━━━━━━━━━━━━━━━━● A ──────── r1 ──────── ● B ──▶ X3
///      ╲  cylinder, l = |E − C|      │ r2 side link          ╱ r4 bucket crank, at angle
///        ╲                           │                     ╱    δ = θ + γ + δ₀ from X3
///          ╲━━━━━━━━━━━━━━━━━━━━━━━━━● C ─── r3 H-link ───● D
/// ```
///
/// A = r1·u is the side-link pivot and E = L·u the cylinder's base pin, both on the stick;
/// D = r4·(cos δ, sin δ) is the H-link pin on the bucket, γ the table's angle between the
/// bucket's reference line and the crank B→D, δ₀ the angle of that reference line from X3
/// at θ = 0 (assumed). C, the rod-end pin, is where the circles |C − A| = r2 and
/// |C − D| = r3 meet, on the side of the line A→D that `assembly` names (+1: left,
/// counter-clockwise; −1: right). The tables' bars make a Grashof drag-link (r1 shortest,
/// r1 + r4 < r2 + r3), so the loop closes at every angle; the usable joint range is where
/// the cylinder is clear of its dead centres.
#[derive(Clone, Debug, PartialEq)]
pub struct FourBar {
    /// r1 = |BA| (stick ground bar), r2 = |AC| (side link), r3 = |CD| (H-link),
    /// r4 = |BD| (bucket crank), m.
    pub r_m: [f64; 4],
    /// γ, rad.
    pub gamma_rad: f64,
    /// α, rad.
    pub alpha_rad: f64,
    /// L = |BE|, m.
    pub l_m: f64,
    /// δ₀, rad.
    pub crank_angle_at_zero_rad: f64,
    /// +1 or −1: which side of A→D the pin C is on.
    pub assembly: f64,
}

impl FourBar {
    /// The pins in the stick frame C3 (B at the origin) at joint angle θ: `[A, C, D, E]`, m.
    pub fn pins(&self, theta_rad: f64) -> Result<[[f64; 2]; 4], LinkageError> {
        if !theta_rad.is_finite() {
            return Err(LinkageError::NonFinite);
        }
        let [r1, r2, r3, r4] = self.r_m;
        let (sin_alpha, cos_alpha) = crate::trig::sin_cos(self.alpha_rad);
        let (ux, uy) = (-cos_alpha, sin_alpha);
        let a = [r1 * ux, r1 * uy];
        let e = [self.l_m * ux, self.l_m * uy];
        let (sd, cd) =
            crate::trig::sin_cos(theta_rad + self.gamma_rad + self.crank_angle_at_zero_rad);
        let d = [r4 * cd, r4 * sd];
        let (vx, vy) = (d[0] - a[0], d[1] - a[1]);
        let s2 = vx * vx + vy * vy;
        let s = s2.sqrt();
        let along = (r2 * r2 - r3 * r3 + s2) / (2.0 * s);
        let h2 = r2 * r2 - along * along;
        if !(h2 >= 0.0 && s > 0.0) {
            return Err(LinkageError::LoopOpen {
                joint_angle_rad: theta_rad,
            });
        }
        let h = self.assembly * h2.sqrt();
        let c = [
            a[0] + (along * vx - h * vy) / s,
            a[1] + (along * vy + h * vx) / s,
        ];
        Ok([a, c, d, e])
    }

    /// l(θ) by loop closure and dl/dθ by differentiating the two circle constraints,
    /// `(C − A)·Ċ = 0` and `(C − D)·(Ċ − Ḋ) = 0` with `Ḋ = (−D_y, D_x)` per unit θ, then
    /// `l̇ = (C − E)·Ċ / l`.
    pub fn geometry(&self, theta_rad: f64) -> Result<CylinderGeometry, LinkageError> {
        let [a, c, d, e] = self.pins(theta_rad)?;
        let (ddx, ddy) = (-d[1], d[0]);
        let (m11, m12) = (c[0] - a[0], c[1] - a[1]);
        let (m21, m22) = (c[0] - d[0], c[1] - d[1]);
        let rhs = m21 * ddx + m22 * ddy;
        let det = m11 * m22 - m12 * m21;
        let [_, r2, r3, _] = self.r_m;
        if det.abs() < 1e-12 * r2 * r3 {
            return Err(LinkageError::DeadCentre {
                joint_angle_rad: theta_rad,
            });
        }
        let (dcx, dcy) = (-m12 * rhs / det, m11 * rhs / det);
        let (lx, ly) = (c[0] - e[0], c[1] - e[1]);
        let length_m = (lx * lx + ly * ly).sqrt();
        let dl_dtheta = (lx * dcx + ly * dcy) / length_m;
        CylinderGeometry::clear_of_dead_centre(length_m, dl_dtheta, theta_rad)
    }

    /// θ(l) within `[min_rad, max_rad]`, where l(θ) is monotonic (checked when the machine is
    /// loaded): safeguarded Newton, falling back to bisection, to 1e-12 m.
    pub fn joint_angle_rad(
        &self,
        length_m: f64,
        min_rad: f64,
        max_rad: f64,
    ) -> Result<f64, LinkageError> {
        if !length_m.is_finite() {
            return Err(LinkageError::NonFinite);
        }
        let (l_lo, l_hi) = (
            self.geometry(min_rad)?.length_m,
            self.geometry(max_rad)?.length_m,
        );
        let (l_min, l_max) = (l_lo.min(l_hi), l_lo.max(l_hi));
        if !(length_m >= l_min - INVERSE_TOLERANCE_M && length_m <= l_max + INVERSE_TOLERANCE_M) {
            return Err(LinkageError::OutsideStroke {
                length_m,
                min_m: l_min,
                max_m: l_max,
            });
        }
        let increasing = l_hi > l_lo;
        let (mut lo, mut hi) = (min_rad, max_rad);
        let mut theta = min_rad + (max_rad - min_rad) * (length_m - l_lo) / (l_hi - l_lo);
        for _ in 0..100 {
            let g = self.geometry(theta)?;
            let error = g.length_m - length_m;
            if error.abs() <= INVERSE_TOLERANCE_M {
                return Ok(theta);
            }
            if (error > 0.0) == increasing {
                hi = theta
            } else {
                lo = theta
            }
            let newton = theta - error / g.dl_dtheta_m_per_rad;
            theta = if newton > lo && newton < hi {
                newton
            } else {
                0.5 * (lo + hi)
            };
            if hi - lo < 1e-15 {
                return Ok(theta);
            }
        }
        Ok(theta)
    }
}

/// How a cylinder moves its joint.
#[derive(Clone, Debug, PartialEq)]
pub enum Linkage {
    /// Fig 6.35.
    TwoBar(TwoBar),
    /// Fig 6.36.
    FourBar(FourBar),
}

impl Linkage {
    /// l(θ) and dl/dθ.
    pub fn geometry(&self, theta_rad: f64) -> Result<CylinderGeometry, LinkageError> {
        match self {
            Self::TwoBar(t) => t.geometry(theta_rad),
            Self::FourBar(f) => f.geometry(theta_rad),
        }
    }
}

/// Velocity scale of the smoothed Coulomb friction ([`coulomb_sign`]), m/s or rad/s.
pub const FRICTION_SMOOTHING: f64 = 0.005;

/// The smoothed sign of Coulomb friction, `x/√(1 + x²)` with `x = v/ε`, ε =
/// [`FRICTION_SMOOTHING`] (odd, smooth, saturating like tanh at a fraction of its cost): the
/// simulator's friction and the dynamic model's.
pub fn coulomb_sign(v: f64) -> f64 {
    let x = v / FRICTION_SMOOTHING;
    x / (1.0 + x * x).sqrt()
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

/// Force and torque of one actuator at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActuatorLoad {
    /// Cylinder force (N), or the motor's torque at the motor shaft (N·m) for a swing motor.
    pub force: f64,
    /// Torque about the joint axis, N·m.
    pub joint_torque_nm: f64,
}

impl Actuator {
    /// Joint torque from the two pressures of the actuator, Pa: head and rod side of a
    /// cylinder (`τ = F·dl/dθ`, 6.12–6.13), or ports A and B of a swing motor
    /// (`τ = (p_A − p_B)·D·i`, D the displacement per radian, i the gear ratio).
    pub fn load(
        &self,
        theta_rad: f64,
        first_pa: f64,
        second_pa: f64,
    ) -> Result<ActuatorLoad, LinkageError> {
        if !(first_pa.is_finite() && second_pa.is_finite()) {
            return Err(LinkageError::NonFinite);
        }
        match self {
            Self::SwingMotor {
                displacement_m3_per_rad,
                gear_ratio,
            } => {
                let motor_torque = (first_pa - second_pa) * displacement_m3_per_rad;
                Ok(ActuatorLoad {
                    force: motor_torque,
                    joint_torque_nm: motor_torque * gear_ratio,
                })
            }
            Self::Cylinder { cylinder, linkage } => {
                let geometry = linkage.geometry(theta_rad)?;
                let force = cylinder.force_n(first_pa, second_pa);
                Ok(ActuatorLoad {
                    force,
                    joint_torque_nm: force * geometry.dl_dtheta_m_per_rad,
                })
            }
        }
    }

    /// The inverse of [`Self::load`]: pressures `[first, second]` that give `torque_nm` at
    /// `theta_rad` with the low side at `low_pa` (for a cylinder pushing, the rod side; for
    /// one pulling, the head side; for the motor, the port against the torque).
    pub fn pressures_for_torque(
        &self,
        theta_rad: f64,
        torque_nm: f64,
        low_pa: f64,
    ) -> Result<[f64; 2], LinkageError> {
        if !(theta_rad.is_finite() && torque_nm.is_finite() && low_pa.is_finite()) {
            return Err(LinkageError::NonFinite);
        }
        match self {
            Self::SwingMotor {
                displacement_m3_per_rad,
                gear_ratio,
            } => {
                let difference = torque_nm / (displacement_m3_per_rad * gear_ratio);
                Ok(if difference >= 0.0 {
                    [low_pa + difference, low_pa]
                } else {
                    [low_pa, low_pa - difference]
                })
            }
            Self::Cylinder { cylinder, linkage } => {
                let arm = linkage.geometry(theta_rad)?.dl_dtheta_m_per_rad;
                let force = torque_nm / arm / f64::from(cylinder.count);
                let head_for_rod_low =
                    (force + low_pa * cylinder.rod_area_m2) / cylinder.head_area_m2;
                Ok(if head_for_rod_low >= low_pa {
                    [head_for_rod_low, low_pa]
                } else {
                    [
                        low_pa,
                        (low_pa * cylinder.head_area_m2 - force) / cylinder.rod_area_m2,
                    ]
                })
            }
        }
    }

    /// The cylinder length at `theta_rad`, checked against the stroke; `None` for a motor.
    pub fn cylinder_length_m(&self, theta_rad: f64) -> Option<Result<f64, LinkageError>> {
        match self {
            Self::SwingMotor { .. } => None,
            Self::Cylinder { cylinder, linkage } => {
                Some(linkage.geometry(theta_rad).and_then(|g| {
                    cylinder.check_stroke(g.length_m)?;
                    Ok(g.length_m)
                }))
            }
        }
    }

    /// The joint angle at cylinder length `length_m` (within the stroke and the joint's
    /// range `[min_rad, max_rad]`); `None` for a motor.
    pub fn joint_angle_rad(
        &self,
        length_m: f64,
        min_rad: f64,
        max_rad: f64,
    ) -> Option<Result<f64, LinkageError>> {
        match self {
            Self::SwingMotor { .. } => None,
            Self::Cylinder { cylinder, linkage } => {
                Some(cylinder.check_stroke(length_m).and_then(|()| {
                    let theta = match linkage {
                        Linkage::TwoBar(t) => t.joint_angle_rad(length_m)?,
                        Linkage::FourBar(f) => f.joint_angle_rad(length_m, min_rad, max_rad)?,
                    };
                    if theta < min_rad - 1e-9 || theta > max_rad + 1e-9 {
                        let (a, b) = (
                            linkage.geometry(min_rad)?.length_m,
                            linkage.geometry(max_rad)?.length_m,
                        );
                        return Err(LinkageError::OutsideStroke {
                            length_m,
                            min_m: a.min(b),
                            max_m: a.max(b),
                        });
                    }
                    Ok(theta)
                }))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const H: f64 = 1e-6;

    fn excavator_bucket() -> FourBar {
        FourBar {
            r_m: [0.3249, 0.4049, 0.4849, 0.5486],
            gamma_rad: 0.0468407,
            alpha_rad: 0.3469905,
            l_m: 1.6027,
            crank_angle_at_zero_rad: (-57.5f64).to_radians(),
            assembly: -1.0,
        }
    }

    fn boom() -> TwoBar {
        TwoBar {
            a_m: 1.9998,
            b_m: 0.624,
            beta_at_zero_rad: 90f64.to_radians(),
            beta_direction: 1.0,
        }
    }

    fn central<F: Fn(f64) -> f64>(f: F, x: f64) -> f64 {
        (f(x + H) - f(x - H)) / (2.0 * H)
    }

    #[test]
    fn two_bar_moment_arm_matches_differences_and_6_13() {
        let linkage = boom();
        for deg in [-50.0, -10.0, 0.0, 30.0, 65.0] {
            let theta = f64::to_radians(deg);
            let g = linkage.geometry(theta).unwrap();
            let numeric = central(|t| linkage.geometry(t).unwrap().length_m, theta);
            assert!((g.dl_dtheta_m_per_rad - numeric).abs() < 1e-8, "{deg}°");
            // (6.13): |τ| = |F|·ab·|sin β| / l for unit force.
            let beta = linkage.beta_at_zero_rad + theta;
            let thesis = linkage.a_m * linkage.b_m * beta.sin().abs() / g.length_m;
            assert!((g.dl_dtheta_m_per_rad.abs() - thesis).abs() < 1e-12);
            let back = linkage.joint_angle_rad(g.length_m).unwrap();
            assert!((back - theta).abs() < 1e-10, "inverse at {deg}°: {back}");
        }
        let flipped = TwoBar {
            beta_direction: -1.0,
            beta_at_zero_rad: 0.0,
            ..boom()
        };
        let g = flipped.geometry(-1.0).unwrap();
        assert!(g.dl_dtheta_m_per_rad < 0.0);
        assert!((flipped.joint_angle_rad(g.length_m).unwrap() + 1.0).abs() < 1e-10);
    }

    #[test]
    fn four_bar_moment_arm_matches_differences_and_the_inverse_round_trips() {
        let linkage = excavator_bucket();
        let (lo, hi) = (f64::to_radians(-100.0), f64::to_radians(20.0));
        for k in 0..=48 {
            let theta = lo + (hi - lo) * f64::from(k) / 48.0;
            let g = linkage.geometry(theta).unwrap();
            let numeric = central(|t| linkage.geometry(t).unwrap().length_m, theta);
            assert!(
                (g.dl_dtheta_m_per_rad - numeric).abs() < 1e-7,
                "θ = {theta}"
            );
            let back = linkage.joint_angle_rad(g.length_m, lo, hi).unwrap();
            assert!((back - theta).abs() < 1e-9, "inverse at {theta}: {back}");
        }
    }

    #[test]
    fn four_bar_closes_its_loop() {
        let linkage = excavator_bucket();
        let [r1, r2, r3, r4] = linkage.r_m;
        let dist = |p: [f64; 2], q: [f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]);
        for deg in [-100.0, -40.0, 20.0] {
            let [a, c, d, e] = linkage.pins(f64::to_radians(deg)).unwrap();
            let b = [0.0, 0.0];
            assert!((dist(a, b) - r1).abs() < 1e-12 && (dist(a, c) - r2).abs() < 1e-12);
            assert!((dist(c, d) - r3).abs() < 1e-12 && (dist(b, d) - r4).abs() < 1e-12);
            assert!((dist(e, b) - linkage.l_m).abs() < 1e-12);
        }
    }

    /// Virtual work, independently: the cylinder pushes C along E→C; the side link AC and the
    /// H-link CD are two-force members, so equilibrium at C gives the H-link force, which
    /// turns the bucket about B. That torque must equal F·dl/dθ.
    #[test]
    fn four_bar_torque_equals_the_statics_of_its_two_force_members() {
        let linkage = excavator_bucket();
        let force_n = 1.0e5;
        for deg in [-95.0, -60.0, -20.0, 15.0] {
            let theta = f64::to_radians(deg);
            let [a, c, d, e] = linkage.pins(theta).unwrap();
            let unit = |p: [f64; 2], q: [f64; 2]| {
                let (x, y) = (q[0] - p[0], q[1] - p[1]);
                let n = x.hypot(y);
                [x / n, y / n]
            };
            let (u_ec, u_ac, u_dc) = (unit(e, c), unit(a, c), unit(d, c));
            // F·u_ec + t_ac·u_ac + t_dc·u_dc = 0 at C (tensions along the members, toward C positive).
            let det = u_ac[0] * u_dc[1] - u_ac[1] * u_dc[0];
            let (fx, fy) = (-force_n * u_ec[0], -force_n * u_ec[1]);
            let t_dc = (u_ac[0] * fy - u_ac[1] * fx) / det;
            // The H-link pushes D away from C with t_dc along C→D.
            let on_d = [-t_dc * u_dc[0], -t_dc * u_dc[1]];
            let torque = d[0] * on_d[1] - d[1] * on_d[0];
            let virtual_work = force_n * linkage.geometry(theta).unwrap().dl_dtheta_m_per_rad;
            assert!(
                (torque - virtual_work).abs() < 1e-6 * force_n,
                "{deg}°: statics {torque}, F·dl/dθ {virtual_work}"
            );
        }
    }

    #[test]
    fn cylinder_force_is_head_minus_rod_side_times_count() {
        let c = Cylinder {
            head_area_m2: 0.02,
            rod_area_m2: 0.012,
            count: 2,
            min_length_m: 1.0,
            max_length_m: 2.0,
            cushion_m: 0.03,
        };
        assert_eq!(c.force_n(10e6, 5e6), 2.0 * (10e6 * 0.02 - 5e6 * 0.012));
        let actuator = Actuator::Cylinder {
            cylinder: c,
            linkage: Linkage::TwoBar(boom()),
        };
        assert!(matches!(
            actuator.cylinder_length_m(0.0),
            Some(Err(LinkageError::OutsideStroke { .. }))
        ));
        assert!(matches!(
            actuator.load(0.0, f64::NAN, 0.0),
            Err(LinkageError::NonFinite)
        ));
        let motor = Actuator::SwingMotor {
            displacement_m3_per_rad: 1e-5,
            gear_ratio: 100.0,
        };
        let load = motor.load(0.0, 20e6, 5e6).unwrap();
        assert!((load.joint_torque_nm - 15e6 * 1e-5 * 100.0).abs() < 1e-9);
        for torque in [-2e5, -10.0, 0.0, 3e5] {
            for actuator in [&motor, &actuator] {
                let theta = 0.3;
                let [p1, p2] = actuator.pressures_for_torque(theta, torque, 2e6).unwrap();
                assert!(
                    p1.min(p2) >= 2e6 - 1e-6,
                    "the low side sits at the reference: {p1} {p2}"
                );
                let back = actuator.load(theta, p1, p2).unwrap().joint_torque_nm;
                assert!(
                    (back - torque).abs() < 1e-6 * torque.abs().max(1.0),
                    "{torque} → {back}"
                );
            }
        }
    }
}
