//! The 4-DOF excavator: DH table 2.1, closed-form IK (2.3)–(2.6), task Jacobian.

use super::Cylindrical;
use super::arm_plane::{ArmPlane, Elbows};
use super::dh::DhChain;
use super::error::{KinematicsError, require_finite, require_seed};
use super::solutions::{JointLimit, Solutions};
use nalgebra::{IsometryMatrix3, Matrix4, Point3, Vector3};
use std::f64::consts::FRAC_PI_2;

/// Tolerance on the DH structure of table 2.1, rad or m.
const STRUCTURE_TOLERANCE: f64 = 1e-9;
/// A target closer than this to the swing axis has no defined azimuth, m.
const SWING_AXIS_TOLERANCE_M: f64 = 1e-9;

/// The excavator's IK candidates: at most the two elbows.
pub type ExcavatorSolutions = Solutions<4, 2>;

/// Excavator task coordinates (2.2–2.4): the tool point in cylindrical coordinates and the
/// bucket angle `θ_Z1 = θ2 + θ3 + θ4` about Z1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExcavatorTarget {
    /// Radius of the tool point from the swing axis, m.
    pub r_m: f64,
    /// Azimuth of the tool point, rad.
    pub theta_rad: f64,
    /// Height of the tool point in C0, m.
    pub z_m: f64,
    /// Bucket angle θ2+θ3+θ4, rad.
    pub bucket_angle_rad: f64,
}

/// Forward kinematics of the excavator at one joint vector.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExcavatorPose {
    /// Frame C4 (origin at the bucket tip) in the base frame C0.
    pub tip_in_base: IsometryMatrix3<f64>,
    /// The bucket tip in cylindrical coordinates.
    pub cylindrical: Cylindrical,
    /// θ2+θ3+θ4, rad.
    pub bucket_angle_rad: f64,
}

/// Excavator kinematics: the DH chain of table 2.1 (`d1 = d3 = d4 = 0`, `α1 = π/2`,
/// `α2 = α3 = α4 = 0`; a1, d2, a2, a3, a4 free) and joint limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Excavator {
    chain: DhChain<4>,
    limits: [JointLimit; 4],
    /// The elbows the stick's limits leave possible: the others' candidates are not built
    /// when limits apply (for the CAT 215's stick, −155° to −30°, only the elbow up).
    elbows: Elbows,
}

impl Excavator {
    /// Checks that `chain` has the structure of table 2.1, which the closed form needs.
    pub fn new(chain: DhChain<4>, limits: [JointLimit; 4]) -> Result<Self, &'static str> {
        let [l1, l2, l3, l4] = *chain.links();
        let near = |a: f64, b: f64| (a - b).abs() <= STRUCTURE_TOLERANCE;
        if !near(l1.alpha_rad, FRAC_PI_2) || !near(l1.d_m, 0.0) {
            return Err("joint 1 must have alpha = 90° and d = 0 (table 2.1)");
        }
        if !(near(l2.alpha_rad, 0.0) && near(l3.alpha_rad, 0.0) && near(l4.alpha_rad, 0.0)) {
            return Err("joints 2–4 must have alpha = 0 (table 2.1)");
        }
        if !(near(l3.d_m, 0.0) && near(l4.d_m, 0.0)) {
            return Err("joints 3 and 4 must have d = 0 (table 2.1)");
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
    pub fn chain(&self) -> &DhChain<4> {
        &self.chain
    }

    /// Joint limits.
    pub fn limits(&self) -> &[JointLimit; 4] {
        &self.limits
    }

    /// The bucket tip as a tool offset from the stick end: `(dx, dy) = (a4, 0)` (2.5).
    pub fn bucket_tip_offset(&self) -> [f64; 2] {
        [self.chain.links()[3].a_m, 0.0]
    }

    fn arm_plane(&self) -> ArmPlane {
        let [l1, l2, l3, _] = *self.chain.links();
        ArmPlane {
            a1_m: l1.a_m,
            a2_m: l2.a_m,
            a3_m: l3.a_m,
        }
    }

    /// The tool point `(dx, dy)` from the stick end, in frame C4 (whose origin is a4 ahead of
    /// the stick end).
    fn tool_in_c4(&self, tool_offset_m: [f64; 2]) -> Vector3<f64> {
        Vector3::new(
            tool_offset_m[0] - self.chain.links()[3].a_m,
            tool_offset_m[1],
            0.0,
        )
    }

    /// Forward kinematics of the bucket tip (origin of C4).
    pub fn fk(&self, q_rad: &[f64; 4]) -> Result<ExcavatorPose, KinematicsError> {
        require_finite(q_rad, "joint angles")?;
        let tip_in_base = self.chain.end_in_base(q_rad);
        Ok(ExcavatorPose {
            tip_in_base,
            cylindrical: Cylindrical::from_point(&tip_in_base.translation.vector),
            bucket_angle_rad: q_rad[1] + q_rad[2] + q_rad[3],
        })
    }

    /// The tool point `(dx, dy)` from the stick end (2.5), in the base frame.
    pub fn tool_in_base(&self, q_rad: &[f64; 4], tool_offset_m: [f64; 2]) -> Vector3<f64> {
        (self.chain.end_in_base(q_rad) * Point3::from(self.tool_in_c4(tool_offset_m))).coords
    }

    /// Every geometric solution of (2.6) for a tool point `(dx, dy)` from the stick end
    /// (`bucket_tip_offset()` for the bucket tip), elbow-up first, joint limits not applied:
    /// `r = √(r_e² − d2²)` is the tool's in-plane radius, `θ1 = θ_e + atan2(d2, r)`, and the
    /// arm plane gives θ2, θ3, θ4.
    ///
    /// Errors: `r_e < 0` (behind the swing axis) or `r_e = 0` with `d2 = 0` (on it) are
    /// ambiguous; `r_e < |d2|` or out of the boom–stick annulus is unreachable.
    pub fn ik_candidates(
        &self,
        target: &ExcavatorTarget,
        tool_offset_m: [f64; 2],
    ) -> Result<ExcavatorSolutions, KinematicsError> {
        self.candidates(target, tool_offset_m, Elbows::Both)
    }

    /// [`Self::ik_candidates`] of the elbows `elbows` only.
    fn candidates(
        &self,
        target: &ExcavatorTarget,
        tool_offset_m: [f64; 2],
        elbows: Elbows,
    ) -> Result<ExcavatorSolutions, KinematicsError> {
        let ExcavatorTarget {
            r_m,
            theta_rad,
            z_m,
            bucket_angle_rad,
        } = *target;
        require_finite(&[r_m, theta_rad, z_m, bucket_angle_rad], "target")?;
        require_finite(&tool_offset_m, "tool offset")?;
        if r_m < 0.0 {
            return Err(KinematicsError::Ambiguous {
                reason: "r < 0 is behind the swing axis; (r, θ) and (−r, θ+π) name the same point",
            });
        }
        let d2 = self.chain.links()[1].d_m;
        if d2.abs() <= SWING_AXIS_TOLERANCE_M && r_m <= SWING_AXIS_TOLERANCE_M {
            return Err(KinematicsError::Ambiguous {
                reason: "the target is on the swing axis, where the swing angle is free",
            });
        }
        let plane = self.arm_plane();
        if r_m < d2.abs() - SWING_AXIS_TOLERANCE_M {
            let reach =
                plane.a1_m + plane.a2_m + plane.a3_m + tool_offset_m[0].hypot(tool_offset_m[1]);
            return Err(KinematicsError::Unreachable {
                quantity: "radius from the swing axis (the boom is offset by d2)",
                value_m: r_m,
                min_m: d2.abs(),
                max_m: reach.hypot(d2),
            });
        }
        let radial_m = (r_m * r_m - d2 * d2).max(0.0).sqrt();
        let theta1 = theta_rad + d2.atan2(radial_m);
        let mut solutions = Solutions::default();
        let triangle = plane.triangle(
            radial_m,
            z_m,
            (bucket_angle_rad, crate::trig::sin_cos(bucket_angle_rad)),
            tool_offset_m,
        )?;
        triangle.each_elbow(elbows, |[t2, t3, t4]| solutions.push([theta1, t2, t3, t4]));
        Ok(solutions)
    }

    /// [`Self::ik_candidates`] then [`Solutions::select`]: candidates within the limits
    /// (all, with `ignore_limits`), nearest to `seed_rad` first.
    pub fn ik(
        &self,
        target: &ExcavatorTarget,
        tool_offset_m: [f64; 2],
        seed_rad: &[f64; 4],
        ignore_limits: bool,
    ) -> Result<ExcavatorSolutions, KinematicsError> {
        require_seed(seed_rad)?;
        self.elbows
            .select((&self.limits, seed_rad, ignore_limits), |elbows| {
                self.candidates(target, tool_offset_m, elbows)
            })
    }

    /// The square task Jacobian `∂(r, θ, z, θ_Z1)/∂q` of the tool point `(dx, dy)` from the
    /// stick end, rows in m/rad, rad/rad, m/rad, rad/rad: the coordinates the operator commands.
    pub fn task_jacobian(&self, q_rad: &[f64; 4], tool_offset_m: [f64; 2]) -> Matrix4<f64> {
        self.task_jacobian_and_tool(q_rad, tool_offset_m).0
    }

    /// [`Self::task_jacobian`] and the tool point in the base frame, from one pass over the
    /// chain's frames.
    pub(crate) fn task_jacobian_and_tool(
        &self,
        q_rad: &[f64; 4],
        tool_offset_m: [f64; 2],
    ) -> (Matrix4<f64>, Vector3<f64>) {
        let tool_in_c4 = self.tool_in_c4(tool_offset_m);
        let frames = self.chain.frames(q_rad);
        let geometric = DhChain::jacobian_of_frames(&frames, &tool_in_c4);
        let tool = (frames[3] * Point3::from(tool_in_c4)).coords;
        let cylindrical_rows = Cylindrical::jacobian_of_point(&tool) * geometric.fixed_rows::<3>(0);
        let mut task = Matrix4::zeros();
        task.fixed_rows_mut::<3>(0).copy_from(&cylindrical_rows);
        task.set_row(3, &nalgebra::RowVector4::new(0.0, 1.0, 1.0, 1.0));
        (task, tool)
    }
}
