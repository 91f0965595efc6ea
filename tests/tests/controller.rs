//! The controller end to end: a scripted hand moves the simulated maglev joystick; the
//! controller drives a simulated slave (joint servos with rate limits, pressures from gravity
//! and ground contact) through every control and reflection mode on both machines and both
//! feller-buncher approaches, at 200 Hz and 1 kHz. Every tick: no NaN, set-points within the
//! joint limits and rates, stiffness within [K_min, K_max], a smooth halt on release.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]
#![allow(
    clippy::needless_range_loop,
    reason = "several per-joint arrays are indexed together"
)]

use control_core::analysis::HandModel;
use control_core::controller::{
    Approach1, Approach2, ControlMode, Controller, ControllerConfig, Inputs, ReflectionMode,
    TaskSpace,
};
use control_core::dynamics::{
    ExcavatorGravity, FellerBuncherGravity, Parameterised, gravity_torques,
};
use control_core::kinematics::{DhChain, OperatorJacobian};
use control_core::machine::{Arm, LinkInertia, Machine};
use control_core::master::{HandInput, MaglevJoystick, MaglevParams, Master};
use hydrotwin_tests::{excavator_machine, feller_buncher_machine};
use nalgebra::{SVector, Vector3};

/// Joint servos with a 0.1 s lag and the joint-rate limits; the ground 0.4 m below the
/// start, a 2 MN/m penalty surface.
struct Slave<const N: usize> {
    q: [f64; N],
    chain: DhChain<N>,
    links: [LinkInertia; N],
    max_rate: [f64; N],
    ground_z: f64,
}

impl<const N: usize> Slave<N> {
    fn new(machine: &Machine, chain: DhChain<N>, q: [f64; N]) -> Self {
        let ground_z = chain.end_in_base(&q).translation.vector.z - 0.4;
        Self {
            q,
            chain,
            links: machine.links.clone().try_into().unwrap(),
            max_rate: std::array::from_fn(|j| machine.joints[j].max_rate_rad_per_s),
            ground_z,
        }
    }

    fn step(&mut self, setpoints: &[f64; N], dt: f64) {
        for j in 0..N {
            let step = (setpoints[j] - self.q[j]) * (dt / 0.1).min(1.0);
            self.q[j] += step.clamp(-self.max_rate[j] * dt, self.max_rate[j] * dt);
        }
    }

    /// Force of the tool on the ground (N, downward negative), and the pressures that hold
    /// gravity plus that contact: τ = g(q) + J_vᵀ·F.
    fn pressures(&self, machine: &Machine) -> (f64, [[f64; 2]; N]) {
        let tool = self.chain.end_in_base(&self.q).translation.vector;
        let push_n = 2e6 * (self.ground_z - tool.z).max(0.0);
        let on_ground = Vector3::new(0.0, 0.0, -push_n);
        let jacobian = self.chain.jacobian(&self.q, &Vector3::zeros());
        let mut wrench = SVector::<f64, 6>::zeros();
        wrench.fixed_rows_mut::<3>(0).copy_from(&on_ground);
        let contact = jacobian.transpose() * wrench;
        let gravity = gravity_torques(&self.chain, &self.links, &self.q);
        let pressures = std::array::from_fn(|j| {
            machine.actuators[j]
                .pressures_for_torque(self.q[j], gravity[j] + contact[j], 2e6)
                .unwrap_or([2e6, 2e6])
        });
        (-push_n, pressures)
    }
}

/// The hand: forward, then down into the ground, a twist, then let go.
fn hand(t: f64) -> HandInput {
    let mut input = HandInput {
        gripping: true,
        ..HandInput::default()
    };
    match t {
        t if t < 1.0 => input.force[0] = 3.0,
        t if t < 3.0 => input.force[2] = -3.5,
        t if t < 3.5 => input.force[4] = 0.25,
        _ => input.gripping = false,
    }
    input
}

struct Run {
    ticks: usize,
    boundary_ticks: usize,
    peak_contact_n: f64,
    final_rate: f64,
    bits: Vec<u64>,
}

#[allow(clippy::too_many_arguments, reason = "a test driver")]
fn run<const N: usize, T: TaskSpace<N>, A: OperatorJacobian<N>>(
    machine: &Machine,
    chain: DhChain<N>,
    task: T,
    arm: A,
    model: Box<dyn control_core::dynamics::LoadModel<N>>,
    mode: ControlMode,
    reflection: ReflectionMode,
    rate_hz: f64,
) -> Run {
    let q0: [f64; N] = machine.home_rad().try_into().unwrap();
    let config = ControllerConfig {
        mode,
        reflection: [reflection; 6],
        ..ControllerConfig::default()
    };
    let mut controller = Controller::new(machine, task, arm, model, config, q0).unwrap();
    let params = MaglevParams::from_description(&machine.joystick).unwrap();
    let mut joystick = MaglevJoystick::new(
        params,
        HandModel::default(),
        control_core::master::MasterCommand {
            axes: [control_core::master::AxisLaw {
                stiffness: 600.0,
                damping: 60.0,
                offset: 0.0,
                detent: None,
            }; 6],
        },
    );
    let mut slave = Slave::new(machine, chain, q0);
    let dt = 1.0 / rate_hz;
    let ticks = (4.5 * rate_hz) as usize;
    let (mut boundary_ticks, mut peak_contact_n) = (0, 0.0f64);
    let mut previous_setpoints = q0;
    let mut previous_rate = [0.0f64; N];
    let full_scale: [f64; N] = std::array::from_fn(|k| {
        let coordinate = machine.task_coordinates()[k];
        machine
            .axis_map
            .iter()
            .find(|m| m.task == coordinate)
            .unwrap()
            .full_scale_rate
            .abs()
    });
    let mut out = None;
    for tick in 0..ticks {
        let t = tick as f64 * dt;
        let (contact_n, pressures) = slave.pressures(machine);
        peak_contact_n = peak_contact_n.max(-contact_n);
        let inputs = Inputs {
            joints_rad: slave.q,
            pressures_pa: pressures,
            joystick: joystick.state(),
            enabled: t < 3.5,
        };
        let o = controller.step(&inputs, dt);
        for j in 0..N {
            let q = o.joint_setpoints_rad[j];
            assert!(q.is_finite(), "tick {tick}: set-point {j} is {q}");
            let limit = machine.joints[j].limit;
            if !limit.continuous {
                assert!(
                    q >= limit.min_rad - 1e-9 && q <= limit.max_rad + 1e-9,
                    "tick {tick}: joint {j} at {q}"
                );
            }
            let allowed = machine.joints[j].max_rate_rad_per_s * dt * 1.000_01;
            assert!(
                (q - previous_setpoints[j]).abs() <= allowed,
                "tick {tick}: joint {j} jumps {}",
                q - previous_setpoints[j]
            );
        }
        for k in 0..N {
            assert!(o.target[k].is_finite() && o.target_rate[k].is_finite());
            // Ramped rates (0.25 s to full scale): a rate grows by at most one ramp step per
            // tick; boundaries and joint-rate limits may only cut it.
            let ramp_step = full_scale[k] * dt / 0.25 * (1.0 + 1e-9);
            assert!(
                o.target_rate[k].abs() - previous_rate[k].abs() <= ramp_step,
                "tick {tick}: coordinate {k} jumps to {}",
                o.target_rate[k]
            );
        }
        for (a, law) in o.master.axes.iter().enumerate() {
            assert!(
                law.stiffness.is_finite() && law.damping.is_finite() && law.offset.is_finite(),
                "axis {a}: {law:?}"
            );
            let g = machine.joystick.gains[a];
            if reflection == ReflectionMode::Stiffness {
                assert!(
                    law.stiffness >= g.kp_min - 1e-9 && law.stiffness <= g.kp_max + 1e-9,
                    "axis {a}: K = {}",
                    law.stiffness
                );
            }
        }
        boundary_ticks += usize::from(o.flags.at_boundary);
        previous_setpoints = o.joint_setpoints_rad;
        previous_rate = o.target_rate;
        joystick.command(&o.master);
        joystick.step(&hand(t), dt);
        slave.step(&o.joint_setpoints_rad, dt);
        out = Some(o);
    }
    let o = out.unwrap();
    let mut bits: Vec<u64> = o
        .joint_setpoints_rad
        .iter()
        .chain(&o.target)
        .map(|v| v.to_bits())
        .collect();
    bits.extend(
        o.master
            .axes
            .iter()
            .map(|l| l.stiffness.to_bits() ^ l.offset.to_bits()),
    );
    Run {
        ticks,
        boundary_ticks,
        peak_contact_n,
        final_rate: o.target_rate.iter().map(|r| r.abs()).fold(0.0, f64::max),
        bits,
    }
}

fn links<const N: usize>(machine: &Machine) -> [LinkInertia; N] {
    machine.links.clone().try_into().unwrap()
}

fn excavator_run(mode: ControlMode, reflection: ReflectionMode, rate_hz: f64) -> Run {
    let machine = excavator_machine();
    let Arm::Excavator(arm) = machine.arm else {
        panic!("excavator")
    };
    let p = ExcavatorGravity::parameters(arm.chain(), &links::<4>(&machine));
    let model = Box::new(Parameterised {
        model: ExcavatorGravity,
        parameters: p,
    });
    run(
        &machine,
        *arm.chain(),
        arm,
        arm,
        model,
        mode,
        reflection,
        rate_hz,
    )
}

fn feller_buncher_run(approach: u8, reflection: ReflectionMode, rate_hz: f64) -> Run {
    let machine = feller_buncher_machine();
    let Arm::FellerBuncher(arm) = machine.arm else {
        panic!("feller-buncher")
    };
    let p = FellerBuncherGravity::parameters(arm.chain(), &links::<5>(&machine)).unwrap();
    let model = Box::new(Parameterised {
        model: FellerBuncherGravity,
        parameters: p,
    });
    match approach {
        1 => run(
            &machine,
            *arm.chain(),
            Approach1(arm),
            arm,
            model,
            ControlMode::Rate,
            reflection,
            rate_hz,
        ),
        _ => run(
            &machine,
            *arm.chain(),
            Approach2(arm),
            arm,
            model,
            ControlMode::Rate,
            reflection,
            rate_hz,
        ),
    }
}

#[test]
fn the_excavator_runs_every_mode_within_bounds() {
    for (_, reflection) in ReflectionMode::ALL {
        for mode in [ControlMode::Rate, ControlMode::Position] {
            let r = excavator_run(mode, reflection, 200.0);
            assert!(
                r.final_rate < 1e-9,
                "{mode:?}/{reflection:?}: halted smoothly after release, rate {}",
                r.final_rate
            );
            assert!(
                r.peak_contact_n > 1e3,
                "{mode:?}/{reflection:?}: the bucket reached the ground ({} N)",
                r.peak_contact_n
            );
        }
    }
    let fast = excavator_run(ControlMode::Rate, ReflectionMode::Stiffness, 1000.0);
    assert_eq!(fast.ticks, 4500);
}

#[test]
fn the_feller_buncher_runs_every_mode_by_both_approaches() {
    for approach in [1, 2] {
        for (_, reflection) in ReflectionMode::ALL {
            let r = feller_buncher_run(approach, reflection, 200.0);
            assert!(
                r.final_rate < 1e-9,
                "approach {approach}/{reflection:?}: rate {}",
                r.final_rate
            );
        }
    }
    feller_buncher_run(1, ReflectionMode::Stiffness, 1000.0);
}

#[test]
fn the_same_inputs_give_the_same_bits() {
    let a = excavator_run(
        ControlMode::Rate,
        ReflectionMode::ImpedanceIdentification,
        500.0,
    );
    let b = excavator_run(
        ControlMode::Rate,
        ReflectionMode::ImpedanceIdentification,
        500.0,
    );
    assert_eq!(a.bits, b.bits);
    let _ = a.boundary_ticks;
}
