//! `hydrotwin force`: the endpoint force at given joint angles and cylinder pressures, with
//! the static model of the description (thesis 6.1, 6.6).

use super::{Failure, MachineArg, joints, load};
use control_core::dynamics::{
    ExcavatorGravity, FellerBuncherGravity, JointMotion, LoadModel, Parameterised,
};
use control_core::estimation::{ForceError, ForceEstimator};
use control_core::kinematics::OperatorJacobian;
use control_core::machine::{Arm, LinkInertia, Machine};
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
    match machine.arm {
        Arm::Excavator(arm) => {
            let links = links::<4>(&machine)?;
            let model = Parameterised {
                model: ExcavatorGravity,
                parameters: ExcavatorGravity::parameters(arm.chain(), &links),
            };
            estimate::<4, _>(&machine, arm, Box::new(model), &args)
        }
        Arm::FellerBuncher(arm) => {
            let links = links::<5>(&machine)?;
            let parameters = FellerBuncherGravity::parameters(arm.chain(), &links)
                .map_err(|e| Failure::input("machine_description", e.to_string()))?;
            estimate::<5, _>(
                &machine,
                arm,
                Box::new(Parameterised {
                    model: FellerBuncherGravity,
                    parameters,
                }),
                &args,
            )
        }
    }
}

pub(super) fn links<const N: usize>(machine: &Machine) -> Result<[LinkInertia; N], Failure> {
    <[LinkInertia; N]>::try_from(machine.links.clone())
        .map_err(|_| Failure::input("machine_description", "one link per joint expected"))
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
