//! Endpoint force from pressures (6.6): a known tool force turned into cylinder pressures
//! through the geometric Jacobian and the linkages comes back in the operator's coordinates;
//! saturation per tables 6.8 / 6.10; a singular Jacobian degrades to a damped, flagged,
//! bounded answer; the dynamic model removes the free-motion error of the static one.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use control_core::dynamics::{
    ExcavatorGravity, FellerBuncherGravity, JointMotion, LoadModel, Parameterised, RigidBody,
};
use control_core::estimation::{ForceError, ForceEstimator};
use control_core::kinematics::{Excavator, OperatorJacobian};
use control_core::machine::{Actuator, LinkInertia, Machine};
use hydrotwin_tests::{excavator, excavator_machine, feller_buncher, feller_buncher_machine};
use nalgebra::{SMatrix, SVector, Vector3};

const ROD_PRESSURE_PA: f64 = 2.0e6;

fn links<const N: usize>(machine: &Machine) -> [LinkInertia; N] {
    <[LinkInertia; N]>::try_from(machine.links.clone()).unwrap()
}

fn static_excavator() -> ForceEstimator<4, Excavator> {
    let (arm, machine) = (excavator(), excavator_machine());
    let p = ExcavatorGravity::parameters(arm.chain(), &links::<4>(&machine));
    ForceEstimator::new(
        &machine,
        arm,
        Box::new(Parameterised {
            model: ExcavatorGravity,
            parameters: p,
        }),
    )
    .unwrap()
}

/// Pressures that make each actuator deliver `torques`: the rod side at 2 MPa, the head side
/// from `τ = n·(p_h·A_h − p_r·A_r)·dl/dθ`; for the swing motor port B at 2 MPa.
fn pressures_for<const N: usize>(
    machine: &Machine,
    q: &[f64; N],
    torques: &[f64; N],
) -> [[f64; 2]; N] {
    std::array::from_fn(|j| match &machine.actuators[j] {
        Actuator::SwingMotor {
            displacement_m3_per_rad,
            gear_ratio,
        } => [
            ROD_PRESSURE_PA + torques[j] / (displacement_m3_per_rad * gear_ratio),
            ROD_PRESSURE_PA,
        ],
        Actuator::Cylinder { cylinder, linkage } => {
            let arm = linkage.geometry(q[j]).unwrap().dl_dtheta_m_per_rad;
            let per_cylinder = torques[j] / arm / f64::from(cylinder.count);
            [
                (per_cylinder + ROD_PRESSURE_PA * cylinder.rod_area_m2) / cylinder.head_area_m2,
                ROD_PRESSURE_PA,
            ]
        }
    })
}

fn add<const N: usize>(a: [f64; N], b: SVector<f64, N>) -> [f64; N] {
    std::array::from_fn(|i| a[i] + b[i])
}

#[test]
fn a_cartesian_tip_force_comes_back_in_operator_coordinates() {
    let (arm, machine) = (excavator(), excavator_machine());
    let estimator = static_excavator();
    let q = [0.4, 0.45, -1.7, -0.8];
    let gravity = control_core::dynamics::gravity_torques(arm.chain(), &links::<4>(&machine), &q);
    let geometric = arm.chain().jacobian(&q, &Vector3::zeros());
    let tip = arm.fk(&q).unwrap().tip_in_base.translation.vector;
    let radial = Vector3::new(tip.x, tip.y, 0.0).normalize();
    let tangential = Vector3::z().cross(&radial);
    // Pushing down with 20 kN, out with 8 kN and sideways with 5 kN at the tip.
    for (cartesian, expected) in [
        (Vector3::new(0.0, 0.0, -20e3), [0.0, 0.0, -20e3, 0.0]),
        (radial * 8e3, [8e3, 0.0, 0.0, 0.0]),
        (tangential * 5e3, [0.0, 5e3, 0.0, 0.0]),
    ] {
        let mut wrench = SVector::<f64, 6>::zeros();
        wrench.fixed_rows_mut::<3>(0).copy_from(&cartesian);
        let torques = add(gravity, geometric.transpose() * wrench);
        let pressures = pressures_for(&machine, &q, &torques);
        let estimate = estimator
            .estimate(&JointMotion::at_rest(q), &pressures)
            .unwrap();
        for (got, want) in estimate.force.iter().zip(expected) {
            assert!(
                (got - want).abs() < 1e-6 * 20e3,
                "{cartesian}: {:?} vs {expected:?}",
                estimate.force
            );
        }
        assert!(!estimate.flags.damped && !estimate.flags.saturated);
        assert!(estimate.condition.is_finite() && estimate.condition > 1.0);
    }
}

#[test]
fn feller_buncher_force_round_trips_through_pressures() {
    let (arm, machine) = (feller_buncher(), feller_buncher_machine());
    let p = FellerBuncherGravity::parameters(arm.chain(), &links::<5>(&machine)).unwrap();
    let estimator = ForceEstimator::new(
        &machine,
        arm,
        Box::new(Parameterised {
            model: FellerBuncherGravity,
            parameters: p,
        }),
    )
    .unwrap();
    let q = [0.2, 0.5, -1.6, 1.1, 0.1];
    let wanted = SVector::<f64, 5>::from([6e3, -3e3, 12e3, 9e3, -4e3]);
    let torques = add(
        estimator_model_torques(&estimator_model(&machine), &q),
        arm.operator_jacobian(&q).transpose() * wanted,
    );
    let estimate = estimator
        .estimate(
            &JointMotion::at_rest(q),
            &pressures_for(&machine, &q, &torques),
        )
        .unwrap();
    for (got, want) in estimate.force.iter().zip(wanted.iter()) {
        assert!(
            (got - want).abs() < 1e-6 * wanted.norm(),
            "{:?} vs {wanted}",
            estimate.force
        );
    }
}

fn estimator_model(machine: &Machine) -> RigidBody<5> {
    RigidBody::from_links(*feller_buncher().chain(), &links::<5>(machine))
}

fn estimator_model_torques(model: &RigidBody<5>, q: &[f64; 5]) -> [f64; 5] {
    model.torques(&JointMotion::at_rest(*q))
}

#[test]
fn forces_beyond_tables_6_8_and_6_10_are_saturated() {
    let (arm, machine) = (excavator(), excavator_machine());
    let estimator = static_excavator();
    assert_eq!(estimator.saturation(), &[50e3, 50e3, 50e3, 40e3]);
    let q = [0.0, 0.45, -1.7, -0.8];
    let wanted = SVector::<f64, 4>::from([0.0, 0.0, -80e3, 10e3]);
    let gravity = control_core::dynamics::gravity_torques(arm.chain(), &links::<4>(&machine), &q);
    let torques = add(gravity, arm.operator_jacobian(&q).transpose() * wanted);
    let estimate = estimator
        .estimate(
            &JointMotion::at_rest(q),
            &pressures_for(&machine, &q, &torques),
        )
        .unwrap();
    assert!(estimate.flags.saturated);
    assert!(
        (estimate.force[2] + 50e3).abs() < 1e-9
            && (estimate.unsaturated_force[2] + 80e3).abs() < 1e-3
    );
    assert!(
        (estimate.force[3] - 10e3).abs() < 1e-3,
        "unsaturated components pass through"
    );
}

/// An arm whose operator Jacobian is singular at q2 = 0 (two rows become equal).
struct Degenerate;

impl OperatorJacobian<4> for Degenerate {
    fn operator_jacobian(&self, q: &[f64; 4]) -> SMatrix<f64, 4, 4> {
        let mut j = SMatrix::<f64, 4, 4>::identity() * 3.0;
        j[(1, 0)] = 3.0;
        j[(1, 1)] = 3.0 * q[1].abs().min(1.0);
        j[(1, 2)] = 0.0;
        j
    }
}

#[test]
fn a_singular_jacobian_is_damped_flagged_and_bounded() {
    let machine = excavator_machine();
    let zero = Box::new(Parameterised {
        model: ExcavatorGravity,
        parameters: SVector::<f64, 6>::zeros(),
    });
    let estimator = ForceEstimator::new(&machine, Degenerate, zero).unwrap();
    let pressures = [[5e6, 2e6], [12e6, 2e6], [9e6, 2e6], [7e6, 2e6]];
    // Approach q2 = 0 geometrically (each step 2.3 % closer), then land on it.
    let sweep = (0..=1000)
        .map(|k| 0.5 * 10f64.powf(-f64::from(k) / 100.0))
        .chain([0.0]);
    let mut previous: Option<[f64; 4]> = None;
    let mut damped_seen = false;
    for q2 in sweep {
        let estimate = estimator
            .estimate(&JointMotion::at_rest([0.0, q2, -1.0, -0.5]), &pressures)
            .unwrap();
        assert!(estimate.force.iter().all(|f| f.is_finite()));
        assert!(
            estimate.unsaturated_force.iter().all(|f| f.abs() < 1e9),
            "bounded: {:?}",
            estimate.unsaturated_force
        );
        damped_seen |= estimate.flags.damped;
        assert_eq!(
            estimate.flags.damped,
            estimate.condition > 1e3,
            "flagged exactly beyond the limit"
        );
        if let Some(before) = previous {
            let jump = before
                .iter()
                .zip(&estimate.force)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(
                jump < 5e3,
                "continuous: {jump} N between steps at q2 = {q2}"
            );
        }
        previous = Some(estimate.force);
    }
    assert!(damped_seen);
}

#[test]
fn non_finite_inputs_and_joints_outside_the_linkage_are_errors() {
    let estimator = static_excavator();
    let pressures = [[5e6, 2e6]; 4];
    let bad = estimator.estimate(
        &JointMotion::at_rest([0.0, f64::NAN, -1.7, -0.8]),
        &pressures,
    );
    assert_eq!(bad.unwrap_err(), ForceError::NonFinite);
    let mut nan_pressure = pressures;
    nan_pressure[2][1] = f64::INFINITY;
    assert_eq!(
        estimator
            .estimate(&JointMotion::at_rest([0.0, 0.4, -1.7, -0.8]), &nan_pressure)
            .unwrap_err(),
        ForceError::NonFinite
    );
    // Stick straight in line with the boom: the stick's two-bar is at its dead centre.
    let dead = estimator
        .estimate(&JointMotion::at_rest([0.0, 0.4, 0.0, -0.8]), &pressures)
        .unwrap_err();
    assert!(
        matches!(dead, ForceError::Linkage { joint_index: 2, .. }),
        "{dead:?}"
    );
}

#[test]
fn the_dynamic_model_removes_the_free_motion_error_of_the_static_one() {
    let (arm, machine) = (excavator(), excavator_machine());
    let body = RigidBody::from_links(*arm.chain(), &links::<4>(&machine));
    let dynamic = ForceEstimator::new(&machine, arm, Box::new(body.clone())).unwrap();
    let statics = static_excavator();
    // Free motion (no contact): swinging and lifting briskly.
    let motion = JointMotion {
        q_rad: [0.3, 0.4, -1.6, -0.7],
        qd_rad_per_s: [0.6, 0.3, -0.4, 0.8],
        qdd_rad_per_s2: [1.5, -1.0, 2.0, 3.0],
    };
    let torques = <RigidBody<4> as LoadModel<4>>::torques(&body, &motion);
    let pressures = pressures_for(&machine, &motion.q_rad, &torques.into());
    let with_dynamics = dynamic.estimate(&motion, &pressures).unwrap();
    let static_only = statics.estimate(&motion, &pressures).unwrap();
    let norm = |f: &[f64; 4]| f.iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!(
        norm(&with_dynamics.force) < 1e-6,
        "dynamic model: {:?}",
        with_dynamics.force
    );
    assert!(
        norm(&static_only.force) > 1e3,
        "the static model sees {:?} N of phantom force",
        static_only.force
    );
}
