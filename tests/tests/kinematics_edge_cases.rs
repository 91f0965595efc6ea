//! Edge cases of the closed-form IK: each typed error with its numbers, never NaN, never a
//! panic, and the boundary of the workspace answered exactly.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test and bench code: a panic is the failure report"
)]

use control_core::kinematics::{
    ExcavatorTarget, HeadTargetApproach1, HeadTargetApproach2, KinematicsError,
};
use hydrotwin_tests::{excavator, feller_buncher};
use nalgebra::Vector3;

fn excavator_target(r: f64, theta: f64, z: f64, bucket: f64) -> ExcavatorTarget {
    ExcavatorTarget {
        r_m: r,
        theta_rad: theta,
        z_m: z,
        bucket_angle_rad: bucket,
    }
}

const EXCAVATOR_SEED: [f64; 4] = [0.0, 0.44, -1.75, -0.7];
const FB_SEED: [f64; 5] = [0.0, 0.52, -1.66, 1.13, 0.0];

#[test]
fn excavator_non_finite_input_is_invalid() {
    let arm = excavator();
    let tip = arm.bucket_tip_offset();
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        assert!(matches!(
            arm.fk(&[0.0, bad, 0.0, 0.0]),
            Err(KinematicsError::InvalidInput { .. })
        ));
        let t = excavator_target(5.0, bad, 0.0, -1.0);
        assert!(matches!(
            arm.ik(&t, tip, &EXCAVATOR_SEED, false),
            Err(KinematicsError::InvalidInput { .. })
        ));
        let t = excavator_target(5.0, 0.0, 0.0, -1.0);
        assert!(matches!(
            arm.ik(&t, [bad, 0.0], &EXCAVATOR_SEED, false),
            Err(KinematicsError::InvalidInput { .. })
        ));
        assert!(matches!(
            arm.ik(&t, tip, &[bad, 0.0, 0.0, 0.0], false),
            Err(KinematicsError::InvalidInput { .. })
        ));
    }
}

#[test]
fn excavator_behind_the_swing_axis_is_ambiguous() {
    let arm = excavator();
    let error = arm.ik(
        &excavator_target(-0.5, 0.0, 0.0, -1.0),
        arm.bucket_tip_offset(),
        &EXCAVATOR_SEED,
        true,
    );
    assert_eq!(error.unwrap_err().kind(), "ambiguous");
}

#[test]
fn excavator_inside_the_boom_offset_is_unreachable_with_numbers() {
    let arm = excavator();
    let d2 = arm.chain().links()[1].d_m;
    assert!(
        d2 > 0.0,
        "the excavator exercises a non-zero boom offset d2"
    );
    let error = arm.ik(
        &excavator_target(0.1, 0.0, 0.0, -1.0),
        arm.bucket_tip_offset(),
        &EXCAVATOR_SEED,
        true,
    );
    match error {
        Err(KinematicsError::Unreachable { value_m, min_m, .. }) => {
            assert_eq!(value_m, 0.1);
            assert_eq!(min_m, d2);
        }
        other => panic!("expected unreachable, got {other:?}"),
    }
}

#[test]
fn excavator_beyond_full_reach_is_unreachable_and_full_reach_is_exact() {
    let arm = excavator();
    let [l1, l2, l3, l4] = *arm.chain().links();
    let error = arm.ik(
        &excavator_target(20.0, 0.0, 0.0, 0.0),
        arm.bucket_tip_offset(),
        &EXCAVATOR_SEED,
        true,
    );
    match error {
        Err(KinematicsError::Unreachable { value_m, max_m, .. }) => assert!(value_m > max_m),
        other => panic!("expected unreachable, got {other:?}"),
    }
    // Boom, stick and bucket in one horizontal line: the outer edge of the workspace.
    let reach = (l1.a_m + l2.a_m + l3.a_m + l4.a_m).hypot(l2.d_m);
    let solutions = arm
        .ik(
            &excavator_target(reach, 0.4, 0.0, 0.0),
            arm.bucket_tip_offset(),
            &EXCAVATOR_SEED,
            true,
        )
        .unwrap();
    for q in solutions.as_slice() {
        let pose = arm.fk(q).unwrap();
        assert!((pose.cylindrical.r_m - reach).abs() < 1e-9 && pose.cylindrical.z_m.abs() < 1e-9);
        assert!(q[2].abs() < 1e-6, "stick straight: {q:?}");
    }
}

#[test]
fn excavator_reachable_only_outside_limits_reports_the_joint() {
    let arm = excavator();
    // A pose with the stick bent the wrong way (θ3 > 0): reachable, but outside the limits.
    let q = [0.0, -0.2, 0.6, 0.3];
    let pose = arm.fk(&q).unwrap();
    let target = excavator_target(
        pose.cylindrical.r_m,
        pose.cylindrical.theta_rad,
        pose.cylindrical.z_m,
        pose.bucket_angle_rad,
    );
    match arm.ik(&target, arm.bucket_tip_offset(), &EXCAVATOR_SEED, false) {
        Err(KinematicsError::JointLimits {
            joint_index,
            value_rad,
            min_rad,
            max_rad,
        }) => {
            assert!(
                value_rad < min_rad || value_rad > max_rad,
                "{value_rad} within {min_rad}..{max_rad}"
            );
            assert!(joint_index < 4);
        }
        other => panic!("expected joint limits, got {other:?}"),
    }
    assert!(
        arm.ik(&target, arm.bucket_tip_offset(), &EXCAVATOR_SEED, true)
            .is_ok()
    );
}

#[test]
fn excavator_on_the_swing_axis_without_boom_offset_is_ambiguous() {
    let text = include_str!("../../assets/machines/excavator-cat215.toml")
        .replace("d_mm = 150.0", "d_mm = 0.0");
    let machine = hydrotwin::machines::parse("no-offset.toml", &text).unwrap();
    let control_core::machine::Arm::Excavator(arm) = machine.arm else {
        panic!("not an excavator")
    };
    let error = arm.ik(
        &excavator_target(0.0, 0.0, 1.0, 0.0),
        arm.bucket_tip_offset(),
        &EXCAVATOR_SEED,
        true,
    );
    assert_eq!(error.unwrap_err().kind(), "ambiguous");
}

#[test]
fn feller_buncher_non_finite_and_zero_inputs_are_invalid() {
    let arm = feller_buncher();
    assert!(matches!(
        arm.fk(&[0.0, 0.0, f64::NAN, 0.0, 0.0]),
        Err(KinematicsError::InvalidInput { .. })
    ));
    let t1 = HeadTargetApproach1 {
        position_m: Vector3::new(7.0, f64::INFINITY, 0.0),
        pitch_rad: 0.0,
        roll_rad: 0.0,
    };
    assert!(matches!(
        arm.ik_approach1(&t1, &FB_SEED, false),
        Err(KinematicsError::InvalidInput { .. })
    ));
    let t1 = HeadTargetApproach1 {
        position_m: Vector3::new(7.0, 0.0, 0.0),
        pitch_rad: f64::NAN,
        roll_rad: 0.0,
    };
    assert!(matches!(
        arm.ik_approach1(&t1, &FB_SEED, false),
        Err(KinematicsError::InvalidInput { .. })
    ));
    let t2 = HeadTargetApproach2 {
        position_m: Vector3::new(7.0, 0.0, 0.0),
        x_axis: Vector3::zeros(),
    };
    assert!(matches!(
        arm.ik_approach2(&t2, &FB_SEED, false),
        Err(KinematicsError::InvalidInput { .. })
    ));
    let t2 = HeadTargetApproach2 {
        position_m: Vector3::new(7.0, 0.0, 0.0),
        x_axis: Vector3::new(f64::NAN, 0.0, 1.0),
    };
    assert!(matches!(
        arm.ik_approach2(&t2, &FB_SEED, false),
        Err(KinematicsError::InvalidInput { .. })
    ));
}

#[test]
fn feller_buncher_on_the_swing_axis_is_ambiguous() {
    let arm = feller_buncher();
    // Roll 0 puts d_o in the arm plane (d1y = 0): the head on the axis leaves φ free.
    let t1 = HeadTargetApproach1 {
        position_m: Vector3::new(0.0, 0.0, 1.0),
        pitch_rad: 0.3,
        roll_rad: 0.0,
    };
    assert_eq!(
        arm.ik_approach1(&t1, &FB_SEED, true).unwrap_err().kind(),
        "ambiguous"
    );
    // Approach 2: p − a5·m on the axis.
    let a5 = arm.chain().links()[4].a_m;
    let t2 = HeadTargetApproach2 {
        position_m: Vector3::new(a5, 0.0, 1.0),
        x_axis: Vector3::x(),
    };
    assert_eq!(
        arm.ik_approach2(&t2, &FB_SEED, true).unwrap_err().kind(),
        "ambiguous"
    );
}

#[test]
fn feller_buncher_head_inside_its_lateral_offset_is_unreachable() {
    let arm = feller_buncher();
    // Roll 90° swings d_o sideways by a5: the head can never be nearer the axis than that.
    let a5 = arm.chain().links()[4].a_m;
    let t1 = HeadTargetApproach1 {
        position_m: Vector3::new(0.1, 0.0, 0.0),
        pitch_rad: 0.0,
        roll_rad: std::f64::consts::FRAC_PI_2,
    };
    match arm.ik_approach1(&t1, &FB_SEED, true) {
        Err(KinematicsError::Unreachable { value_m, min_m, .. }) => {
            assert!((value_m - 0.1).abs() < 1e-12 && (min_m - a5).abs() < 1e-12);
        }
        other => panic!("expected unreachable, got {other:?}"),
    }
}

#[test]
fn feller_buncher_x_axis_normal_to_the_arm_plane_is_ambiguous() {
    let arm = feller_buncher();
    let a5 = arm.chain().links()[4].a_m;
    // X5 along Y0 and the head in the X0–Z0 plane offset by a5 along Y0: ψ = ±90°, θ free.
    let t2 = HeadTargetApproach2 {
        position_m: Vector3::new(7.0, a5, -1.0),
        x_axis: Vector3::y(),
    };
    assert_eq!(
        arm.ik_approach2(&t2, &FB_SEED, true).unwrap_err().kind(),
        "ambiguous"
    );
}

#[test]
fn feller_buncher_far_target_is_unreachable() {
    let arm = feller_buncher();
    let t1 = HeadTargetApproach1 {
        position_m: Vector3::new(30.0, 0.0, 0.0),
        pitch_rad: 0.0,
        roll_rad: 0.0,
    };
    assert_eq!(
        arm.ik_approach1(&t1, &FB_SEED, true).unwrap_err().kind(),
        "unreachable"
    );
    let t2 = HeadTargetApproach2 {
        position_m: Vector3::new(30.0, 0.0, 0.0),
        x_axis: Vector3::x(),
    };
    assert_eq!(
        arm.ik_approach2(&t2, &FB_SEED, true).unwrap_err().kind(),
        "unreachable"
    );
}

#[test]
fn seeds_beyond_ten_thousand_radians_are_invalid() {
    let arm = excavator();
    let t = excavator_target(5.0, 0.0, 0.0, -1.0);
    let error = arm
        .ik(
            &t,
            arm.bucket_tip_offset(),
            &[1e5, 0.44, -1.75, -0.7],
            false,
        )
        .unwrap_err();
    assert_eq!(error.kind(), "invalid_input");
    let fb = feller_buncher();
    let t1 = HeadTargetApproach1 {
        position_m: Vector3::new(7.0, 0.0, -1.0),
        pitch_rad: 0.0,
        roll_rad: 0.0,
    };
    assert_eq!(
        fb.ik_approach1(&t1, &[0.0, 0.5, -1.6, 1.1, f64::NAN], false)
            .unwrap_err()
            .kind(),
        "invalid_input"
    );
    // A seed many turns round the continuous swing is honoured: the answer stays near it.
    let seed = [20.0 * std::f64::consts::TAU, 0.44, -1.75, -0.7];
    let pose = arm.fk(&[0.3, 0.44, -1.75, -0.7]).unwrap();
    let c = pose.cylindrical;
    let reachable = excavator_target(c.r_m, c.theta_rad, c.z_m, pose.bucket_angle_rad);
    let q = arm
        .ik(&reachable, arm.bucket_tip_offset(), &seed, false)
        .unwrap();
    assert!((q.first().unwrap()[0] - seed[0]).abs() < std::f64::consts::PI);
}
