//! FK∘IK over the whole workspace of both machines and both feller-buncher approaches:
//! every pose within the joint limits is found again, and whatever IK answers for any
//! target reproduces it to 1e-9 m / 1e-9 rad.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test and bench code: a panic is the failure report"
)]

use control_core::kinematics::{
    ExcavatorSolutions, ExcavatorTarget, HeadTargetApproach1, HeadTargetApproach2, JointLimit,
    KinematicsError, Solutions, wrapped_difference,
};
use hydrotwin_tests::{excavator, feller_buncher, same_angles};
use nalgebra::Vector3;
use proptest::prelude::*;

const TOLERANCE: f64 = 1e-9;

fn config() -> ProptestConfig {
    ProptestConfig {
        cases: 3000,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// Joint vectors uniform within the limits (a continuous swing over one turn).
fn within<const N: usize>(limits: [JointLimit; N]) -> impl Strategy<Value = [f64; N]> {
    let ranges: Vec<_> = limits
        .iter()
        .map(|l| {
            if l.continuous {
                -std::f64::consts::PI..std::f64::consts::PI
            } else {
                l.min_rad..l.max_rad
            }
        })
        .collect();
    ranges.prop_map(|v| {
        let mut q = [0.0; N];
        q.copy_from_slice(&v);
        q
    })
}

fn contains<const N: usize, const M: usize>(solutions: &Solutions<N, M>, q: &[f64; N]) -> bool {
    solutions.as_slice().iter().any(|s| same_angles(s, q, 1e-7))
}

/// The tool's radius in the arm plane, `ρ = a1 + x_planar`, is not negative: the thesis's
/// "right and above" configurations (2.3) that the closed form covers.
fn in_front_of_swing_axis(q: &[f64; 4], tool: [f64; 2]) -> bool {
    let arm = excavator();
    let p = arm.tool_in_base(q, tool);
    p.x * q[0].cos() + p.y * q[0].sin() >= 0.0
}

fn excavator_task(q: &[f64; 4], tool: [f64; 2]) -> ExcavatorTarget {
    let arm = excavator();
    let p = arm.tool_in_base(q, tool);
    ExcavatorTarget {
        r_m: p.x.hypot(p.y),
        theta_rad: p.y.atan2(p.x),
        z_m: p.z,
        bucket_angle_rad: q[1] + q[2] + q[3],
    }
}

fn assert_excavator_reaches(
    target: &ExcavatorTarget,
    tool: [f64; 2],
    solutions: &ExcavatorSolutions,
) {
    assert!(!solutions.is_empty(), "Ok with no solutions");
    for q in solutions.as_slice() {
        assert!(q.iter().all(|v| v.is_finite()), "non-finite solution {q:?}");
        let reached = excavator_task(q, tool);
        assert!(
            (reached.r_m - target.r_m).abs() < TOLERANCE,
            "r {reached:?} vs {target:?}"
        );
        assert!(
            (reached.z_m - target.z_m).abs() < TOLERANCE,
            "z {reached:?} vs {target:?}"
        );
        assert!(
            wrapped_difference(reached.theta_rad, target.theta_rad).abs() < TOLERANCE,
            "θ {reached:?} vs {target:?}"
        );
        assert!(
            wrapped_difference(reached.bucket_angle_rad, target.bucket_angle_rad).abs() < TOLERANCE,
            "bucket angle {reached:?} vs {target:?}"
        );
    }
}

fn assert_head_reaches(position: &Vector3<f64>, q: &[f64; 5]) {
    let pose = feller_buncher().fk(q).unwrap();
    let error = (pose.head_in_base.translation.vector - position).norm();
    assert!(error < TOLERANCE, "head misses by {error} m at {q:?}");
}

fn assert_known_error(error: &KinematicsError) {
    let kind = error.kind();
    assert!(["unreachable", "joint_limits", "ambiguous", "invalid_input"].contains(&kind));
    assert!(
        !error.to_string().contains("NaN"),
        "error carries NaN: {error}"
    );
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn excavator_finds_every_pose_within_limits(q in within(*excavator().limits()), seed in within(*excavator().limits())) {
        let arm = excavator();
        let tool = arm.bucket_tip_offset();
        prop_assume!(in_front_of_swing_axis(&q, tool));
        let target = excavator_task(&q, tool);
        let solutions = arm.ik(&target, tool, &seed, false).unwrap();
        assert_excavator_reaches(&target, tool, &solutions);
        prop_assert!(contains(&solutions, &q), "{q:?} not among {:?}", solutions.as_slice());
        let from_itself = arm.ik(&target, tool, &q, false).unwrap();
        prop_assert!(same_angles(from_itself.first().unwrap(), &q, 1e-7), "the seed's own pose is selected first");
    }

    #[test]
    fn excavator_tool_offset_round_trips(q in within(*excavator().limits()), dx in -0.5..2.0f64, dy in -0.8..0.8f64) {
        let arm = excavator();
        prop_assume!(in_front_of_swing_axis(&q, [dx, dy]));
        let target = excavator_task(&q, [dx, dy]);
        let solutions = arm.ik(&target, [dx, dy], &q, true).unwrap();
        assert_excavator_reaches(&target, [dx, dy], &solutions);
        prop_assert!(contains(&solutions, &q));
    }

    #[test]
    fn excavator_answers_any_target_truthfully(
        r in -1.0..10.0f64, theta in -7.0..7.0f64, z in -9.0..9.0f64, bucket in -7.0..7.0f64, ignore_limits: bool,
    ) {
        let arm = excavator();
        let tool = arm.bucket_tip_offset();
        let target = ExcavatorTarget { r_m: r, theta_rad: theta, z_m: z, bucket_angle_rad: bucket };
        match arm.ik(&target, tool, &[0.0, 0.4, -1.7, -0.7], ignore_limits) {
            Ok(solutions) => assert_excavator_reaches(&target, tool, &solutions),
            Err(error) => assert_known_error(&error),
        }
    }

    #[test]
    fn feller_buncher_approach1_finds_every_pose_within_limits(q in within(*feller_buncher().limits())) {
        let arm = feller_buncher();
        let pose = arm.fk(&q).unwrap();
        let position = pose.head_in_base.translation.vector;
        let target = HeadTargetApproach1 { position_m: position, pitch_rad: pose.pitch_rad, roll_rad: pose.roll_rad };
        let solutions = arm.ik_approach1(&target, &q, false).unwrap();
        prop_assert!(same_angles(solutions.first().unwrap(), &q, 1e-7), "{q:?} not selected from {:?}", solutions.as_slice());
        for s in solutions.as_slice() {
            assert_head_reaches(&position, s);
            prop_assert!(wrapped_difference(-(s[1] + s[2] + s[3]), pose.pitch_rad).abs() < TOLERANCE);
            prop_assert!(wrapped_difference(s[4], pose.roll_rad).abs() < TOLERANCE);
        }
    }

    #[test]
    fn feller_buncher_approach2_finds_every_pose_within_limits(q in within(*feller_buncher().limits())) {
        let arm = feller_buncher();
        let pose = arm.fk(&q).unwrap();
        let position = pose.head_in_base.translation.vector;
        let x_axis = pose.head_in_base.rotation * Vector3::x();
        let target = HeadTargetApproach2 { position_m: position, x_axis };
        let solutions = arm.ik_approach2(&target, &q, false).unwrap();
        prop_assert!(same_angles(solutions.first().unwrap(), &q, 1e-7), "{q:?} not selected from {:?}", solutions.as_slice());
        for s in solutions.as_slice() {
            assert_head_reaches(&position, s);
            let reached = feller_buncher().fk(s).unwrap().head_in_base.rotation * Vector3::x();
            prop_assert!((reached - x_axis).norm() < TOLERANCE, "X5 {reached} vs {x_axis}");
        }
    }

    #[test]
    fn feller_buncher_answers_any_target_truthfully(
        x in -12.0..12.0f64, y in -12.0..12.0f64, z in -10.0..10.0f64,
        pitch in -4.0..4.0f64, roll in -4.0..4.0f64,
        m in prop::array::uniform3(-1.0..1.0f64), ignore_limits: bool,
    ) {
        let arm = feller_buncher();
        let position = Vector3::new(x, y, z);
        let seed = [0.0, 0.5, -1.6, 1.1, 0.0];
        match arm.ik_approach1(&HeadTargetApproach1 { position_m: position, pitch_rad: pitch, roll_rad: roll }, &seed, ignore_limits) {
            Ok(solutions) => {
                for s in solutions.as_slice() {
                    assert_head_reaches(&position, s);
                    prop_assert!(wrapped_difference(-(s[1] + s[2] + s[3]), pitch).abs() < TOLERANCE);
                    prop_assert!(wrapped_difference(s[4], roll).abs() < TOLERANCE);
                }
            }
            Err(error) => assert_known_error(&error),
        }
        let x_axis = Vector3::from(m);
        match arm.ik_approach2(&HeadTargetApproach2 { position_m: position, x_axis }, &seed, ignore_limits) {
            Ok(solutions) => {
                for s in solutions.as_slice() {
                    assert_head_reaches(&position, s);
                    let reached = arm.fk(s).unwrap().head_in_base.rotation * Vector3::x();
                    prop_assert!((reached - x_axis.normalize()).norm() < TOLERANCE);
                }
            }
            Err(error) => assert_known_error(&error),
        }
    }
}

proptest! {
    #![proptest_config(config())]

    /// Within the limits, the feller-buncher leaves the elbow its stick cannot take unbuilt;
    /// what it answers is exactly what the whole candidate set, selected, answers (the same
    /// solutions in the same order, bit for bit, or the same error).
    #[test]
    fn feller_buncher_within_limits_answers_as_its_whole_candidate_set(
        x in -12.0..12.0f64, y in -12.0..12.0f64, z in -10.0..10.0f64,
        pitch in -4.0..4.0f64, roll in -4.0..4.0f64,
        m in prop::array::uniform3(-1.0..1.0f64),
        seed in within(*feller_buncher().limits()),
        q in within(*feller_buncher().limits()),
        reachable: bool,
    ) {
        let arm = feller_buncher();
        let (target1, target2) = if reachable {
            let pose = arm.fk(&q).unwrap();
            let p = pose.head_in_base.translation.vector;
            (
                HeadTargetApproach1 { position_m: p, pitch_rad: pose.pitch_rad, roll_rad: pose.roll_rad },
                HeadTargetApproach2 { position_m: p, x_axis: pose.head_in_base.rotation * Vector3::x() },
            )
        } else {
            let p = Vector3::new(x, y, z);
            (
                HeadTargetApproach1 { position_m: p, pitch_rad: pitch, roll_rad: roll },
                HeadTargetApproach2 { position_m: p, x_axis: Vector3::from(m) },
            )
        };
        let held = |s: &[[f64; 5]]| s.to_vec();
        let whole1 = arm
            .ik_approach1_candidates(&target1)
            .and_then(|c| c.select(arm.limits(), &seed, false));
        prop_assert_eq!(
            arm.ik_approach1(&target1, &seed, false).map(|s| held(s.as_slice())),
            whole1.map(|s| held(s.as_slice()))
        );
        let whole2 = arm
            .ik_approach2_candidates(&target2)
            .and_then(|c| c.select(arm.limits(), &seed, false));
        prop_assert_eq!(
            arm.ik_approach2(&target2, &seed, false).map(|s| held(s.as_slice())),
            whole2.map(|s| held(s.as_slice()))
        );
    }

    /// The same for the excavator.
    #[test]
    fn excavator_within_limits_answers_as_its_whole_candidate_set(
        r in -1.0..12.0f64, theta in -4.0..4.0f64, z in -8.0..8.0f64, angle in -4.0..4.0f64,
        seed in within(*excavator().limits()),
        q in within(*excavator().limits()),
        reachable: bool,
    ) {
        let arm = excavator();
        let tool = arm.bucket_tip_offset();
        let target = if reachable {
            excavator_task(&q, tool)
        } else {
            ExcavatorTarget { r_m: r, theta_rad: theta, z_m: z, bucket_angle_rad: angle }
        };
        let held = |s: &[[f64; 4]]| s.to_vec();
        let whole = arm
            .ik_candidates(&target, tool)
            .and_then(|c| c.select(arm.limits(), &seed, false));
        prop_assert_eq!(
            arm.ik(&target, tool, &seed, false).map(|s| held(s.as_slice())),
            whole.map(|s| held(s.as_slice()))
        );
    }
}

/// Outside the limits, every geometric candidate is still a true solution: both elbows and
/// (feller-buncher) both swing and both tilt branches, when `ignore_limits` is set.
#[test]
fn ignoring_limits_returns_every_branch() {
    let arm = excavator();
    let tool = arm.bucket_tip_offset();
    let q = [0.2, 0.3, -1.2, -0.5];
    let target = excavator_task(&q, tool);
    let all = arm.ik(&target, tool, &q, true).unwrap();
    assert_eq!(all.len(), 2, "two elbows");
    assert_excavator_reaches(&target, tool, &all);

    let fb = feller_buncher();
    let q = [0.3, 0.4, -1.4, 0.9, 0.2];
    let pose = fb.fk(&q).unwrap();
    let target = HeadTargetApproach2 {
        position_m: pose.head_in_base.translation.vector,
        x_axis: pose.head_in_base.rotation * Vector3::x(),
    };
    let all = fb.ik_approach2(&target, &q, true).unwrap();
    assert!(
        all.len() >= 4,
        "two tilt branches × two elbows at least, got {}",
        all.len()
    );
    for s in all.as_slice() {
        assert_head_reaches(&target.position_m, s);
    }
}

/// A pose with the bucket tucked behind the swing axis (ρ < 0, reachable within the limits)
/// is outside the thesis's convention: IK answers the same point with the swing turned, in
/// front of the axis, and that answer reaches the target.
#[test]
fn excavator_pose_behind_the_swing_axis_is_answered_in_front_of_it() {
    let arm = excavator();
    let tool = arm.bucket_tip_offset();
    let q = [0.0, -0.844, -2.286, 0.0];
    assert!(!in_front_of_swing_axis(&q, tool));
    let target = excavator_task(&q, tool);
    let solutions = arm.ik(&target, tool, &q, true).unwrap();
    assert_excavator_reaches(&target, tool, &solutions);
    assert!(!contains(&solutions, &q));
    for s in solutions.as_slice() {
        assert!(in_front_of_swing_axis(s, tool));
    }
}
