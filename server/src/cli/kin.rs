//! `hydrotwin kin fk|ik`: forward and inverse kinematics of a machine description.

use super::{Failure, MachineArg, joints, load};
use clap::{Args, Subcommand};
use control_core::arm::{ArmJob, ArmKind};
use control_core::kinematics::{
    ExcavatorTarget, HeadTargetApproach1, HeadTargetApproach2, KinematicsError, Solutions,
};
use control_core::machine::{Arm, Machine};
use nalgebra::{IsometryMatrix3, Vector3};
use serde::Deserialize;
use serde_json::{Value, json};

#[derive(Debug, Subcommand)]
pub(super) enum KinCommand {
    /// Forward kinematics: the tool frame (excavator bucket tip, feller-buncher C5) in C0.
    Fk(FkArgs),
    /// Closed-form inverse kinematics: every valid solution, the selected one first.
    Ik(IkArgs),
}

#[derive(Debug, Args)]
pub(super) struct FkArgs {
    #[command(flatten)]
    machine: MachineArg,
    /// Joint angles q1,q2,… in radians.
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        required = true
    )]
    joints: Vec<f64>,
}

#[derive(Debug, Args)]
pub(super) struct IkArgs {
    #[command(flatten)]
    machine: MachineArg,
    /// Target as JSON. Excavator: {"r","theta","z","bucket_angle"[,"tool_offset":[dx,dy]]};
    /// feller-buncher approach 1: {"position":[x,y,z],"pitch","roll"}; approach 2:
    /// {"position":[x,y,z],"x_axis":[m1,m2,m3]}. Metres and radians.
    #[arg(long)]
    target: String,
    /// Feller-buncher IK approach (thesis 2.3.1 or 2.3.2); default 1.
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=2))]
    approach: Option<u8>,
    /// Current joints q1,q2,… (radians): the selector prefers the nearest solution.
    /// Default: the machine's home pose.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    seed: Option<Vec<f64>>,
    /// Return solutions outside the joint limits too.
    #[arg(long)]
    ignore_limits: bool,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ExcavatorTargetJson {
    r: f64,
    theta: f64,
    z: f64,
    bucket_angle: f64,
    tool_offset: Option<[f64; 2]>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Approach1Json {
    position: [f64; 3],
    pitch: f64,
    roll: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Approach2Json {
    position: [f64; 3],
    x_axis: [f64; 3],
}

pub(super) fn run(command: KinCommand) -> Result<Value, Failure> {
    match command {
        KinCommand::Fk(args) => fk(args),
        KinCommand::Ik(args) => ik(args),
    }
}

/// Exit 3 with the error's kind; joint indices are named after the machine's joints.
fn kinematic(machine: &Machine, error: KinematicsError) -> Failure {
    let mut message = error.to_string();
    if let KinematicsError::JointLimits { joint_index, .. } = error
        && let Some(joint) = machine.joints.get(joint_index)
    {
        message = message.replacen(
            &format!("joint {joint_index}"),
            &format!("joint {:?}", joint.name),
            1,
        );
    }
    Failure {
        code: 3,
        kind: error.kind(),
        message,
    }
}

fn target<'a, T: Deserialize<'a>>(text: &'a str, shape: &str) -> Result<T, Failure> {
    serde_json::from_str(text)
        .map_err(|e| Failure::usage(format!("--target: {e}; expected {shape}")))
}

fn tool_json(tool_in_base: &IsometryMatrix3<f64>) -> Value {
    let r = tool_in_base.rotation.matrix();
    let t = tool_in_base.translation.vector;
    json!({
        "position": [t.x, t.y, t.z],
        "rotation": (0..3).map(|i| [r[(i, 0)], r[(i, 1)], r[(i, 2)]]).collect::<Vec<_>>(),
    })
}

fn fk(args: FkArgs) -> Result<Value, Failure> {
    let machine = load(&args.machine)?;
    machine.on_arm(Fk(&args.joints))
}

/// The tool's pose at the given joints, on a machine's arm.
struct Fk<'a>(&'a [f64]);

impl ArmJob for Fk<'_> {
    type Output = Result<Value, Failure>;

    fn run<const N: usize, A: ArmKind<N>>(self, machine: &Machine, arm: A) -> Self::Output {
        let q = joints::<N>(machine, self.0, "--joints")?;
        let (tool, cylindrical) = arm.tool_pose(&q).map_err(|e| kinematic(machine, e))?;
        Ok(json!({
            "tool": tool_json(&tool),
            "cylindrical": {"r": cylindrical.r_m, "theta": cylindrical.theta_rad, "z": cylindrical.z_m},
        }))
    }
}

fn solutions_json<const N: usize, const M: usize>(solutions: &Solutions<N, M>) -> Value {
    json!({"solutions": solutions.as_slice().iter().map(|q| json!({"joints": q.as_slice()})).collect::<Vec<_>>()})
}

fn ik(args: IkArgs) -> Result<Value, Failure> {
    let machine = load(&args.machine)?;
    let home = machine.home_rad();
    let seed = args.seed.as_deref().unwrap_or(&home);
    match machine.arm {
        Arm::Excavator(arm) => {
            if args.approach.is_some() {
                return Err(Failure::usage(
                    "--approach applies to the feller-buncher only",
                ));
            }
            let t: ExcavatorTargetJson = target(
                &args.target,
                r#"{"r","theta","z","bucket_angle"[,"tool_offset":[dx,dy]]}"#,
            )?;
            let seed = joints::<4>(&machine, seed, "--seed")?;
            let goal = ExcavatorTarget {
                r_m: t.r,
                theta_rad: t.theta,
                z_m: t.z,
                bucket_angle_rad: t.bucket_angle,
            };
            let tool = t.tool_offset.unwrap_or(arm.bucket_tip_offset());
            let solutions = arm
                .ik(&goal, tool, &seed, args.ignore_limits)
                .map_err(|e| kinematic(&machine, e))?;
            Ok(solutions_json(&solutions))
        }
        Arm::FellerBuncher(arm) => {
            let seed = joints::<5>(&machine, seed, "--seed")?;
            let solutions = match args.approach.unwrap_or(1) {
                1 => {
                    let t: Approach1Json =
                        target(&args.target, r#"{"position":[x,y,z],"pitch","roll"}"#)?;
                    let goal = HeadTargetApproach1 {
                        position_m: Vector3::from(t.position),
                        pitch_rad: t.pitch,
                        roll_rad: t.roll,
                    };
                    arm.ik_approach1(&goal, &seed, args.ignore_limits)
                        .map(|s| solutions_json(&s))
                }
                _ => {
                    let t: Approach2Json =
                        target(&args.target, r#"{"position":[x,y,z],"x_axis":[m1,m2,m3]}"#)?;
                    let goal = HeadTargetApproach2 {
                        position_m: Vector3::from(t.position),
                        x_axis: Vector3::from(t.x_axis),
                    };
                    arm.ik_approach2(&goal, &seed, args.ignore_limits)
                        .map(|s| solutions_json(&s))
                }
            }
            .map_err(|e| kinematic(&machine, e))?;
            Ok(solutions)
        }
    }
}
