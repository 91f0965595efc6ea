//! A live session's loop on its own thread at 1 kHz against the simulated excavator: it
//! starts disabled and holds; the operator's joystick drives it once enabled; stale input
//! halts it; the e-stop takes effect in the tick that receives it, is latched against enable,
//! and after reset and enable the controller restarts from the measured joints; an e-stop or
//! a disable is never refused and takes effect within a tick under a flood of input.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use control_core::sim::{Environment, MachineSim, Sensors};
use hydrotwin::session::backend::SimBackend;
use hydrotwin::session::live::{SessionCommand, SessionCore, SessionHandle, Snapshot, spawn};
use hydrotwin::session::safety::SafetyState;
use std::time::{Duration, Instant};

mod common;

fn excavator_session() -> SessionHandle {
    let (machine, arm, q0, controller) = common::excavator_at_home();
    let sim = MachineSim::new(
        &machine,
        *arm.chain(),
        q0,
        Environment::empty(0.1),
        Sensors::new(1),
    )
    .unwrap();
    spawn(Box::new(
        SessionCore::new(controller, Box::new(SimBackend::new(sim)), None, 1000.0).unwrap(),
    ))
    .unwrap()
}

/// Drains snapshots for `duration`, sending `joystick` every 10 ms if given.
fn run_for(
    session: &mut SessionHandle,
    duration: Duration,
    joystick: Option<SessionCommand>,
) -> Vec<Snapshot> {
    let start = Instant::now();
    let mut last_sent = None::<Instant>;
    let mut out = Vec::new();
    while start.elapsed() < duration {
        if let Some(command) = joystick
            && last_sent.is_none_or(|t| t.elapsed() >= Duration::from_millis(10))
        {
            session.send(command).unwrap();
            last_sent = Some(Instant::now());
        }
        while let Ok(s) = session.snapshots.try_recv() {
            out.push(s);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    out
}

fn up() -> SessionCommand {
    let mut pose = [0.0; 6];
    pose[2] = 4e-3; // z: up at most of full scale
    SessionCommand::Joystick {
        pose,
        velocity: [0.0; 6],
        deadman: true,
    }
}

#[test]
fn the_session_loop_drives_halts_and_stops_safely() {
    let mut session = excavator_session();
    let idle = run_for(&mut session, Duration::from_millis(200), None);
    assert!(idle.len() > 100, "{} snapshots in 200 ms", idle.len());
    assert!(idle.iter().all(|s| s.safety == SafetyState::Disabled));
    let z0 = idle.last().unwrap().target[2];

    session.send(SessionCommand::Enable).unwrap();
    let driving = run_for(&mut session, Duration::from_millis(600), Some(up()));
    assert!(driving.iter().any(|s| s.safety == SafetyState::Running));
    let z1 = driving.last().unwrap().target[2];
    assert!(z1 > z0 + 0.05, "the bucket target rose: {z0} → {z1}");

    // No more joystick input: after the 100 ms timeout the target halts and holds.
    let stale = run_for(&mut session, Duration::from_millis(500), None);
    let timed_out: Vec<&Snapshot> = stale
        .iter()
        .filter(|s| s.safety == SafetyState::StreamLost)
        .collect();
    assert!(timed_out.len() > 200, "{} ticks timed out", timed_out.len());
    let settled = &timed_out[timed_out.len() - 100..];
    let spread = settled
        .iter()
        .map(|s| s.target[2])
        .fold(f64::NEG_INFINITY, f64::max)
        - settled
            .iter()
            .map(|s| s.target[2])
            .fold(f64::INFINITY, f64::min);
    assert!(spread < 1e-9, "the target holds: spread {spread}");

    // E-stop: in effect in the very tick that applied it.
    session.send(SessionCommand::EStop).unwrap();
    let after = run_for(&mut session, Duration::from_millis(100), None);
    let applied = std::iter::from_fn(|| session.applied.try_recv().ok())
        .find(|a| a.command == SessionCommand::EStop)
        .expect("the e-stop was applied");
    let tick = after.iter().find(|s| s.tick == applied.tick).unwrap();
    assert_eq!(tick.safety, SafetyState::EStopped);
    assert!(
        after
            .iter()
            .filter(|s| s.tick >= applied.tick)
            .all(|s| s.safety == SafetyState::EStopped)
    );

    // Enable is refused while latched.
    session.send(SessionCommand::Enable).unwrap();
    run_for(&mut session, Duration::from_millis(20), None);
    let refused = std::iter::from_fn(|| session.applied.try_recv().ok())
        .find(|a| a.command == SessionCommand::Enable)
        .unwrap();
    assert!(refused.refused.is_some());

    // Reset, enable, drive: the first running tick starts from the measured joints.
    session.send(SessionCommand::Reset).unwrap();
    session.send(SessionCommand::Enable).unwrap();
    let resumed = run_for(&mut session, Duration::from_millis(300), Some(up()));
    let first = resumed
        .iter()
        .find(|s| s.safety == SafetyState::Running)
        .expect("running again");
    for j in 0..4 {
        assert!(
            (first.setpoints_rad[j] - first.joints_rad[j]).abs() < 2e-3,
            "joint {j}: set-point {} vs measured {}",
            first.setpoints_rad[j],
            first.joints_rad[j]
        );
    }
    let timing = session.stop().unwrap();
    assert!(timing.ticks > 1000, "{timing:?}");
}

/// Issue 18 item 3: while a client floods joystick input as fast as it can (the queue full
/// most of the time), a supervisor's e-stop and a disable are accepted every time and in
/// effect within a few ticks, and the loop keeps its timing. Before, they shared the 256-slot queue with the input and came
/// back "the session's command queue is full" in 1 of 5–7 trials.
#[test]
fn an_estop_is_never_refused_under_a_flood_of_input() {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    let mut session = excavator_session();
    let flooder = session.commander();
    let supervisor = session.commander();
    let stop = Arc::new(AtomicBool::new(false));
    let stop_flood = Arc::clone(&stop);
    let flood = std::thread::spawn(move || {
        let (mut sent, mut full) = (0u64, 0u64);
        while !stop_flood.load(Ordering::Relaxed) {
            match flooder.send(up()) {
                Ok(()) => sent += 1,
                Err(_) => full += 1,
            }
        }
        (sent, full)
    });
    for (trial, safety) in [SessionCommand::EStop, SessionCommand::Disable]
        .into_iter()
        .cycle()
        .take(20)
        .enumerate()
    {
        for command in [SessionCommand::Reset, SessionCommand::Enable] {
            while session.send(command).is_err() {
                std::thread::sleep(Duration::from_micros(100)); // queued: the flood may fill it
            }
        }
        let before = run_for(&mut session, Duration::from_millis(30), None);
        let last_tick = before.last().map_or(0, |s| s.tick);
        supervisor
            .send(safety)
            .unwrap_or_else(|e| panic!("trial {trial}: {safety:?} refused: {e}"));
        let expected = if safety == SessionCommand::EStop {
            SafetyState::EStopped
        } else {
            SafetyState::Disabled
        };
        // Long enough to see it even on a loaded machine (the bound below is in ticks).
        let after = run_for(&mut session, Duration::from_millis(100), None);
        let first = after
            .iter()
            .find(|s| s.safety == expected)
            .unwrap_or_else(|| panic!("trial {trial}: never {expected:?}"));
        // Within a few ticks of the last snapshot read before it was sent (that one lags the
        // loop by a tick or two; the loop reads the flag every tick).
        assert!(
            first.tick <= last_tick + 5,
            "trial {trial}: {expected:?} from tick {} (the last before it {last_tick})",
            first.tick
        );
        assert!(
            after
                .iter()
                .filter(|s| s.tick >= first.tick)
                .all(|s| s.safety == expected),
            "trial {trial}"
        );
    }
    stop.store(true, Ordering::Relaxed);
    let (sent, full) = flood.join().unwrap();
    assert!(
        full > 0 && sent > 1000,
        "the flood filled the queue: {sent} sent, {full} refused"
    );
    // The loop kept its timing under the flood: p99 within 1 ms of the 1 ms period, the
    // load test's criterion.
    let timing = session.stop().unwrap();
    eprintln!("under the flood: {sent} sent, {full} refused; loop {timing:?}");
    assert!(timing.period_error_p99_us <= 1000, "{timing:?}");
}

/// A restart (a trainer's, of a scenario) puts the simulated machine and its world back as
/// they were at the start, disabled: the truth at the next tick is the start pose again;
/// a machine over UDP refuses it.
#[test]
fn a_restart_puts_the_simulated_machine_back_at_its_start() {
    use hydrotwin::launch::{BackendChoice, session_core, soil};
    let machine = hydrotwin::machines::load("excavator-cat215").unwrap();
    let choice = BackendChoice::Sim {
        world: soil(&machine),
        start_rad: None,
        payload_kg: 0.0,
        seed: 7,
    };
    let mut core = session_core(&machine, 1000.0, choice, None).unwrap();
    let home = machine.home_rad();
    let mut now_ns = 0u64;
    let mut tick = 0u64;
    let mut step = |core: &mut Box<dyn hydrotwin::session::live::SessionTick>,
                    commands: &[SessionCommand]| {
        for c in commands {
            core.apply(*c, tick, now_ns);
        }
        let s = core.step(tick, now_ns);
        tick += 1;
        now_ns += 1_000_000;
        s
    };
    step(&mut core, &[SessionCommand::Enable]);
    let push = SessionCommand::Joystick {
        pose: [0.004, 0.0, 0.004, 0.0, 0.0, 0.0],
        velocity: [0.0; 6],
        deadman: true,
    };
    let mut s = step(&mut core, &[push]);
    for _ in 0..1500 {
        s = step(&mut core, &[push]);
    }
    let moved = s.truth.unwrap().joints_rad;
    assert_eq!(s.safety, SafetyState::Running);
    assert!(
        (0..home.len()).any(|j| (moved[j] - home[j]).abs() > 0.02),
        "driven away from home: {moved:?}"
    );
    let s = step(&mut core, &[SessionCommand::Restart]);
    let truth = s.truth.unwrap();
    for (j, q) in home.iter().enumerate() {
        assert_eq!(truth.joints_rad[j], *q, "joint {j} back at its start");
    }
    assert_eq!(s.safety, SafetyState::Disabled);
    // Enabled again, the loop starts from the start pose: its measurements, its set-points
    // and its target there, not where the machine was before the restart.
    let still = SessionCommand::Joystick {
        pose: [0.0; 6],
        velocity: [0.0; 6],
        deadman: true,
    };
    for _ in 0..300 {
        step(&mut core, &[]);
    }
    step(&mut core, &[SessionCommand::Enable, still]);
    let mut s = step(&mut core, &[still]);
    for _ in 0..500 {
        s = step(&mut core, &[still]);
    }
    assert_eq!(s.safety, SafetyState::Running);
    let truth = s.truth.unwrap().joints_rad;
    for (j, q) in home.iter().enumerate() {
        assert!(
            (s.joints_rad[j] - q).abs() < 0.01,
            "joint {j} measured {} at home {q}",
            s.joints_rad[j]
        );
        assert!(
            (s.setpoints_rad[j] - q).abs() < 0.01,
            "joint {j} set-point {} at home {q}",
            s.setpoints_rad[j]
        );
        assert!(
            (truth[j] - q).abs() < 0.01,
            "joint {j} held at home: {} against {q}",
            truth[j]
        );
    }
    // A real machine is not restarted from here.
    let address = "127.0.0.1:9".parse().unwrap();
    let key = hydrotwin::hardware::protocol::LinkKey::new([7; 32]);
    let mut hardware = session_core(
        &machine,
        1000.0,
        BackendChoice::Hardware {
            machine: address,
            key,
        },
        None,
    )
    .unwrap();
    let applied = hardware.apply(SessionCommand::Restart, 0, 0);
    assert_eq!(
        applied.refused,
        Some(hydrotwin::session::safety::SafetyRefusal::NotRestartable)
    );
}
