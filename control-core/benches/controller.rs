//! The controller tick without the simulator (budget p99 ≤ 20 µs): criterion's figure, and
//! first a distribution (p50, p99, max) over 100 000 ticks of a scripted session that
//! sweeps the joystick, hits the workspace boundary and halts.
//!
//! `cargo bench -p control-core --bench controller`

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "bench code: a panic is the failure report"
)]

use control_core::controller::{
    Approach1, Controller, ControllerConfig, Inputs, ReflectionMode, TaskSpace,
};
use control_core::description::MachineFile;
use control_core::dynamics::{FreeMotion, gravity_torques};
use control_core::kinematics::OperatorJacobian;
use control_core::machine::{Arm, LinkInertia, Machine};
use control_core::master::MasterState;
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use std::time::Instant;

fn machine(text: &str) -> Machine {
    toml::from_str::<MachineFile>(text)
        .unwrap()
        .into_machine()
        .unwrap()
}

/// The joystick at tick k of a 20 s script: sweeping every mapped axis, pushing far out.
fn joystick(k: usize) -> MasterState {
    let t = k as f64 * 1e-3;
    let mut state = MasterState::default();
    state.pose[0] = 5e-3 * (0.3 * t).sin().signum() * (0.7 + 0.3 * (0.5 * t).cos());
    state.pose[1] = 4e-3 * (0.21 * t).sin();
    state.pose[2] = 4.5e-3 * (0.37 * t).cos();
    state.pose[3] = 0.08 * (0.5 * t).sin();
    state.pose[4] = 0.1 * (0.43 * t).cos();
    state
}

/// One tick from `q` with `pressures` and the scripted joystick `k`; the new set-points.
fn tick<const N: usize, T: TaskSpace<N>, A: OperatorJacobian<N>>(
    controller: &mut Controller<N, T, A>,
    q: [f64; N],
    pressures: [[f64; 2]; N],
    k: usize,
    enabled: bool,
) -> [f64; N] {
    let inputs = Inputs {
        joints_rad: q,
        pressures_pa: pressures,
        joystick: joystick(k),
        enabled,
    };
    controller
        .step(black_box(&inputs), 1e-3)
        .joint_setpoints_rad
}

fn distribution(name: &str, mut tick: impl FnMut(usize)) {
    let mut samples: Vec<u64> = Vec::with_capacity(100_000);
    for k in 0..100_000 {
        let start = Instant::now();
        tick(k);
        samples.push(start.elapsed().as_nanos() as u64);
    }
    samples.sort_unstable();
    let at = |p: f64| samples[((samples.len() - 1) as f64 * p) as usize] as f64 / 1e3;
    println!(
        "{name}: p50 {:.2} µs, p99 {:.2} µs, max {:.2} µs over 100 000 ticks",
        at(0.5),
        at(0.99),
        at(1.0)
    );
}

fn benches(c: &mut Criterion) {
    let exc = machine(include_str!("../../assets/machines/excavator-cat215.toml"));
    let Arm::Excavator(arm) = exc.arm else {
        panic!("excavator")
    };
    let links: [LinkInertia; 4] = exc.links.clone().try_into().unwrap();
    let q0: [f64; 4] = exc.home_rad().try_into().unwrap();
    let g = gravity_torques(arm.chain(), &links, &q0);
    let pressures: [[f64; 2]; 4] = std::array::from_fn(|j| {
        exc.actuators[j]
            .pressures_for_torque(q0[j], g[j] + 1e4, 2e6)
            .unwrap()
    });
    let fb = machine(include_str!(
        "../../assets/machines/feller-buncher-cat325.toml"
    ));
    let Arm::FellerBuncher(fb_arm) = fb.arm else {
        panic!("feller-buncher")
    };
    let fb_links: [LinkInertia; 5] = fb.links.clone().try_into().unwrap();
    let fq0: [f64; 5] = fb.home_rad().try_into().unwrap();
    let fg = gravity_torques(fb_arm.chain(), &fb_links, &fq0);
    let fb_pressures: [[f64; 2]; 5] = std::array::from_fn(|j| {
        fb.actuators[j]
            .pressures_for_torque(fq0[j], fg[j] + 1e4, 2e6)
            .unwrap()
    });
    let mut reflection = [ReflectionMode::Stiffness; 6];
    reflection[3] = ReflectionMode::ImpedanceIdentification;
    let fb_config = ControllerConfig {
        reflection,
        ..ControllerConfig::default()
    };

    // The static model (the thesis's) and the dynamic one (the default) side by side.
    for kind in [FreeMotion::Static, FreeMotion::Dynamic] {
        let name = kind.name();
        let model = kind.excavator(&exc, &arm).unwrap();
        let mut controller =
            Controller::new(&exc, arm, arm, model, ControllerConfig::default(), q0).unwrap();
        let mut q = q0;
        distribution(
            &format!("excavator tick, {name} model (stiffness feedback, rate control)"),
            |k| q = tick(&mut controller, q, pressures, k, k % 20_000 < 18_000),
        );
        let fb_model = kind.feller_buncher(&fb, &fb_arm).unwrap();
        let mut fb_controller =
            Controller::new(&fb, Approach1(fb_arm), fb_arm, fb_model, fb_config, fq0).unwrap();
        let mut fq = fq0;
        distribution(
            &format!(
                "feller-buncher tick, {name} model (approach 1, stiffness + impedance identification)"
            ),
            |k| fq = tick(&mut fb_controller, fq, fb_pressures, k, true),
        );

        let mut k = 0;
        c.bench_function(&format!("controller_tick/excavator_{name}"), |b| {
            b.iter(|| {
                k += 1;
                q = tick(&mut controller, q, pressures, k, true);
            })
        });
        c.bench_function(&format!("controller_tick/feller_buncher_{name}"), |b| {
            b.iter(|| {
                k += 1;
                fq = tick(&mut fb_controller, fq, fb_pressures, k, true);
            })
        });
    }
}

criterion_group! {
    name = controller;
    config = Criterion::default().warm_up_time(std::time::Duration::from_secs(1)).measurement_time(std::time::Duration::from_secs(3));
    targets = benches
}
criterion_main!(controller);
