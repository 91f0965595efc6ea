//! The 5-DOF feller-buncher: DH table 2.2, closed-form IK by approach 1 (2.12–2.25) and
//! approach 2 (2.26–2.50), task Jacobians for each.
//!
//! The head orientation is `R = Rz(φ)·Ry(θ)·Rz(ψ)` with `φ = θ1`, `θ = −(θ2+θ3+θ4)`,
//! `ψ = θ5` (2.8, 2.29), and the origin of C5 is `O4 + R·d_o` with `d_o = [a5, 0, d5]` (2.28).

use super::Cylindrical;
use super::arm_plane::{ArmPlane, Elbows};
use super::dh::DhChain;
use super::error::{KinematicsError, require_finite, require_seed};
use super::solutions::{JointLimit, Solutions};
use crate::trig::sin_cos;
use nalgebra::{IsometryMatrix3, Matrix5, RowVector5, Vector3};
use std::f64::consts::{FRAC_PI_2, PI};

/// Tolerance on the DH structure of table 2.2, rad or m.
const STRUCTURE_TOLERANCE: f64 = 1e-9;
/// A point closer than this to the swing axis has no defined azimuth, m.
const SWING_AXIS_TOLERANCE_M: f64 = 1e-9;
/// The wrist O4 may sit this far behind the swing axis and still count as on it, m.
const BEHIND_AXIS_TOLERANCE_M: f64 = 1e-12;
/// |cos ψ| below this leaves θ free in approach 2 (2.40).
const FREE_PITCH_TOLERANCE: f64 = 1e-12;

/// Approach 1's IK candidates: at most two φ × two elbows.
pub type Approach1Solutions = Solutions<5, 4>;

/// Approach 1 target (2.11–2.12): the origin of C5 and the Euler angles θ (pitch) and
/// ψ (roll); φ follows from the position. Suits an operator riding in the cab.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeadTargetApproach1 {
    /// Origin of C5 in C0, m.
    pub position_m: Vector3<f64>,
    /// θ = −(θ2+θ3+θ4), rad.
    pub pitch_rad: f64,
    /// ψ = θ5, rad.
    pub roll_rad: f64,
}

/// Approach 2 target (2.26): the origin of C5 and the direction of X5. Suits an operator
/// on the ground.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeadTargetApproach2 {
    /// Origin of C5 in C0, m.
    pub position_m: Vector3<f64>,
    /// Direction of X5 in C0 (normalised here; must not be zero).
    pub x_axis: Vector3<f64>,
}

/// Forward kinematics of the feller-buncher at one joint vector.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FellerBuncherPose {
    /// Frame C5 (the felling head) in C0.
    pub head_in_base: IsometryMatrix3<f64>,
    /// Its origin in cylindrical coordinates.
    pub cylindrical: Cylindrical,
    /// θ = −(θ2+θ3+θ4), rad.
    pub pitch_rad: f64,
    /// ψ = θ5, rad.
    pub roll_rad: f64,
}

/// Feller-buncher kinematics: the DH chain of table 2.2 (`d1..d4 = 0`, `α1 = π/2`,
/// `α2 = α3 = 0`, `α4 = −π/2`, `α5 = 0`; a1..a5 and d5 free) and joint limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FellerBuncher {
    chain: DhChain<5>,
    limits: [JointLimit; 5],
    /// The elbows the stick's limits leave possible: the others' candidates are not built
    /// when limits apply (for the CAT 325's stick, −150° to −35°, only the elbow up).
    elbows: Elbows,
}

/// One branch of the swing and the head's tilt, the pitch with its `(sin, cos)`, which the
/// arm plane needs.
struct Branch {
    /// φ = θ1, rad.
    phi_rad: f64,
    /// θ = −(θ2+θ3+θ4), rad.
    pitch: (f64, (f64, f64)),
    /// ψ = θ5, rad.
    roll_rad: f64,
}

/// The wrist O4's distance from the swing axis in the arm plane of the swing `(sin φ, cos φ)`
/// (clamped at 0), or `None` when it lies behind the axis: such a candidate is extraneous
/// (2.14, 2.32), and reported as behind the axis if no branch gives a solution.
fn in_front_of_swing_axis(wrist_in_base: &Vector3<f64>, (s, c): (f64, f64)) -> Option<f64> {
    let radial_m = wrist_in_base.x * c + wrist_in_base.y * s;
    (radial_m >= -BEHIND_AXIS_TOLERANCE_M).then_some(radial_m.max(0.0))
}

/// `angle + π` in (−π, π] for an angle in (−π, π]: what atan2 gives when both of its
/// arguments are negated.
fn half_turned(angle_rad: f64) -> f64 {
    if angle_rad > 0.0 {
        angle_rad - PI
    } else {
        angle_rad + PI
    }
}

/// Accumulates why candidate branches failed, to report the most telling reason.
#[derive(Default)]
struct Failures {
    ambiguous: Option<KinematicsError>,
    unreachable: Option<KinematicsError>,
}

impl Failures {
    fn note(&mut self, error: KinematicsError) {
        match error {
            KinematicsError::Ambiguous { .. } => self.ambiguous = Some(error),
            _ => self.unreachable = Some(error),
        }
    }

    /// A free joint first, then a branch in front of the axis that is out of reach, then a
    /// wrist behind the swing axis (the mirrored φ branch of a far target lands there too).
    fn into_error(self) -> KinematicsError {
        // A branch that neither yields solutions nor records an error had its wrist behind the axis.
        let behind = KinematicsError::Ambiguous {
            reason: "the wrist O4 would be behind the swing axis, where φ = atan2(y, x) flips (2.14, 2.32)",
        };
        self.ambiguous.or(self.unreachable).unwrap_or(behind)
    }
}

impl FellerBuncher {
    /// Checks that `chain` has the structure of table 2.2, which the closed forms need.
    pub fn new(chain: DhChain<5>, limits: [JointLimit; 5]) -> Result<Self, &'static str> {
        let [l1, l2, l3, l4, l5] = *chain.links();
        let near = |a: f64, b: f64| (a - b).abs() <= STRUCTURE_TOLERANCE;
        if !near(l1.alpha_rad, FRAC_PI_2) || !near(l4.alpha_rad, -FRAC_PI_2) {
            return Err("joint 1 must have alpha = 90° and joint 4 alpha = −90° (table 2.2)");
        }
        if !(near(l2.alpha_rad, 0.0) && near(l3.alpha_rad, 0.0) && near(l5.alpha_rad, 0.0)) {
            return Err("joints 2, 3 and 5 must have alpha = 0 (table 2.2)");
        }
        if !(near(l1.d_m, 0.0) && near(l2.d_m, 0.0) && near(l3.d_m, 0.0) && near(l4.d_m, 0.0)) {
            return Err("joints 1–4 must have d = 0 (table 2.2)");
        }
        if !(l2.a_m > 0.0 && l3.a_m > 0.0) {
            return Err("boom and stick lengths a2, a3 must be positive");
        }
        Ok(Self {
            chain,
            limits,
            elbows: Elbows::within(&limits[2]),
        })
    }

    /// The DH chain.
    pub fn chain(&self) -> &DhChain<5> {
        &self.chain
    }

    /// Joint limits.
    pub fn limits(&self) -> &[JointLimit; 5] {
        &self.limits
    }

    fn arm_plane(&self) -> ArmPlane {
        let [l1, l2, l3, _, _] = *self.chain.links();
        ArmPlane {
            a1_m: l1.a_m,
            a2_m: l2.a_m,
            a3_m: l3.a_m,
        }
    }

    /// `d_o = [a5, 0, d5]`, the origin of C5 in C'5 (2.28).
    fn head_offset(&self) -> Vector3<f64> {
        let l5 = self.chain.links()[4];
        Vector3::new(l5.a_m, 0.0, l5.d_m)
    }

    /// Forward kinematics of frame C5.
    pub fn fk(&self, q_rad: &[f64; 5]) -> Result<FellerBuncherPose, KinematicsError> {
        require_finite(q_rad, "joint angles")?;
        let head_in_base = self.chain.end_in_base(q_rad);
        Ok(FellerBuncherPose {
            head_in_base,
            cylindrical: Cylindrical::from_point(&head_in_base.translation.vector),
            pitch_rad: -(q_rad[1] + q_rad[2] + q_rad[3]),
            roll_rad: q_rad[4],
        })
    }

    /// Solves the arm plane for a wrist O4 at `radial_m` from the swing axis on `branch`'s
    /// swing and `height_m` above the base; pushes both elbows.
    fn push_arm_solutions<const M: usize>(
        &self,
        branch: &Branch,
        (radial_m, height_m): (f64, f64),
        (solutions, elbows): (&mut Solutions<5, M>, Elbows),
        failures: &mut Failures,
    ) {
        // The last link's angle in the arm plane is θ2+θ3+θ4 = −θ.
        let (pitch_rad, (sin_pitch, cos_pitch)) = branch.pitch;
        let a4 = self.chain.links()[3].a_m;
        match self.arm_plane().triangle(
            radial_m,
            height_m,
            (-pitch_rad, (-sin_pitch, cos_pitch)),
            [a4, 0.0],
        ) {
            Ok(triangle) => {
                triangle.each_elbow(elbows, |[t2, t3, t4]| {
                    solutions.push([branch.phi_rad, t2, t3, t4, branch.roll_rad]);
                });
            }
            Err(error) => failures.note(error),
        }
    }

    /// Approach 1 (2.12–2.25): with `d1 = Ry(θ)·Rz(ψ)·d_o` (2.13), φ solves
    /// `a*·cos φ + b*·sin φ = c*` with `a* = −y_d`, `b* = x_d`, `c* = −d1y` (2.19–2.21), the
    /// wrist is `O4 = p_d − Rz(φ)·d1` (2.22), and candidates with O4 behind the swing axis
    /// are extraneous (2.14). At most four candidates (two φ × two elbows), limits not applied.
    ///
    /// The two φ come with their sine and cosine without trigonometry: with
    /// `h² = a*² + b*²` and `k = √(h² − c*²)`, `(cos φ, sin φ) = (a*·c* ± b*·k, b*·c* ∓ a*·k)/h²`
    /// (φ = atan2(b*, a*) ∓ atan2(k, c*)).
    pub fn ik_approach1_candidates(
        &self,
        target: &HeadTargetApproach1,
    ) -> Result<Approach1Solutions, KinematicsError> {
        self.approach1(target, Elbows::Both)
    }

    /// [`Self::ik_approach1_candidates`] of the elbows `elbows` only.
    fn approach1(
        &self,
        target: &HeadTargetApproach1,
        elbows: Elbows,
    ) -> Result<Approach1Solutions, KinematicsError> {
        let HeadTargetApproach1 {
            position_m: p,
            pitch_rad: theta,
            roll_rad: psi,
        } = *target;
        require_finite(p.as_slice(), "target position")?;
        require_finite(&[theta, psi], "target pitch and roll")?;
        let (st, ct) = sin_cos(theta);
        let (sp, cp) = sin_cos(psi);
        let d_o = self.head_offset();
        let d1 = Vector3::new(
            ct * d_o.x * cp + st * d_o.z,
            d_o.x * sp,
            -st * d_o.x * cp + ct * d_o.z,
        );
        let (a_star, b_star, c_star) = (-p.y, p.x, -d1.y);
        let horizontal2 = p.x * p.x + p.y * p.y;
        let horizontal_m = horizontal2.sqrt();
        if horizontal_m <= SWING_AXIS_TOLERANCE_M && c_star.abs() <= SWING_AXIS_TOLERANCE_M {
            return Err(KinematicsError::Ambiguous {
                reason: "the head is on the swing axis, where the swing angle is free",
            });
        }
        if horizontal_m < c_star.abs() - SWING_AXIS_TOLERANCE_M {
            return Err(KinematicsError::Unreachable {
                quantity: "horizontal distance of the head from the swing axis",
                value_m: horizontal_m,
                min_m: c_star.abs(),
                max_m: f64::INFINITY,
            });
        }
        let k = (horizontal2 - c_star * c_star).max(0.0).sqrt();
        let mut solutions = Solutions::default();
        let mut failures = Failures::default();
        for spread in [k, -k] {
            let c = (a_star * c_star + b_star * spread) / horizontal2;
            let s = (b_star * c_star - a_star * spread) / horizontal2;
            let wrist = Vector3::new(
                p.x - c * d1.x + s * d1.y,
                p.y - s * d1.x - c * d1.y,
                p.z - d1.z,
            );
            let Some(radial_m) = in_front_of_swing_axis(&wrist, (s, c)) else {
                continue;
            };
            let branch = Branch {
                phi_rad: s.atan2(c),
                pitch: (theta, (st, ct)),
                roll_rad: psi,
            };
            let wrist_in_plane = (radial_m, wrist.z);
            self.push_arm_solutions(
                &branch,
                wrist_in_plane,
                (&mut solutions, elbows),
                &mut failures,
            );
        }
        if solutions.is_empty() {
            Err(failures.into_error())
        } else {
            Ok(solutions)
        }
    }

    /// Approach 2 (2.26–2.50): with `q = p − a5·m`, φ = atan2(q_y, q_x) or φ + π (2.38);
    /// with `m' = Rz(−φ)·m = (cθ·cψ, sψ, −sθ·cψ)` (2.30), `cψ = ±√(m'x² + m'z²)`,
    /// `θ = atan2(−m'z/cψ, m'x/cψ)` (2.39) and `ψ = atan2(m'y, cψ)` (2.49); the wrist is
    /// `O4 = q − d5·Z5` (2.50) and candidates with O4 behind the swing axis are extraneous
    /// (2.32). At most eight candidates (two φ × two θ × two elbows), limits not applied.
    ///
    /// Only the first branch (φ, cψ > 0) takes trigonometry; turning φ by π negates m'x and
    /// m'y, and negating cψ negates both of θ's arguments, so the others are
    /// `(φ, θ+π, π−ψ)`, `(φ+π, π−θ, −ψ)` and `(φ+π, −θ, ψ−π)`, with Z5 negated on the
    /// middle two.
    ///
    /// `cψ = 0` (X5 normal to the arm plane) leaves θ free (2.40–2.46): ambiguous.
    pub fn ik_approach2_candidates(
        &self,
        target: &HeadTargetApproach2,
    ) -> Result<Solutions<5>, KinematicsError> {
        self.approach2(target, Elbows::Both)
    }

    /// [`Self::ik_approach2_candidates`] of the elbows `elbows` only.
    fn approach2(
        &self,
        target: &HeadTargetApproach2,
        elbows: Elbows,
    ) -> Result<Solutions<5>, KinematicsError> {
        let HeadTargetApproach2 {
            position_m: p,
            x_axis,
        } = *target;
        require_finite(p.as_slice(), "target position")?;
        require_finite(x_axis.as_slice(), "target x_axis")?;
        let norm = x_axis.norm();
        if !(norm > 1e-9 && norm.is_finite()) {
            return Err(KinematicsError::InvalidInput {
                what: "target x_axis is zero",
            });
        }
        let m = x_axis / norm;
        let d_o = self.head_offset();
        let q = p - d_o.x * m;
        let q_horizontal2 = q.x * q.x + q.y * q.y;
        if q_horizontal2 <= SWING_AXIS_TOLERANCE_M * SWING_AXIS_TOLERANCE_M {
            return Err(KinematicsError::Ambiguous {
                reason: "p − a5·m is on the swing axis, where the swing angle is free",
            });
        }
        let q_horizontal = q_horizontal2.sqrt();
        let (sf, cf) = (q.y / q_horizontal, q.x / q_horizontal);
        let phi = q.y.atan2(q.x);
        let (mx, my, mz) = (m.x * cf + m.y * sf, -m.x * sf + m.y * cf, m.z);
        let cos_psi = (mx * mx + mz * mz).sqrt();
        if cos_psi < FREE_PITCH_TOLERANCE {
            return Err(KinematicsError::Ambiguous {
                reason: "X5 is normal to the arm plane (ψ = ±90°), the pitch is free",
            });
        }
        let (theta, psi) = ((-mz).atan2(mx), my.atan2(cos_psi));
        let (st, ct) = (-mz / cos_psi, mx / cos_psi);
        let ahead = (phi, (sf, cf));
        let behind = (phi + PI, (-sf, -cf));
        let branches = [
            (ahead, (theta, (st, ct)), psi),
            (ahead, (half_turned(theta), (-st, -ct)), half_turned(-psi)),
            (behind, (half_turned(-theta), (st, -ct)), -psi),
            (behind, (-theta, (-st, ct)), half_turned(psi)),
        ];
        let mut solutions = Solutions::default();
        let mut failures = Failures::default();
        for ((phi_rad, (sf, cf)), pitch, roll_rad) in branches {
            let (_, (st, ct)) = pitch;
            let z5 = Vector3::new(cf * st, sf * st, ct);
            let wrist = q - d_o.z * z5;
            let Some(radial_m) = in_front_of_swing_axis(&wrist, (sf, cf)) else {
                continue;
            };
            let branch = Branch {
                phi_rad,
                pitch,
                roll_rad,
            };
            let wrist_in_plane = (radial_m, wrist.z);
            self.push_arm_solutions(
                &branch,
                wrist_in_plane,
                (&mut solutions, elbows),
                &mut failures,
            );
        }
        if solutions.is_empty() {
            Err(failures.into_error())
        } else {
            Ok(solutions)
        }
    }

    /// Approach 1 then [`Solutions::select`].
    pub fn ik_approach1(
        &self,
        target: &HeadTargetApproach1,
        seed_rad: &[f64; 5],
        ignore_limits: bool,
    ) -> Result<Approach1Solutions, KinematicsError> {
        require_seed(seed_rad)?;
        self.elbows
            .select((&self.limits, seed_rad, ignore_limits), |elbows| {
                self.approach1(target, elbows)
            })
    }

    /// Approach 2 then [`Solutions::select`].
    pub fn ik_approach2(
        &self,
        target: &HeadTargetApproach2,
        seed_rad: &[f64; 5],
        ignore_limits: bool,
    ) -> Result<Solutions<5>, KinematicsError> {
        require_seed(seed_rad)?;
        self.elbows
            .select((&self.limits, seed_rad, ignore_limits), |elbows| {
                self.approach2(target, elbows)
            })
    }

    /// Square task Jacobian for approach 1, `∂(r, θ_e, z, θ, ψ)/∂q`: the head origin in
    /// cylindrical coordinates (the operator rides in the cab), pitch and roll.
    pub fn task_jacobian_approach1(&self, q_rad: &[f64; 5]) -> Matrix5<f64> {
        self.task_jacobian_approach1_and_head(q_rad).0
    }

    /// [`Self::task_jacobian_approach1`] and the head origin in the base frame, from one pass
    /// over the chain's frames.
    pub(crate) fn task_jacobian_approach1_and_head(
        &self,
        q_rad: &[f64; 5],
    ) -> (Matrix5<f64>, Vector3<f64>) {
        let frames = self.chain.frames(q_rad);
        let geometric = DhChain::jacobian_of_frames(&frames, &Vector3::zeros());
        let head = frames[4].translation.vector;
        let cylindrical_rows = Cylindrical::jacobian_of_point(&head) * geometric.fixed_rows::<3>(0);
        let mut task = Matrix5::zeros();
        task.fixed_rows_mut::<3>(0).copy_from(&cylindrical_rows);
        task.set_row(3, &RowVector5::new(0.0, -1.0, -1.0, -1.0, 0.0));
        task.set_row(4, &RowVector5::new(0.0, 0.0, 0.0, 0.0, 1.0));
        (task, head)
    }

    /// Square task Jacobian for approach 2: rows `(x, y, z)` of the head origin in C0 and the
    /// angular velocity about two unit axes t1, t2 normal to X5 (`t1 ∝ X5 × Z0`, or
    /// `X5 × X0` when X5 is vertical; `t2 = X5 × t1`), which together give `Ẋ5 = ω × X5`.
    pub fn task_jacobian_approach2(&self, q_rad: &[f64; 5]) -> Matrix5<f64> {
        let frames = self.chain.frames(q_rad);
        let geometric = DhChain::jacobian_of_frames(&frames, &Vector3::zeros());
        let x5 = frames[4].rotation * Vector3::x();
        let mut t1 = x5.cross(&Vector3::z());
        if t1.norm() < 1e-6 {
            t1 = x5.cross(&Vector3::x());
        }
        let t1 = t1.normalize();
        let t2 = x5.cross(&t1);
        let angular = geometric.fixed_rows::<3>(3);
        let mut task = Matrix5::zeros();
        task.fixed_rows_mut::<3>(0)
            .copy_from(&geometric.fixed_rows::<3>(0));
        task.set_row(3, &(t1.transpose() * angular));
        task.set_row(4, &(t2.transpose() * angular));
        task
    }
}
