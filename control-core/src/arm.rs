//! The one place a machine's runtime [`Arm`] becomes types.
//!
//! Everything that needs the arm's joint count `N` at compile time — its kinematics, the task
//! space resolved motion runs in, its free-motion models — is an [`ArmJob`], run by
//! [`Machine::on_arm`] with the arm as an [`ArmKind`]. Nothing else matches on the arm for
//! that (what differs in form between the arms, such as their IK targets, stays theirs).

use crate::controller::{Approach1, TaskSpace};
use crate::dynamics::{FreeMotion, LoadModel};
use crate::kinematics::{
    Cylindrical, DhChain, DhLink, Excavator, FellerBuncher, KinematicsError, OperatorJacobian,
};
use crate::machine::{Arm, Machine};
use nalgebra::IsometryMatrix3;

/// What each arm is, at its joint count `N`.
pub trait ArmKind<const N: usize>: OperatorJacobian<N> + Copy + Send + Sync + 'static {
    /// The task space of resolved motion: the excavator's `[r, θ, z, bucket angle]`
    /// (2.2–2.4), approach 1's `[r, θ, z, pitch, roll]` for the feller-buncher (2.11–2.12).
    type Task: TaskSpace<N> + Copy + Send + Sync + 'static;

    /// Its task space.
    fn task(&self) -> Self::Task;

    /// Its DH chain (tables 2.1, 2.2).
    fn chain(&self) -> &DhChain<N>;

    /// The tool frame (the bucket tip's C4, the felling head's C5) in C0 and its origin in
    /// cylindrical coordinates.
    fn tool_pose(
        &self,
        q_rad: &[f64; N],
    ) -> Result<(IsometryMatrix3<f64>, Cylindrical), KinematicsError>;

    /// The free-motion model `kind` of `machine` on this arm, from the machine file's
    /// parameters or `identified` ones; `None` when they do not fit
    /// ([`FreeMotion::excavator_with`], [`FreeMotion::feller_buncher_with`]).
    fn free_motion(
        &self,
        machine: &Machine,
        kind: FreeMotion,
        identified: Option<&[f64]>,
    ) -> Option<Box<dyn LoadModel<N>>>;
}

impl ArmKind<4> for Excavator {
    type Task = Excavator;

    fn task(&self) -> Excavator {
        *self
    }

    fn chain(&self) -> &DhChain<4> {
        Excavator::chain(self)
    }

    fn tool_pose(
        &self,
        q_rad: &[f64; 4],
    ) -> Result<(IsometryMatrix3<f64>, Cylindrical), KinematicsError> {
        self.fk(q_rad).map(|p| (p.tip_in_base, p.cylindrical))
    }

    fn free_motion(
        &self,
        machine: &Machine,
        kind: FreeMotion,
        identified: Option<&[f64]>,
    ) -> Option<Box<dyn LoadModel<4>>> {
        kind.excavator_with(machine, self, identified)
    }
}

impl ArmKind<5> for FellerBuncher {
    type Task = Approach1;

    fn task(&self) -> Approach1 {
        Approach1(*self)
    }

    fn chain(&self) -> &DhChain<5> {
        FellerBuncher::chain(self)
    }

    fn tool_pose(
        &self,
        q_rad: &[f64; 5],
    ) -> Result<(IsometryMatrix3<f64>, Cylindrical), KinematicsError> {
        self.fk(q_rad).map(|p| (p.head_in_base, p.cylindrical))
    }

    fn free_motion(
        &self,
        machine: &Machine,
        kind: FreeMotion,
        identified: Option<&[f64]>,
    ) -> Option<Box<dyn LoadModel<5>>> {
        kind.feller_buncher_with(machine, self, identified)
    }
}

/// Something done with a machine's arm at its joint count.
pub trait ArmJob {
    /// What it gives.
    type Output;

    /// Does it with `machine`'s `arm`.
    fn run<const N: usize, A: ArmKind<N>>(self, machine: &Machine, arm: A) -> Self::Output;
}

impl Arm {
    /// Radius of the tool's contact sphere, m: the bucket tip's 0.1, the felling head's 0.4.
    pub fn tool_radius_m(&self) -> f64 {
        match self {
            Arm::Excavator(_) => 0.1,
            Arm::FellerBuncher(_) => 0.4,
        }
    }

    /// The DH links of its chain, base to tool.
    pub fn links(&self) -> &[DhLink] {
        match self {
            Arm::Excavator(a) => a.chain().links(),
            Arm::FellerBuncher(a) => a.chain().links(),
        }
    }
}

impl Machine {
    /// Runs `job` with this machine's arm as its [`ArmKind`].
    pub fn on_arm<J: ArmJob>(&self, job: J) -> J::Output {
        match self.arm {
            Arm::Excavator(arm) => job.run(self, arm),
            Arm::FellerBuncher(arm) => job.run(self, arm),
        }
    }
}
