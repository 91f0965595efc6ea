//! The operator's task spaces: coordinates of a pose, and closed-form IK back to joints.
//!
//! Excavator: `[r, θ, z, θ2+θ3+θ4]` of the bucket tip (2.2–2.4). Feller-buncher, approach 1:
//! `[r, θ, z, pitch, roll]` of C5 (2.11–2.12); approach 2: `[x, y, z, azimuth, elevation]` of
//! C5 and of its X5 direction (2.26). Angles are differenced wrapped.

use crate::kinematics::{
    Cylindrical, Excavator, ExcavatorTarget, FellerBuncher, HeadTargetApproach1,
    HeadTargetApproach2, JointLimit, KinematicsError,
};
use crate::trig::sin_cos;
use nalgebra::Vector3;

/// One machine's operator coordinates.
pub trait TaskSpace<const N: usize>: Send + Sync {
    /// The task coordinates of the joint vector `q_rad`.
    fn task_of(&self, q_rad: &[f64; N]) -> Result<[f64; N], KinematicsError>;
    /// The joints that reach `target`, within the limits, nearest `seed_rad`.
    fn joints_for(
        &self,
        target: &[f64; N],
        seed_rad: &[f64; N],
    ) -> Result<[f64; N], KinematicsError>;
    /// `true` for coordinates that are angles (wrapped differences).
    fn is_angle(&self, k: usize) -> bool;
    /// The joint limits.
    fn joint_limits(&self) -> &[JointLimit; N];
}

fn first<const N: usize, const M: usize>(
    solutions: crate::kinematics::Solutions<N, M>,
) -> Result<[f64; N], KinematicsError> {
    solutions
        .first()
        .copied()
        .ok_or(KinematicsError::Ambiguous {
            reason: "no solution",
        })
}

impl TaskSpace<4> for Excavator {
    fn task_of(&self, q: &[f64; 4]) -> Result<[f64; 4], KinematicsError> {
        let pose = self.fk(q)?;
        let c = pose.cylindrical;
        Ok([c.r_m, c.theta_rad, c.z_m, pose.bucket_angle_rad])
    }

    fn joints_for(&self, t: &[f64; 4], seed: &[f64; 4]) -> Result<[f64; 4], KinematicsError> {
        let target = ExcavatorTarget {
            r_m: t[0],
            theta_rad: t[1],
            z_m: t[2],
            bucket_angle_rad: t[3],
        };
        first(self.ik(&target, self.bucket_tip_offset(), seed, false)?)
    }

    fn is_angle(&self, k: usize) -> bool {
        k == 1 || k == 3
    }

    fn joint_limits(&self) -> &[JointLimit; 4] {
        self.limits()
    }
}

/// The feller-buncher commanded by approach 1 (operator in the cab).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Approach1(pub FellerBuncher);

/// The feller-buncher commanded by approach 2 (operator on the ground).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Approach2(pub FellerBuncher);

impl TaskSpace<5> for Approach1 {
    fn task_of(&self, q: &[f64; 5]) -> Result<[f64; 5], KinematicsError> {
        let pose = self.0.fk(q)?;
        let c = pose.cylindrical;
        Ok([c.r_m, c.theta_rad, c.z_m, pose.pitch_rad, pose.roll_rad])
    }

    fn joints_for(&self, t: &[f64; 5], seed: &[f64; 5]) -> Result<[f64; 5], KinematicsError> {
        let position = Cylindrical {
            r_m: t[0],
            theta_rad: t[1],
            z_m: t[2],
        }
        .to_point();
        let target = HeadTargetApproach1 {
            position_m: position,
            pitch_rad: t[3],
            roll_rad: t[4],
        };
        first(self.0.ik_approach1(&target, seed, false)?)
    }

    fn is_angle(&self, k: usize) -> bool {
        k == 1 || k >= 3
    }

    fn joint_limits(&self) -> &[JointLimit; 5] {
        self.0.limits()
    }
}

impl TaskSpace<5> for Approach2 {
    fn task_of(&self, q: &[f64; 5]) -> Result<[f64; 5], KinematicsError> {
        let pose = self.0.fk(q)?;
        let p = pose.head_in_base.translation.vector;
        let x5 = pose.head_in_base.rotation * Vector3::x();
        Ok([
            p.x,
            p.y,
            p.z,
            x5.y.atan2(x5.x),
            x5.z.clamp(-1.0, 1.0).asin(),
        ])
    }

    fn joints_for(&self, t: &[f64; 5], seed: &[f64; 5]) -> Result<[f64; 5], KinematicsError> {
        let (sa, ca) = sin_cos(t[3]);
        let (se, ce) = sin_cos(t[4]);
        let target = HeadTargetApproach2 {
            position_m: Vector3::new(t[0], t[1], t[2]),
            x_axis: Vector3::new(ce * ca, ce * sa, se),
        };
        first(self.0.ik_approach2(&target, seed, false)?)
    }

    fn is_angle(&self, k: usize) -> bool {
        k >= 3
    }

    fn joint_limits(&self) -> &[JointLimit; 5] {
        self.0.limits()
    }
}
