//! The controller's promises one by one: the target stops at the workspace boundary and
//! slides along it; a joint brakes into its limit (soft stops); gain changes that break (4.14) are refused with numbers; stiffness
//! feedback stiffens the axis pushed into contact; direct force feedback opposes it; the
//! impedance identification finds the environment's stiffness; the hold at contact caps the
//! target's lead and lets go once the tool has backed off; a tick allocates nothing.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use control_core::controller::{
    AxisReflection, AxisSignals, ControlMode, Controller, ControllerConfig, Inputs,
    ReflectionGains, ReflectionMode, SOFT_STOP_ARRIVED_RAD, SOFT_STOP_S, TaskSpace,
};
use control_core::description::MachineFile;
use control_core::dynamics::{ExcavatorGravity, FreeMotion, Parameterised, gravity_torques};
use control_core::kinematics::Excavator;
use control_core::machine::{Arm, LinkInertia, Machine};
use control_core::master::MasterState;

fn excavator() -> (Machine, Excavator) {
    let text = include_str!("../../assets/machines/excavator-cat215.toml");
    let machine = toml::from_str::<MachineFile>(text)
        .unwrap()
        .into_machine()
        .unwrap();
    let Arm::Excavator(arm) = machine.arm else {
        panic!("excavator")
    };
    (machine, arm)
}

fn controller(
    config: ControllerConfig,
) -> (Machine, Excavator, Controller<4, Excavator, Excavator>) {
    let (machine, _) = excavator();
    let q0: [f64; 4] = machine.home_rad().try_into().unwrap();
    controller_at(config, q0)
}

/// The excavator's controller with the static model, starting at `q0`.
fn controller_at(
    config: ControllerConfig,
    q0: [f64; 4],
) -> (Machine, Excavator, Controller<4, Excavator, Excavator>) {
    let (machine, arm) = excavator();
    let links: [LinkInertia; 4] = machine.links.clone().try_into().unwrap();
    let model = Box::new(Parameterised {
        model: ExcavatorGravity,
        parameters: ExcavatorGravity::parameters(arm.chain(), &links),
    });
    let c = Controller::new(&machine, arm, arm, model, config, q0).unwrap();
    (machine, arm, c)
}

/// One enabled tick at the measured joints `q` (held still, no contact), the handle at
/// `joystick`.
fn drive(
    c: &mut Controller<4, Excavator, Excavator>,
    machine: &Machine,
    arm: &Excavator,
    q: &[f64; 4],
    joystick: MasterState,
    dt: f64,
) -> control_core::controller::Outputs<4> {
    c.step(
        &Inputs {
            joints_rad: *q,
            pressures_pa: holding(machine, arm, q, [0.0; 4]),
            joystick,
            enabled: true,
        },
        dt,
    )
}

/// Pressures that hold the arm still at q (no contact).
fn holding(machine: &Machine, arm: &Excavator, q: &[f64; 4], extra: [f64; 4]) -> [[f64; 2]; 4] {
    let links: [LinkInertia; 4] = machine.links.clone().try_into().unwrap();
    let g = gravity_torques(arm.chain(), &links, q);
    std::array::from_fn(|j| {
        machine.actuators[j]
            .pressures_for_torque(q[j], g[j] + extra[j], 2e6)
            .unwrap()
    })
}

/// Pressures that hold the arm still at q with the tool pushing `force_z_n` on the ground
/// (z, N; downward negative).
fn pressed(machine: &Machine, arm: &Excavator, q: &[f64; 4], force_z_n: f64) -> [[f64; 2]; 4] {
    let jacobian = arm.chain().jacobian(q, &nalgebra::Vector3::zeros());
    let contact = jacobian.transpose()
        * nalgebra::SVector::<f64, 6>::from([0.0, 0.0, force_z_n, 0.0, 0.0, 0.0]);
    holding(
        machine,
        arm,
        q,
        [contact[0], contact[1], contact[2], contact[3]],
    )
}

fn deflected(axis: usize, x: f64) -> MasterState {
    let mut state = MasterState::default();
    state.pose[axis] = x;
    state
}

#[test]
fn the_target_stops_at_the_boundary_and_slides_along_it() {
    let (machine, arm, mut c) = controller(ControllerConfig::default());
    let dt = 0.005;
    let mut q: [f64; 4] = machine.home_rad().try_into().unwrap();
    let mut previous = drive(&mut c, &machine, &arm, &q, MasterState::default(), dt).target;
    let mut boundary = 0;
    // Full deflection outward (x → r) for 30 s: far beyond the reach.
    for tick in 0..6000 {
        let out = drive(&mut c, &machine, &arm, &q, deflected(0, 5e-3), dt);
        q = out.joint_setpoints_rad;
        assert!(out.target.iter().all(|v| v.is_finite()));
        assert!(
            (out.target[0] - previous[0]).abs() <= 0.6 * dt * 1.001,
            "tick {tick}: r jumps"
        );
        boundary += usize::from(out.flags.at_boundary);
        previous = out.target;
    }
    assert!(
        boundary > 100,
        "the boundary was reached ({boundary} ticks)"
    );
    let reach = arm.fk(&q).unwrap().cylindrical.r_m;
    // Now slide: keep pushing out and also down; the height follows, the radius stays at the
    // edge. (Upwards the bucket joint soon meets its −100° limit: with the bucket angle held,
    // that is a true boundary and the target stops there.)
    let z_before = previous[2];
    for _ in 0..400 {
        let mut joystick = deflected(0, 5e-3);
        joystick.pose[2] = -4e-3;
        let out = drive(&mut c, &machine, &arm, &q, joystick, dt);
        q = out.joint_setpoints_rad;
        previous = out.target;
    }
    assert!(
        previous[2] < z_before - 0.3,
        "slid down along the boundary: z {z_before} → {}",
        previous[2]
    );
    let after = arm.fk(&q).unwrap().cylindrical.r_m;
    assert!(
        (after - reach).abs() < 0.5,
        "still at the edge: {reach} → {after}"
    );
}

/// The bucket curled at full deflection from 30° short of its limit: its set-point runs
/// at the joint's rate, brakes over the last of the way no faster than the soft stop's
/// `√(2·a·d) + a·dt` (a = q̇_max / SOFT_STOP_S) until it has arrived, reaches the limit
/// and stays there.
#[test]
fn a_joint_brakes_into_its_limit_and_reaches_it() {
    let (machine, _) = excavator();
    let limit = machine.joints[3].limit.max_rad;
    let max_rate = machine.joints[3].max_rate_rad_per_s;
    let mut q: [f64; 4] = machine.home_rad().try_into().unwrap();
    q[3] = limit - 30f64.to_radians();
    let (machine, arm, mut c) = controller_at(ControllerConfig::default(), q);
    let dt = 0.001;
    let deceleration = max_rate / SOFT_STOP_S;
    let mut fastest = 0.0f64;
    for tick in 0..5000 {
        // ry: the bucket angle, curling at full deflection.
        let out = drive(&mut c, &machine, &arm, &q, deflected(4, 0.12), dt);
        let next = out.joint_setpoints_rad[3];
        let rate = (next - q[3]) / dt;
        let left = limit - q[3];
        let brake = (2.0 * deceleration * left.max(0.0)).sqrt() + deceleration * dt;
        assert!(
            left <= SOFT_STOP_ARRIVED_RAD || rate <= brake * 1.000_001 + 1e-9,
            "tick {tick}: {rate} rad/s with {left} rad to go (the brake allows {brake})"
        );
        assert!(next <= limit + 1e-9, "tick {tick}: past the limit");
        // Over the last 2° it has braked to under half its rate (it would arrive at full
        // rate and halt on the stop without the soft stop).
        if left < 2f64.to_radians() {
            assert!(
                rate < 0.5 * max_rate,
                "tick {tick}: {rate} rad/s, {left} rad short"
            );
        }
        fastest = fastest.max(rate);
        q = out.joint_setpoints_rad;
    }
    assert!(
        fastest > 0.5 * max_rate,
        "it ran at {fastest} of {max_rate} rad/s before braking"
    );
    assert!(
        limit - q[3] < 1e-3,
        "reached the limit: {}° short",
        (limit - q[3]).to_degrees()
    );
}

/// Curling the bucket into its limit while lifting (a full bucket raised): once the bucket
/// has arrived at its limit the lift goes on at its commanded rate, the bucket's angle
/// giving way along the limit — the soft stop holds back only the approach.
#[test]
fn a_lift_goes_on_while_the_bucket_sits_at_its_limit() {
    let (machine, _) = excavator();
    let limit = machine.joints[3].limit.max_rad;
    let mut q: [f64; 4] = machine.home_rad().try_into().unwrap();
    q[3] = limit - 10f64.to_radians();
    let (machine, arm, mut c) = controller_at(ControllerConfig::default(), q);
    let dt = 0.001;
    // ry curls at full deflection, z lifts at 4 of the 5 mm.
    let mut joystick = deflected(4, 0.12);
    joystick.pose[2] = 4e-3;
    let mut z = Vec::with_capacity(6000);
    let mut closest = f64::INFINITY;
    for _ in 0..6000 {
        let out = drive(&mut c, &machine, &arm, &q, joystick, dt);
        q = out.joint_setpoints_rad;
        closest = closest.min(limit - q[3]);
        z.push(out.target[2]);
    }
    assert!(
        closest < 0.5f64.to_radians(),
        "the bucket came to its limit: {}° short",
        closest.to_degrees()
    );
    let gains = machine.joystick.gains[2];
    let range = machine.joystick.translation_range_m;
    let full = machine
        .axis_map
        .iter()
        .find(|m| m.joystick_axis == 2)
        .unwrap()
        .full_scale_rate;
    let commanded = full * (4e-3 - gains.deadband) / (range - gains.deadband);
    let rate = z[5999] - z[4999];
    println!("lift {rate} m/s of {commanded}");
    assert!(
        rate > 0.8 * commanded,
        "z rises at {rate} m/s over the last second, commanded {commanded} m/s"
    );
}

#[test]
fn gain_changes_that_break_the_certificate_are_refused_with_numbers() {
    let (machine, _, mut c) = controller(ControllerConfig::default());
    let mut gains = machine.joystick.gains[4];
    // The rotation axes are certified with the thesis's gains (B = 3, J = 6e-4).
    assert!(c.certificates()[4].certified);
    gains.kp_max = 10_000.0;
    let refused = c.set_gains(4, gains, false).unwrap_err();
    assert!(
        refused.margin < 0.0 && refused.largest_certified_k_max > 0.0,
        "{refused}"
    );
    assert!(refused.to_string().contains("K_max up to"));
    assert_eq!(c.set_gains(4, gains, true), Ok(()), "forcing accepts it");
    assert!(!c.certificates()[4].certified);
    let mut fine = machine.joystick.gains[4];
    fine.kp_max = 0.5 * refused.largest_certified_k_max;
    assert_eq!(c.set_gains(4, fine, false), Ok(()));
}

#[test]
fn stiffness_rises_and_direct_force_opposes_the_push_into_contact() {
    let dt = 0.005;
    for (mode, check) in [
        (ReflectionMode::Stiffness, "stiffness"),
        (ReflectionMode::DirectForce, "offset"),
    ] {
        let config = ControllerConfig {
            reflection: [mode; 6],
            ..ControllerConfig::default()
        };
        let (machine, arm, mut c) = controller(config);
        let q: [f64; 4] = machine.home_rad().try_into().unwrap();
        // The bucket pushes 20 kN down on the ground while the operator pushes the handle down.
        let pressures = pressed(&machine, &arm, &q, -20e3);
        let out = c.step(
            &Inputs {
                joints_rad: q,
                pressures_pa: pressures,
                joystick: deflected(2, -3e-3),
                enabled: true,
            },
            dt,
        );
        let force = out.force.unwrap().force;
        assert!((force[2] + 20e3).abs() < 1.0, "estimated {force:?}");
        let z = out.master.axes[2];
        let gains = machine.joystick.gains[2];
        match check {
            "stiffness" => assert!(
                z.stiffness > gains.kp_nom * 1.5 && z.stiffness <= gains.kp_max,
                "K_z = {}",
                z.stiffness
            ),
            _ => assert!(z.offset > 0.0, "the hand is pushed back up: {}", z.offset),
        }
    }
}

#[test]
fn impedance_identification_finds_the_environment() {
    let (machine, _) = excavator();
    let gains = machine.joystick.gains[2];
    let reflection_gains = ReflectionGains::for_axis(&gains, 50e3, 5e-3, 0.6);
    let mut axis = AxisReflection::new(
        ReflectionMode::ImpedanceIdentification,
        reflection_gains,
        50e3,
    );
    let (stiffness, damping) = (4e5, 2e4); // soil
    let dt = 0.005;
    let mut law = None;
    for k in 0..2000 {
        let t = f64::from(k) * dt;
        let depth = 0.02 * (1.0 - (-t).exp()) + 0.004 * (3.0 * t).sin();
        let speed = 0.02 * (-t).exp() + 0.012 * (3.0 * t).cos();
        let signals = AxisSignals {
            force: stiffness * depth + damping * speed,
            handle: (2e-3, 0.0),
            commanded: (depth, speed),
            actual: (depth, speed),
        };
        law = Some(axis.law(&gains, None, &signals, dt));
    }
    let [_, b, k] = axis.identified_impedance().unwrap();
    assert!(
        (k / stiffness - 1.0).abs() < 0.05 && (b / damping - 1.0).abs() < 0.2,
        "K̂ = {k}, B̂ = {b}"
    );
    assert!(
        law.unwrap().offset < 0.0,
        "the identified spring pushes the handle back"
    );
}

#[test]
fn a_tick_allocates_nothing_at_any_rate() {
    for (mode, rate_hz, kind) in [
        (ControlMode::Rate, 1000.0, FreeMotion::Static),
        (ControlMode::Position, 200.0, FreeMotion::Static),
        (ControlMode::Rate, 1000.0, FreeMotion::Dynamic),
        (ControlMode::Position, 200.0, FreeMotion::Dynamic),
    ] {
        let mut reflection = [ReflectionMode::Stiffness; 6];
        reflection[1] = ReflectionMode::ImpedanceIdentification;
        reflection[2] = ReflectionMode::TransparentRate;
        let (machine, arm, mut c) = controller(ControllerConfig {
            mode,
            reflection,
            ..ControllerConfig::default()
        });
        c.set_load_model(kind.excavator(&machine, &arm).unwrap());
        let mut q: [f64; 4] = machine.home_rad().try_into().unwrap();
        let pressures = holding(&machine, &arm, &q, [0.0, 5e4, 1e4, 0.0]);
        let count = allocation_counter::measure(|| {
            for tick in 0..2000 {
                let mut joystick = deflected(0, 4e-3);
                joystick.pose[2] = if tick % 400 < 200 { -3e-3 } else { 3e-3 };
                let out = c.step(
                    &Inputs {
                        joints_rad: q,
                        pressures_pa: pressures,
                        joystick,
                        enabled: tick < 1500,
                    },
                    1.0 / rate_hz,
                );
                q = out.joint_setpoints_rad;
            }
        })
        .count_total;
        assert_eq!(
            count,
            0,
            "{mode:?} at {rate_hz} Hz, {} model: allocated {count} times",
            kind.name()
        );
    }
}

/// The hold at contact (rate control's anti-windup) caps the target's lead along a coordinate
/// in contact at `CONTACT_LEAD_M` either way, and the coordinate stays in contact after the
/// estimate falls under the contact share until the tool has backed off where it last touched
/// by that lead: a pull-back on a bucket pressed into the ground then eases the force off at
/// the lead's pace instead of sending the target up at the commanded rate. Once the tool has
/// risen by more than the lead, the target is free again.
#[test]
fn the_hold_at_contact_lets_go_once_the_tool_has_backed_off() {
    let dt = 0.002;
    let config = ControllerConfig {
        hold_at_contact: true,
        ..ControllerConfig::default()
    };
    let (machine, arm, mut c) = controller(config);
    let q: [f64; 4] = machine.home_rad().try_into().unwrap();

    let lead_z = |c: &mut Controller<4, Excavator, Excavator>,
                  q: &[f64; 4],
                  pressures: [[f64; 2]; 4],
                  handle_z: f64,
                  ticks: usize| {
        let mut out = None;
        for _ in 0..ticks {
            out = Some(c.step(
                &Inputs {
                    joints_rad: *q,
                    pressures_pa: pressures,
                    joystick: deflected(2, handle_z),
                    enabled: true,
                },
                dt,
            ));
        }
        let out = out.unwrap();
        let actual = arm.task_of(q).unwrap();
        (out.target[2] - actual[2], out.flags.held_at_contact)
    };
    let lead = control_core::controller::CONTACT_LEAD_M;
    // Pressed 20 kN into the ground and pushed down for 1 s: the target leads by the cap.
    let (down, held) = lead_z(&mut c, &q, pressed(&machine, &arm, &q, -20e3), -4e-3, 500);
    assert!(held && (down + lead).abs() < 1e-4, "lead {down} m");
    // The force gone (the estimate under the share), the handle pulled up for 1 s, the tool
    // where it was: still in contact, the target at most the cap above the tool.
    let free = holding(&machine, &arm, &q, [0.0; 4]);
    let (up, held) = lead_z(&mut c, &q, free, 4e-3, 500);
    assert!(held && (up - lead).abs() < 1e-4, "lead {up} m");
    // The tool 2 mrad of boom higher (about 10 mm at the bucket): backed off, the target runs.
    let mut risen = q;
    risen[1] += 2e-3;
    let rise = arm.task_of(&risen).unwrap()[2] - arm.task_of(&q).unwrap()[2];
    assert!(rise > 1.5 * lead, "the tool rose {rise} m");
    let (up, held) = lead_z(
        &mut c,
        &risen,
        holding(&machine, &arm, &risen, [0.0; 4]),
        4e-3,
        500,
    );
    assert!(!held && up > 10.0 * lead, "lead {up} m");
}

#[test]
fn a_configured_force_gain_holds_through_a_gain_change() {
    let (machine, _, defaults) = controller(ControllerConfig::default());
    let derived = defaults.reflection(2).unwrap().gains.k_f;
    let (_, _, mut c) = controller(ControllerConfig {
        force_gain: Some(2.5e-4),
        ..ControllerConfig::default()
    });
    assert!(
        (derived - 2.5e-4).abs() > 1e-6,
        "the default K_f differs: {derived}"
    );
    for axis in 0..6 {
        assert_eq!(c.reflection(axis).unwrap().gains.k_f, 2.5e-4);
    }
    // A trainer's new gains refresh K_r and the others from K_nom and K_max; K_f stays.
    let mut gains = machine.joystick.gains[2];
    gains.kp_max *= 0.8;
    c.set_gains(2, gains, true).unwrap();
    let after = c.reflection(2).unwrap().gains;
    assert_eq!(after.k_f, 2.5e-4);
    assert_ne!(after.k_r, defaults.reflection(2).unwrap().gains.k_r);
}
