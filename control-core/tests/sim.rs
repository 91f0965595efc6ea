//! The simulated machine behaves like the machines of the thesis's experiments: at rest its
//! chamber pressures balance g(q) through the linkages; a boom step response oscillates in
//! pressure and settles (figs 6.56–6.58); in static ground contact the force estimator
//! agrees with the true wrench; the tip-over margin matches a hand computation; faults
//! read as specified; a tree is grabbed, cut, carried and bunched; runs are bit-identical.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]
#![allow(
    clippy::needless_range_loop,
    reason = "several per-joint arrays are indexed together"
)]

use control_core::description::MachineFile;
use control_core::dynamics::{ExcavatorGravity, JointMotion, Parameterised, gravity_torques};
use control_core::estimation::ForceEstimator;
use control_core::kinematics::{DhChain, Excavator, FellerBuncher};
use control_core::machine::{Actuator, Arm, LinkInertia, Machine};
use control_core::sim::{
    Channel, Environment, Fault, FaultKind, Ground, MachineSim, Sensors, Tree, TreeState,
    WorldEvent, tip_over,
};
use nalgebra::{Vector2, Vector3};
use std::f64::consts::PI;

fn load(text: &str) -> Machine {
    toml::from_str::<MachineFile>(text)
        .unwrap()
        .into_machine()
        .unwrap()
}

fn excavator() -> (Machine, Excavator) {
    let m = load(include_str!("../../assets/machines/excavator-cat215.toml"));
    let Arm::Excavator(arm) = m.arm else {
        panic!("excavator")
    };
    (m, arm)
}

fn feller_buncher() -> (Machine, FellerBuncher) {
    let m = load(include_str!(
        "../../assets/machines/feller-buncher-cat325.toml"
    ));
    let Arm::FellerBuncher(arm) = m.arm else {
        panic!("feller-buncher")
    };
    (m, arm)
}

fn ground(machine: &Machine) -> Ground {
    Ground {
        height_m: -machine.undercarriage.base_height_m,
        stiffness_n_per_m: 2e6,
        damping_n_s_per_m: 5e4,
        friction: 0.6,
        digging_n_per_m: 1e5,
    }
}

fn home<const N: usize>(machine: &Machine) -> [f64; N] {
    machine.home_rad().try_into().unwrap()
}

/// Holds `machine` at home for 5 s and checks that every cylinder's chamber pressures hold
/// g(q) through its linkage; returns the boom's head and rod pressures (Pa) and
/// `(dl/dθ)/g_boom(q)` (m/rad per N·m), for a check of the boom by hand.
fn held_at_home<const N: usize>(machine: &Machine, chain: DhChain<N>) -> (f64, f64, f64) {
    let q0 = home::<N>(machine);
    let mut sim = MachineSim::new(
        machine,
        chain,
        q0,
        Environment::empty(0.1),
        Sensors::ideal(),
    )
    .unwrap();
    for _ in 0..5000 {
        sim.step(&q0, 1e-3).unwrap();
    }
    for j in 0..N {
        assert!(
            (sim.joints_rad()[j] - q0[j]).abs() < 0.2f64.to_radians(),
            "{}: joint {j} drifted to {}",
            machine.id,
            sim.joints_rad()[j]
        );
    }
    let links: [LinkInertia; N] = machine.links.clone().try_into().unwrap();
    let g = gravity_torques(&chain, &links, sim.joints_rad());
    let pressures = sim.pressures_pa();
    for j in 1..N {
        let held = machine.actuators[j]
            .load(sim.joints_rad()[j], pressures[j][0], pressures[j][1])
            .unwrap()
            .joint_torque_nm;
        assert!(
            (held - g[j]).abs() < 0.03 * g[j].abs().max(5e3),
            "{} joint {j}: pressures hold {held} N·m, g(q) = {} N·m",
            machine.id,
            g[j]
        );
    }
    let Actuator::Cylinder { linkage, .. } = &machine.actuators[1] else {
        panic!("a boom cylinder");
    };
    let dl_dtheta = linkage
        .geometry(sim.joints_rad()[1])
        .unwrap()
        .dl_dtheta_m_per_rad;
    (pressures[1][0], pressures[1][1], dl_dtheta / g[1])
}

/// Every joint driven at once towards set-points far off asks more than the pump has: the
/// pump shares its flow, and what the valves take never exceeds what it delivers (the
/// demands are taken at the openings the spools will have over the substep, the ones the
/// valves meter with; taken at the openings before, the sum ran 0.2 % over).
#[test]
fn a_pump_short_of_flow_never_delivers_more_than_it_has() {
    let (machine, arm) = feller_buncher();
    let q0: [f64; 5] = home(&machine);
    let mut sim = MachineSim::new(
        &machine,
        *arm.chain(),
        q0,
        Environment::empty(0.1),
        Sensors::ideal(),
    )
    .unwrap();
    let max_flow = machine.hydraulics.pump.max_flow_m3_per_s;
    let (mut highest, mut short) = (0.0f64, 0usize);
    for k in 0..3000 {
        // Each joint reverses its far set-point every 0.7 s.
        let sign = if (k / 700) % 2 == 0 { 1.0 } else { -1.0 };
        let setpoints: [f64; 5] =
            std::array::from_fn(|j| q0[j] + sign * 0.5 * (1.0 - 0.1 * j as f64));
        sim.step(&setpoints, 1e-3).unwrap();
        let pump = sim.pump();
        highest = highest.max(pump.flow_m3_per_s);
        short += usize::from(pump.share < 1.0);
    }
    assert!(short > 100, "the pump was short of flow on {short} ticks");
    assert!(
        highest <= max_flow * (1.0 + 1e-9),
        "{} L/min from a pump of {} L/min",
        highest * 6e4,
        max_flow * 6e4
    );
}

#[test]
fn at_rest_the_chambers_balance_gravity_through_the_linkages() {
    const IN2: f64 = 0.0254 * 0.0254;
    let (excavator, arm) = excavator();
    let (head, rod, arm_per_g) = held_at_home(&excavator, *arm.chain());
    // Table 6.3's boom row is the two cylinders' total (31.80 / 19.92 in²): those areas, and
    // no more, hold the boom's g(q). Counting the row twice would halve the pressures.
    let force = head * 31.80 * IN2 - rod * 19.92 * IN2;
    assert!(
        (force * arm_per_g - 1.0).abs() < 0.03,
        "excavator boom: {head} / {rod} Pa on the table's areas give {force} N, {} of g(q)",
        force * arm_per_g
    );
    assert!(
        (10e6..20e6).contains(&head),
        "excavator boom holding pressure at home {head} Pa (about 14 MPa)"
    );
    let (feller_buncher, head_arm) = feller_buncher();
    let (head, rod, arm_per_g) = held_at_home(&feller_buncher, *head_arm.chain());
    // Table 6.4 gives one boom cylinder's bore and rod (120 / 85 mm); the carrier has three.
    let (bore, rod_d) = (0.120f64, 0.085f64);
    let head_area = 3.0 * PI / 4.0 * bore * bore;
    let rod_area = 3.0 * PI / 4.0 * (bore * bore - rod_d * rod_d);
    let force = head * head_area - rod * rod_area;
    assert!(
        (force * arm_per_g - 1.0).abs() < 0.03,
        "feller-buncher boom: {head} / {rod} Pa give {force} N, {} of g(q)",
        force * arm_per_g
    );
}

#[test]
fn a_boom_step_oscillates_in_pressure_and_settles() {
    let (machine, arm) = feller_buncher();
    let q0 = home::<5>(&machine);
    let mut sim = MachineSim::new(
        &machine,
        *arm.chain(),
        q0,
        Environment::empty(0.4),
        Sensors::ideal(),
    )
    .unwrap();
    let mut target = q0;
    target[1] += 8f64.to_radians();
    let mut head = Vec::new();
    for _ in 0..4000 {
        sim.step(&target, 1e-3).unwrap();
        head.push(sim.pressures_pa()[1][0]);
    }
    assert!(
        (sim.joints_rad()[1] - target[1]).abs() < 0.3f64.to_radians(),
        "boom at {}°",
        sim.joints_rad()[1].to_degrees()
    );
    // Fig 6.56: the head pressure rings while the boom starts and stops (the servo's shaped
    // reference starts and stops it smoothly, so it rings less than a raw step would).
    let transient = &head[..2500];
    let mean = transient.iter().sum::<f64>() / transient.len() as f64;
    let swing = transient
        .iter()
        .fold(0.0f64, |m, p| m.max((p - mean).abs()));
    let crossings = transient
        .windows(2)
        .filter(|w| (w[0] - mean).signum() != (w[1] - mean).signum())
        .count();
    assert!(
        swing > 1e6 && crossings >= 3,
        "pressure swing {swing} Pa, {crossings} crossings"
    );
}

#[test]
fn in_static_ground_contact_the_estimate_matches_the_true_wrench() {
    let (machine, arm) = excavator();
    let q0 = home::<4>(&machine);
    let mut environment = Environment::empty(0.1);
    environment.ground = Some(ground(&machine));
    let mut sim =
        MachineSim::new(&machine, *arm.chain(), q0, environment, Sensors::ideal()).unwrap();
    // Lower the boom slowly until the bucket presses 30 kN into the soil, then hold the
    // joints where they are: static contact.
    let mut target = q0;
    while sim.contact().force_n.z < 30e3 {
        target[1] -= 2e-5;
        sim.step(&target, 1e-3).unwrap();
        assert!(sim.time_s() < 60.0, "never reached the ground");
    }
    let hold = *sim.joints_rad();
    for _ in 0..3000 {
        sim.step(&hold, 1e-3).unwrap();
    }
    let force = sim.contact().force_n;
    assert!(force.z > 10e3, "pressing on the ground: {force}");
    let links: [LinkInertia; 4] = machine.links.clone().try_into().unwrap();
    let model = Box::new(Parameterised {
        model: ExcavatorGravity,
        parameters: ExcavatorGravity::parameters(arm.chain(), &links),
    });
    let estimator = ForceEstimator::new(&machine, arm, model).unwrap();
    let estimate = estimator
        .estimate(
            &JointMotion::at_rest(*sim.joints_rad()),
            &sim.pressures_pa(),
        )
        .unwrap();
    // The tool pushes down on the ground with −force (operator coordinates r, θ·r, z).
    let tip = sim.tool_point();
    let radial = Vector3::new(tip.x, tip.y, 0.0).normalize();
    let truth = [
        -force.dot(&radial),
        -force.dot(&Vector3::z().cross(&radial)),
        -force.z,
    ];
    let error = ((estimate.unsaturated_force[0] - truth[0]).powi(2)
        + (estimate.unsaturated_force[2] - truth[2]).powi(2))
    .sqrt();
    assert!(
        error < 0.05 * force.norm(),
        "estimate {:?} vs true {truth:?}",
        estimate.unsaturated_force
    );
    assert!(
        sim.joint_rates().iter().all(|r| r.abs() < 1e-3),
        "at rest: {:?}",
        sim.joint_rates()
    );
}

#[test]
fn the_tip_over_margin_matches_the_moment_balance() {
    let (machine, arm) = excavator();
    let links: [LinkInertia; 4] = machine.links.clone().try_into().unwrap();
    let u = machine.undercarriage;
    let q = [0.0, 0.0, -0.6, -0.4]; // reaching forward along X0
    let tool = arm.chain().end_in_base(&q).translation.vector;
    let unloaded = tip_over(arm.chain(), &links, &u, &q, &tool, &Vector3::zeros());
    // By hand: the centre of pressure is the total centre of mass projected on the ground.
    let frames = arm.chain().frames(&q);
    let (mut mass, mut moment_x) = (u.mass_kg, u.mass_kg * u.com_in_base_m.x);
    for (f, l) in frames.iter().zip(&links) {
        mass += l.mass_kg;
        moment_x += l.mass_kg * (f * nalgebra::Point3::from(l.com_in_link_m)).x;
    }
    assert!((unloaded.centre_of_pressure_m[0] - moment_x / mass).abs() < 1e-9);
    // A load hanging at the tool moves the centre of pressure forward until the machine tips.
    let mut margins = Vec::new();
    for kn in [0.0, 20.0, 40.0, 60.0, 80.0, 100.0] {
        let pull = Vector3::new(0.0, 0.0, -kn * 1e3);
        margins.push(tip_over(arm.chain(), &links, &u, &q, &tool, &pull).margin_m);
    }
    assert!(margins.windows(2).all(|w| w[1] < w[0]), "{margins:?}");
    assert!(margins[0] > 0.0 && margins[5] < 0.0, "{margins:?}");
}

#[test]
fn a_carried_payload_counts_in_the_margin_as_its_weight_at_the_tool() {
    let (machine, arm) = excavator();
    let links: [LinkInertia; 4] = machine.links.clone().try_into().unwrap();
    let q = [0.0, 0.3, -0.9, -0.6];
    let mut sim = MachineSim::new(
        &machine,
        *arm.chain(),
        q,
        Environment::empty(0.1),
        Sensors::ideal(),
    )
    .unwrap();
    let empty = sim.tip_over().margin_m;
    sim.set_payload(1500.0);
    sim.step(&q, 1e-3).unwrap();
    let loaded = *sim.tip_over();
    // The same margin as the load's weight hanging at the tool point, arm where it is now.
    let tool = sim.tool_point();
    let weight = Vector3::new(0.0, 0.0, -1500.0 * 9.806_65);
    let expected = tip_over(
        arm.chain(),
        &links,
        &machine.undercarriage,
        sim.joints_rad(),
        &tool,
        &weight,
    );
    assert!(
        (loaded.margin_m - expected.margin_m).abs() < 1e-9,
        "{loaded:?} vs {expected:?}"
    );
    assert!(
        loaded.margin_m < empty - 0.1,
        "{empty} → {}",
        loaded.margin_m
    );
}

#[test]
fn faults_read_as_specified() {
    let mut sensors = Sensors::<2>::ideal();
    sensors.faults = vec![
        Fault {
            channel: Channel::Joint(0),
            kind: FaultKind::Stuck,
            start_s: 1.0,
            end_s: 2.0,
        },
        Fault {
            channel: Channel::Joint(1),
            kind: FaultKind::NotANumber,
            start_s: 1.0,
            end_s: 2.0,
        },
        Fault {
            channel: Channel::Pressure(0, 0),
            kind: FaultKind::Dropout,
            start_s: 1.0,
            end_s: 2.0,
        },
        Fault {
            channel: Channel::Pressure(1, 1),
            kind: FaultKind::Spike { amplitude: 40e6 },
            start_s: 1.0,
            end_s: 2.0,
        },
    ];
    let p = [[10e6, 2e6], [8e6, 3e6]];
    let (before, _) = sensors.measure(0.5, &[0.1, 0.2], &p);
    assert_eq!(before, [0.1, 0.2]);
    let (joints, pressures) = sensors.measure(1.0, &[0.3, 0.4], &p);
    assert_eq!(joints[0], 0.1, "stuck at the last good value");
    assert!(joints[1].is_nan());
    assert_eq!(pressures[0][0], 0.0, "dropout");
    assert_eq!(pressures[1][1], 3e6 + 40e6, "a spike at the fault's start");
    let (after, _) = sensors.measure(2.5, &[0.3, 0.4], &p);
    assert_eq!(after, [0.3, 0.4], "faults end");
    let mut noisy = Sensors::<1>::new(7);
    let (q, _) = noisy.measure(0.0, &[0.123_456_789], &[[1e6, 1e6]]);
    let step = std::f64::consts::TAU / 65536.0;
    assert!(
        ((q[0] / step) - (q[0] / step).round()).abs() < 1e-9
            && (q[0] - 0.123_456_789).abs() <= step / 2.0
    );
}

#[test]
fn a_tree_is_grabbed_cut_carried_and_bunched() {
    let (machine, arm) = feller_buncher();
    let q0 = home::<5>(&machine);
    let mut environment = Environment::empty(0.4);
    environment.ground = Some(ground(&machine));
    let head = arm.chain().end_in_base(&q0).translation.vector;
    let tree = Tree {
        base_m: Vector2::new(head.x + 0.3, head.y),
        diameter_m: 0.35,
        height_m: 18.0,
        state: TreeState::Standing,
    };
    environment.trees.push(tree);
    // Lower the head to cutting height (1 m above the ground) first.
    let mut sim =
        MachineSim::new(&machine, *arm.chain(), q0, environment, Sensors::ideal()).unwrap();
    let mut target = q0;
    while sim.tool_point().z > -machine.undercarriage.base_height_m + 1.0 {
        target[1] -= 2e-4;
        target[3] += 2e-4;
        sim.step(&target, 1e-3).unwrap();
        assert!(sim.time_s() < 20.0, "never reached cutting height");
    }
    assert_eq!(sim.grab(), Some(WorldEvent::Grabbed(0)));
    sim.environment.saw_running = true;
    let mut cut_at = None;
    for _ in 0..6000 {
        if let Some(WorldEvent::Cut(0)) = sim.step(&target, 1e-3).unwrap().world {
            cut_at = Some(sim.time_s());
        }
    }
    let cut_at = cut_at.expect("the saw cut through");
    assert!(cut_at > 2.0, "a 0.35 m trunk at 0.12 m/s takes about 3 s");
    // Cut free, the tree rides in the head as its payload (its weight is the machine's now,
    // not a contact force), and leaves with it.
    assert_eq!(sim.payload_kg(), tree.mass_kg());
    assert_eq!(sim.contact().force_n, Vector3::zeros());
    assert_eq!(sim.release(), Some(WorldEvent::Bunched(0)));
    assert_eq!(sim.environment.trees[0].state, TreeState::Bunched);
    assert_eq!(sim.payload_kg(), 0.0);
}

#[test]
fn the_same_run_gives_the_same_bits() {
    let run = || {
        let (machine, arm) = excavator();
        let q0 = home::<4>(&machine);
        let mut environment = Environment::empty(0.1);
        environment.ground = Some(ground(&machine));
        let mut sim =
            MachineSim::new(&machine, *arm.chain(), q0, environment, Sensors::new(42)).unwrap();
        let mut target = q0;
        let mut readings = Vec::new();
        for k in 0..3000 {
            target[1] -= 5e-5;
            target[0] += 1e-4 * (f64::from(k) * 0.01).sin();
            sim.step(&target, 1e-3).unwrap();
            let (q, p) = sim.measure();
            readings.push(q[1].to_bits() ^ p[1][0].to_bits());
        }
        (sim.joints_rad().map(f64::to_bits), readings)
    };
    assert_eq!(run(), run());
}

#[test]
fn with_the_valves_neutral_the_oil_holds_the_arm_and_the_servos_resume_smoothly() {
    let (machine, arm) = excavator();
    let q0 = home::<4>(&machine);
    let mut sim = MachineSim::new(
        &machine,
        *arm.chain(),
        q0,
        Environment::empty(0.1),
        Sensors::ideal(),
    )
    .unwrap();
    let mut target = q0;
    target[1] += 5f64.to_radians();
    for _ in 0..300 {
        sim.step(&target, 1e-3).unwrap(); // moving when the e-stop comes
    }
    let stopped_at = *sim.joints_rad();
    let mut tail_rate = [0.0f64; 4];
    let mut motion: Vec<[f64; 4]> = Vec::with_capacity(2000);
    for k in 0..2000 {
        sim.step_neutral(1e-3).unwrap();
        motion.push(*sim.joints_rad());
        if k >= 1800 {
            for j in 0..4 {
                tail_rate[j] = tail_rate[j].max(sim.joint_rates()[j].abs());
            }
        }
    }
    // Where joint j rests while it still bounces on its oil (the boom at about 1.8 Hz), half
    // a second after the stop and at the end: the middle of the bounce from three turning
    // points e₀, e₁, e₂ in a row (each a reversal by more than 1 mrad), (e₀ + 2e₁ + e₂)/4,
    // free of the bounce's phase and, to second order, of its decay; the first three and the
    // last three (at least four in all, so the two differ). Where the bounce has died down
    // (no turning point in the last 0.3 s) the end is the mean of the last 0.2 s, and with
    // no bounce at all the start is the sample at 0.5 s.
    let rests = |j: usize| {
        let mut turns = Vec::new();
        let (mut extreme, mut rising) = (motion[500][j], None);
        for (k, q) in motion.iter().enumerate().skip(500) {
            let q = q[j];
            match rising {
                None if (q - extreme).abs() > 1e-3 => (rising, extreme) = (Some(q > extreme), q),
                Some(up) if (q > extreme) == up => extreme = q,
                Some(up) if (q - extreme).abs() > 1e-3 => {
                    turns.push((k, extreme));
                    (rising, extreme) = (Some(!up), q);
                }
                _ => {}
            }
        }
        let middle = |e: &[(usize, f64)]| (e[0].1 + 2.0 * e[1].1 + e[2].1) / 4.0;
        let tail = &motion[motion.len() - 200..];
        let tail_mean = tail.iter().map(|q| q[j]).sum::<f64>() / tail.len() as f64;
        let start = if turns.len() >= 3 {
            middle(&turns[..3])
        } else {
            motion[500][j]
        };
        let end = match turns.last() {
            Some(&(k, _)) if turns.len() >= 4 && k >= motion.len() - 300 => {
                middle(&turns[turns.len() - 3..])
            }
            _ => tail_mean,
        };
        (start, end, turns.len())
    };
    for j in 1..4 {
        // The boom coasts while its spool closes (30 ms) and its oil takes up its momentum,
        // then the shut chambers hold it: the middle of its bounce does not creep.
        let (settled, at_end, turns) = rests(j);
        let coast = (settled - stopped_at[j]).abs();
        let drift = (at_end - settled).abs();
        assert!(
            coast < 1.5f64.to_radians() && drift < 0.1f64.to_radians(),
            "joint {j} coasted {coast} rad and then moved {drift} rad with the valves shut \
             ({turns} turning points)"
        );
    }
    // Resuming at the measured joints: no lurch beyond the arm's own bounce on its oil.
    let here = *sim.joints_rad();
    for _ in 0..500 {
        sim.step(&here, 1e-3).unwrap();
        for j in 0..4 {
            let rate = sim.joint_rates()[j].abs();
            assert!(
                rate <= 2.0 * tail_rate[j] + 0.01,
                "joint {j} lurches at {rate} (bounce {})",
                tail_rate[j]
            );
            assert!((sim.joints_rad()[j] - here[j]).abs() < 0.5f64.to_radians());
        }
    }
}
