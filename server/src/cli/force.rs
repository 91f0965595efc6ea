//! `hydrotwin force`: the endpoint force at given joint angles and cylinder pressures, with
//! the static model of the description (thesis 6.1, 6.6).

use super::{Failure, MachineArg, joints, load};
use control_core::arm::{ArmJob, ArmKind};
use control_core::dynamics::{FreeMotion, JointMotion, LoadModel};
use control_core::estimation::{ForceError, ForceEstimator};
use control_core::kinematics::OperatorJacobian;
use control_core::machine::Machine;
use serde_json::{Value, json};

#[derive(Debug, clap::Args)]
pub(super) struct ForceArgs {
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
    /// Pressures in Pa, two per joint: head,rod of each cylinder (ports A,B of the swing
    /// motor), in joint order: ph1,pr1,ph2,pr2,…
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        required = true
    )]
    pressures: Vec<f64>,
}

pub(super) fn run(args: ForceArgs) -> Result<Value, Failure> {
    let machine = load(&args.machine)?;
    machine.on_arm(Estimate(&args))
}

/// The static estimate (6.5–6.9) on a machine's arm at the given joints and pressures.
struct Estimate<'a>(&'a ForceArgs);

impl ArmJob for Estimate<'_> {
    type Output = Result<Value, Failure>;

    fn run<const N: usize, A: ArmKind<N>>(self, machine: &Machine, arm: A) -> Self::Output {
        let model = arm
            .free_motion(machine, FreeMotion::Static, None)
            .ok_or_else(|| {
                Failure::input(
                    "machine_description",
                    "no static model (6.5–6.9) from its links: one per joint expected, and \
                     for the feller-buncher its fifth in the regressor's form (cy5 = 0)",
                )
            })?;
        estimate::<N, _>(machine, arm, model, self.0)
    }
}

fn estimate<const N: usize, A: OperatorJacobian<N>>(
    machine: &Machine,
    arm: A,
    model: Box<dyn LoadModel<N>>,
    args: &ForceArgs,
) -> Result<Value, Failure> {
    let q = joints::<N>(machine, &args.joints, "--joints")?;
    if args.pressures.len() != 2 * N {
        return Err(Failure::usage(format!(
            "--pressures needs {} values for {} (head and rod per joint), got {}",
            2 * N,
            machine.id,
            args.pressures.len()
        )));
    }
    let pressures: [[f64; 2]; N] =
        std::array::from_fn(|j| [args.pressures[2 * j], args.pressures[2 * j + 1]]);
    let estimator = ForceEstimator::new(machine, arm, model).ok_or_else(|| {
        Failure::input(
            "machine_description",
            "the axis map must give every task coordinate an axis",
        )
    })?;
    let estimate = estimator
        .estimate(&JointMotion::at_rest(q), &pressures)
        .map_err(|e| {
            let kind = match e {
                ForceError::NonFinite => "invalid_input",
                ForceError::Linkage { .. } => "linkage",
            };
            let message = match e {
                ForceError::Linkage {
                    joint_index,
                    source,
                } => {
                    format!(
                        "joint {:?}: {source}",
                        machine
                            .joints
                            .get(joint_index)
                            .map_or("?", |j| j.name.as_str())
                    )
                }
                ForceError::NonFinite => e.to_string(),
            };
            Failure {
                code: 3,
                kind,
                message,
            }
        })?;
    let coordinates: Vec<&str> = machine
        .task_coordinates()
        .iter()
        .map(|c| c.name())
        .collect();
    Ok(json!({
        "cylinder_forces": estimate.cylinder_forces.as_slice(),
        "torques": estimate.joint_torques_nm.as_slice(),
        "gravity": estimate.model_torques_nm.as_slice(),
        "force": estimate.force.as_slice(),
        "condition": if estimate.condition.is_finite() { json!(estimate.condition) } else { json!(null) },
        "coordinates": coordinates,
        "unsaturated_force": estimate.unsaturated_force.as_slice(),
        "flags": {"damped": estimate.flags.damped, "saturated": estimate.flags.saturated},
    }))
}
