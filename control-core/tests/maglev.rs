//! The simulated maglev joystick: it realises the commanded per-axis laws about the handle
//! (static deflection = force / stiffness, centring when released, the detent's notch),
//! stops at ±5 mm / ±7°, clips its coil currents, and reports quantised poses.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use control_core::analysis::HandModel;
use control_core::description::MachineFile;
use control_core::master::{
    AxisLaw, Detent, HandInput, MaglevJoystick, MaglevParams, Master, MasterCommand,
};

fn params() -> MaglevParams {
    let text = include_str!("../../assets/machines/feller-buncher-cat325.toml");
    let machine = toml::from_str::<MachineFile>(text)
        .unwrap()
        .into_machine()
        .unwrap();
    MaglevParams::from_description(&machine.joystick).unwrap()
}

fn springs(translation: f64, rotation: f64) -> MasterCommand {
    let law = |k: f64, b: f64| AxisLaw {
        stiffness: k,
        damping: b,
        offset: 0.0,
        detent: None,
    };
    MasterCommand {
        axes: [
            law(translation, 60.0),
            law(translation, 60.0),
            law(translation, 60.0),
            law(rotation, 4.0),
            law(rotation, 4.0),
            law(rotation, 4.0),
        ],
    }
}

fn push(force: [f64; 6]) -> HandInput {
    HandInput {
        intended_pose: [0.0; 6],
        force,
        gripping: true,
    }
}

fn no_hand() -> HandModel {
    HandModel {
        mass_kg: 0.0,
        damping_n_s_per_m: 0.0,
        stiffness_n_per_m: 0.0,
        inertia_kg_m2: 0.0,
        damping_nm_s_per_rad: 0.0,
        stiffness_nm_per_rad: 0.0,
    }
}

#[test]
fn a_steady_hand_force_deflects_by_force_over_stiffness() {
    let mut joystick = MaglevJoystick::new(params(), no_hand(), springs(3000.0, 45.0));
    joystick.step(&push([3.0, -2.0, 4.5, 0.3, -0.2, 0.1]), 2.0);
    let pose = joystick.state().pose;
    let expected = [
        1e-3,
        -2.0 / 3000.0,
        1.5e-3,
        0.3 / 45.0,
        -0.2 / 45.0,
        0.1 / 45.0,
    ];
    for k in 0..6 {
        let tolerance = if k < 3 { 3e-6 } else { 1e-4 };
        assert!(
            (pose[k] - expected[k]).abs() < tolerance,
            "axis {k}: {} vs {}",
            pose[k],
            expected[k]
        );
    }
    // Gravity is compensated: no sag without a hand.
    let mut idle = MaglevJoystick::new(params(), no_hand(), springs(3000.0, 45.0));
    idle.step(&HandInput::default(), 1.0);
    assert!(
        idle.state().pose.iter().all(|v| v.abs() < 2e-6),
        "{:?}",
        idle.state().pose
    );
}

#[test]
fn a_released_handle_returns_to_the_centre() {
    let mut joystick = MaglevJoystick::new(params(), HandModel::default(), springs(3000.0, 45.0));
    joystick.step(&push([4.0, 0.0, 0.0, 0.0, 0.2, 0.0]), 1.0);
    assert!(joystick.state().pose[0] > 1e-3);
    joystick.step(&HandInput::default(), 1.5);
    let state = joystick.state();
    assert!(
        state.pose.iter().all(|v| v.abs() < 5e-6),
        "{:?}",
        state.pose
    );
    assert!(state.velocity.iter().all(|v| v.abs() < 1e-3));
}

/// A damping ten times the tables' (40 N·m·s/rad on the flotor's 6·10⁻⁴ kg·m², B/I ≈ 7·10⁴
/// /s) still returns the released handle without ringing: the substep shrinks with the
/// damping (`h·B/I ≤ 1`). A fixed 0.1 ms substep (h·B/I ≈ 7) would flip its rate's sign
/// every substep and blow up.
#[test]
fn a_heavily_damped_handle_creeps_back_without_ringing() {
    let mut command = springs(3000.0, 45.0);
    for law in &mut command.axes[3..] {
        law.damping = 40.0;
    }
    let mut joystick = MaglevJoystick::new(params(), no_hand(), command);
    joystick.step(&push([0.0, 0.0, 0.0, 0.0, 0.2, 0.0]), 3.0);
    let held = joystick.state().pose[4];
    assert!(held > 1e-3, "deflected by the torque: {held}");
    let mut last = held;
    for _ in 0..2000 {
        joystick.step(&HandInput::default(), 1e-3);
        let state = joystick.state();
        let angle = state.pose[4];
        assert!(angle.is_finite() && state.velocity[4].is_finite());
        assert!(
            angle <= last + 1e-9 && angle > -1e-6,
            "creeps back to 0 from {held} without passing it: {last} → {angle}"
        );
        last = angle;
    }
    assert!(last < 0.5 * held, "on its way back: {last} of {held}");
}

#[test]
fn hard_stops_hold_at_five_millimetres_and_seven_degrees() {
    let mut joystick = MaglevJoystick::new(params(), no_hand(), springs(300.0, 5.0));
    for _ in 0..200 {
        joystick.step(&push([9.0, -9.0, 9.0, 2.0, -2.0, 2.0]), 0.005);
        let pose = joystick.state().pose;
        for k in 0..3 {
            assert!(pose[k].abs() <= 5e-3 + 1e-9, "translation {k}: {}", pose[k]);
            assert!(
                pose[k + 3].abs() <= 7f64.to_radians() + 1e-9,
                "rotation {k}: {}",
                pose[k + 3]
            );
        }
    }
    assert!(
        (joystick.state().pose[0] - 5e-3).abs() < 1e-6,
        "at the stop: {:?}",
        joystick.state()
    );
}

#[test]
fn coil_currents_are_limited() {
    let mut joystick = MaglevJoystick::new(params(), no_hand(), springs(3e5, 600.0));
    joystick.step(&push([20.0, 0.0, 0.0, 0.0, 0.0, 0.0]), 0.01);
    joystick.step(&push([20.0, 0.0, 0.0, 0.0, 0.0, 0.0]), 0.01);
    assert!(joystick.currents_a().iter().all(|i| i.abs() <= 3.0 + 1e-12));
    let mut gentle = MaglevJoystick::new(params(), no_hand(), springs(3000.0, 45.0));
    gentle.step(&push([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]), 0.5);
    assert!(!gentle.current_limited());
}

#[test]
fn poses_are_quantised_to_the_sensor_resolution() {
    let mut joystick = MaglevJoystick::new(params(), no_hand(), springs(3000.0, 45.0));
    joystick.step(&push([1.234_567, 0.0, 0.0, 0.0, 0.012_345, 0.0]), 1.0);
    let pose = joystick.state().pose;
    assert!(((pose[0] / 1e-6) - (pose[0] / 1e-6).round()).abs() < 1e-6);
    let step = 0.001f64.to_radians();
    assert!(((pose[4] / step) - (pose[4] / step).round()).abs() < 1e-6);
}

#[test]
fn a_pure_torque_turns_the_flotor_about_the_handle() {
    // Remote centre of compliance: the handle stays put while the flotor tilts.
    let mut joystick = MaglevJoystick::new(params(), no_hand(), springs(3000.0, 45.0));
    joystick.step(&push([0.0, 0.0, 0.0, 0.4, 0.0, 0.0]), 1.5);
    let pose = joystick.state().pose;
    assert!(pose[3] > 5e-3, "tilted {}", pose[3]);
    assert!(
        pose[1].abs() < 3e-6 && pose[2].abs() < 3e-6,
        "handle moved: {:?}",
        &pose[..3]
    );
}

#[test]
fn the_detent_has_two_slopes_and_a_drop() {
    let law = AxisLaw {
        stiffness: 4000.0,
        damping: 0.0,
        offset: 0.0,
        detent: Some(Detent {
            deadband: 1.5e-3,
            force_drop: 2.0,
            outer_stiffness: 300.0,
        }),
    };
    assert!((law.force(1.0e-3, 0.0) + 4.0).abs() < 1e-12, "inner slope");
    let inside = law.force(1.5e-3 - 1e-9, 0.0);
    let outside = law.force(1.5e-3 + 1e-9, 0.0);
    assert!(
        (outside - inside - 2.0).abs() < 1e-4,
        "the restoring force drops by 2 N at the edge"
    );
    assert!(
        (law.force(3.5e-3, 0.0) - law.force(2.5e-3, 0.0) + 0.3).abs() < 1e-9,
        "outer slope 0.3 N/mm"
    );
    assert_eq!(law.force(-2.0e-3, 0.0), -law.force(2.0e-3, 0.0));
}
