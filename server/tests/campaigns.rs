//! Fault campaigns on the session's own control tick (`SessionTick`, the code the loop thread
//! runs), driven on a simulated 1 kHz clock, faster than real time: many random cuts of the
//! operator's stream, the e-stop in every control and reflection mode, the deadman released
//! mid-motion, sensor faults. Each has a pass criterion that can fail (docs/safety.md).

#![allow(
    clippy::too_many_lines,
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report; each test reads as one story, end to end"
)]

use control_core::controller::{ControlMode, ReflectionMode};
use control_core::sim::{Channel, Environment, FaultKind, MachineEvent, StrokeEnd};
use hydrotwin::scenario::FaultKindName;
use hydrotwin::session::live::SessionCommand;
use hydrotwin::session::safety::{SafetyRefusal, SafetyState};

mod campaign;
use campaign::{Random, Session, TICK_NS, TIMEOUT_TICKS, finite};

/// 1 000 cuts of the operator's stream at random phases of random publishing periods: each
/// halts within the timeout and one tick of the last message, stays halted (latched) while
/// the stream comes back, and drives again only after a fresh enable; the target then holds.
#[test]
fn a_thousand_cuts_of_the_operator_stream_halt_and_latch_every_time() {
    let mut s = Session::new("excavator-cat215", 7);
    let mut rng = Random(0x9e37_79b9_7f4a_7c15);
    s.input([0.0; 6], true);
    assert_eq!(s.apply(SessionCommand::Enable), None);
    let mut halts = Vec::with_capacity(1000);
    for cut in 0..1000 {
        // Drive: a random handle, published every 5 to 40 ms, for 20 to 200 ms.
        let period = rng.range(5, 41);
        let phase = rng.range(0, period);
        let pose = [
            rng.unit() * 0.8,
            rng.unit() * 0.8,
            rng.unit() * 0.8,
            0.0,
            rng.unit() * 0.8,
            0.0,
        ];
        let drive = rng.range(20, 201);
        let mut last_input = s.tick;
        s.input(pose, true);
        for k in 0..drive {
            if k % period == phase {
                s.input(pose, true);
                last_input = s.tick;
            }
            let snap = s.step();
            assert_eq!(
                snap.safety,
                SafetyState::Running,
                "cut {cut}: driving at tick {}",
                snap.tick
            );
        }
        // Cut: step until it halts.
        let halted = loop {
            let snap = s.step();
            if snap.safety != SafetyState::Running {
                assert_eq!(snap.safety, SafetyState::StreamLost, "cut {cut}");
                break snap.tick;
            }
            assert!(
                snap.tick <= last_input + TIMEOUT_TICKS + 1,
                "cut {cut}: still running at tick {}",
                snap.tick
            );
        };
        let after = halted - last_input;
        assert!(
            (TIMEOUT_TICKS..=TIMEOUT_TICKS + 1).contains(&after),
            "cut {cut}: halted {after} ticks after the last message (timeout {TIMEOUT_TICKS})"
        );
        halts.push(after);
        // The stream comes back: still halted, whatever it says.
        for k in 0..rng.range(5, 60) {
            if k % 10 == 0 {
                s.input(pose, true);
            }
            assert_eq!(
                s.step().safety,
                SafetyState::StreamLost,
                "cut {cut}: latched"
            );
        }
        // Enabled again: it drives.
        s.input(pose, true);
        assert_eq!(s.apply(SessionCommand::Enable), None);
        assert_eq!(
            s.step().safety,
            SafetyState::Running,
            "cut {cut}: enabled again"
        );
    }
    let worst = halts.iter().max().unwrap();
    eprintln!("1000 cuts: halted {TIMEOUT_TICKS} to {worst} ticks after the last message");
    // Finally the halt holds: the target stops once the ramp (0.25 s) is through.
    loop {
        if s.step().safety != SafetyState::Running {
            break;
        }
    }
    let targets: Vec<[f64; 8]> = (0..600).map(|_| s.step().target).collect();
    let drift = targets[300..]
        .iter()
        .flat_map(|t| {
            t.iter()
                .zip(&targets[300])
                .take(4)
                .map(|(a, b)| (a - b).abs())
        })
        .fold(0.0, f64::max);
    assert!(drift < 1e-9, "the halted target drifts by {drift}");
}

/// The e-stop in every control and reflection mode: in effect in the tick that applies it
/// (valves neutral: the set-points are the measured joints), the joints come to rest, and
/// enabling is refused until a reset.
#[test]
fn the_e_stop_halts_in_every_control_and_reflection_mode() {
    let mut rng = Random(42);
    for (m, mode) in [ControlMode::Rate, ControlMode::Position]
        .into_iter()
        .enumerate()
    {
        for (r, (name, reflection)) in ReflectionMode::ALL.into_iter().enumerate() {
            let case = format!("{mode:?} with {name}");
            let mut s = Session::new("excavator-cat215", (m * 10 + r) as u64);
            s.apply(SessionCommand::SetMode(mode));
            s.apply(SessionCommand::SetReflection(reflection));
            s.input([0.0; 6], true);
            s.apply(SessionCommand::Enable);
            let pose = [0.7, 0.3, -0.6, 0.0, 0.5, 0.0];
            for k in 0..rng.range(200, 600) {
                if k % 20 == 0 {
                    s.input(pose, true);
                }
                assert_eq!(s.step().safety, SafetyState::Running, "{case}");
            }
            s.input(pose, true);
            s.apply(SessionCommand::EStop);
            let stopped = s.step();
            assert_eq!(
                stopped.safety,
                SafetyState::EStopped,
                "{case}: in the tick it was applied"
            );
            assert_eq!(
                stopped.setpoints_rad[..4],
                stopped.joints_rad[..4],
                "{case}: valves neutral"
            );
            let mut joints = Vec::new();
            for k in 0..1500 {
                if k % 20 == 0 {
                    s.input(pose, true);
                }
                let snap = s.step();
                assert_eq!(snap.safety, SafetyState::EStopped, "{case}: latched");
                assert_eq!(snap.sensor_faults, 0, "{case}: healthy transducers");
                joints.push(snap.joints_rad);
            }
            // At rest, but for the neutral spools' leakage creep: from 1.0 s to 1.4 s after
            // the e-stop the mean joint angles (means: the transducers' noise does not count)
            // move under 2 mrad — 5 mrad/s, 1 % of the joints' driven rates (~0.5 rad/s).
            let mean = |w: &[[f64; 8]]| -> [f64; 4] {
                std::array::from_fn(|j| w.iter().map(|q| q[j]).sum::<f64>() / w.len() as f64)
            };
            let (early, late) = (mean(&joints[1000..1100]), mean(&joints[1400..1500]));
            let drift = early
                .iter()
                .zip(late)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(
                drift < 2e-3,
                "{case}: the joints moved {drift} rad from 1.0 to 1.4 s after the e-stop"
            );
            assert_eq!(
                s.apply(SessionCommand::Enable),
                Some(SafetyRefusal::EStopLatched),
                "{case}: enable refused while latched"
            );
            s.apply(SessionCommand::Reset);
            assert_eq!(
                s.step().safety,
                SafetyState::Disabled,
                "{case}: a reset does not restart"
            );
        }
    }
}

/// Releasing the deadman mid-motion halts in the tick the release arrives, the target comes
/// to rest within the ramp, and holding the deadman again drives on (no latch: the operator
/// let go on purpose).
#[test]
fn releasing_the_deadman_mid_motion_halts_and_holding_it_drives_on() {
    let mut rng = Random(3);
    let mut s = Session::new("feller-buncher-cat325", 5);
    s.input([0.0; 6], true);
    s.apply(SessionCommand::Enable);
    for release in 0..50 {
        let pose = [
            rng.unit() * 0.8,
            rng.unit() * 0.8,
            rng.unit() * 0.8,
            rng.unit() * 0.5,
            rng.unit() * 0.5,
            0.0,
        ];
        for k in 0..rng.range(100, 400) {
            if k % 20 == 0 {
                s.input(pose, true);
            }
            assert_eq!(s.step().safety, SafetyState::Running, "release {release}");
        }
        s.input(pose, false);
        assert_eq!(
            s.step().safety,
            SafetyState::TimedOut,
            "release {release}: halted at once"
        );
        let mut targets = Vec::new();
        for k in 0..400 {
            if k % 20 == 0 {
                s.input(pose, false);
            }
            let snap = s.step();
            assert_eq!(snap.safety, SafetyState::TimedOut, "release {release}");
            targets.push(snap.target);
        }
        let drift = targets[300..]
            .iter()
            .flat_map(|t| {
                t.iter()
                    .zip(&targets[300])
                    .take(5)
                    .map(|(a, b)| (a - b).abs())
            })
            .fold(0.0, f64::max);
        assert!(
            drift < 1e-9,
            "release {release}: the target drifts {drift} after the ramp"
        );
        s.input(pose, true);
        assert_eq!(
            s.step().safety,
            SafetyState::Running,
            "release {release}: held again"
        );
    }
}

/// NaN, spikes, stuck and dropped angle and pressure sensors while driving: no NaN reaches
/// the valve set-points, the target or the joystick's laws, and the session drives on.
#[test]
fn sensor_faults_never_put_a_nan_into_the_outputs() {
    let machine = hydrotwin::machines::load("excavator-cat215").unwrap();
    let dof = machine.joints.len();
    let mut channels = Vec::new();
    for j in 0..dof {
        channels.push(format!("joint:{j}"));
        channels.push(format!("pressure:{j}:head"));
        channels.push(format!("pressure:{j}:rod"));
    }
    let mut rng = Random(11);
    let mut s = Session::new("excavator-cat215", 9);
    s.input([0.0; 6], true);
    s.apply(SessionCommand::Enable);
    let mut injected = 0;
    let mut raised_count = 0;
    for channel in &channels {
        for kind in [
            FaultKindName::Nan,
            FaultKindName::Spike,
            FaultKindName::Stuck,
            FaultKindName::Dropout,
        ] {
            let amplitude = if channel.starts_with("joint") {
                0.3
            } else {
                5e6
            };
            let angle_before = s.step().joints_rad[channel
                .split(':')
                .nth(1)
                .and_then(|j| j.parse::<usize>().ok())
                .unwrap()];
            let (channel_id, fault): (Channel, FaultKind) =
                hydrotwin::scenario::parse_fault(channel, kind, Some(amplitude), dof).unwrap();
            assert_eq!(
                s.apply(SessionCommand::InjectFault {
                    channel: channel_id,
                    kind: fault,
                    duration_s: 0.3
                }),
                None,
                "{channel} {kind:?} is injectable"
            );
            injected += 1;
            let pose = [
                rng.unit() * 0.6,
                rng.unit() * 0.6,
                rng.unit() * 0.6,
                0.0,
                rng.unit() * 0.6,
                0.0,
            ];
            let mut parts = channel.split(':');
            let joint: usize = parts.nth(1).unwrap().parse().unwrap();
            let side = parts.next().map(|p| usize::from(p == "rod"));
            let bit = hydrotwin::session::plausibility::channel_bit(dof, joint, side);
            let mut raised = false;
            for k in 0..500 {
                if k % 20 == 0 {
                    s.input(pose, true);
                }
                let snap = s.step();
                let case = format!("{channel} {kind:?}, tick {}", snap.tick);
                raised |= snap.sensor_faults & bit != 0;
                assert_eq!(
                    snap.sensor_faults & !bit,
                    0,
                    "{case}: only the faulted channel is raised: {:?}",
                    hydrotwin::session::plausibility::channel_names(dof, snap.sensor_faults)
                );
                assert!(
                    finite(&snap.setpoints_rad[..dof]),
                    "{case}: set-points {:?}",
                    &snap.setpoints_rad[..dof]
                );
                assert!(
                    finite(&snap.target[..dof]),
                    "{case}: target {:?}",
                    &snap.target[..dof]
                );
                assert!(
                    snap.joystick_laws.iter().all(|l| finite(l)),
                    "{case}: laws {:?}",
                    snap.joystick_laws
                );
                assert_ne!(snap.safety, SafetyState::EStopped, "{case}");
            }
            // A stuck angle cannot be told from a joint standing still, nor a dropped angle
            // (read as 0) from a joint near 0 (plausibility.rs): those need not be raised.
            let undetectable = side.is_none()
                && (kind == FaultKindName::Stuck
                    || (kind == FaultKindName::Dropout && angle_before.abs() < 0.1));
            if !undetectable {
                assert!(raised, "{channel} {kind:?}: the fault is raised");
                raised_count += 1;
            }
        }
    }
    assert_eq!(injected, channels.len() * 4);
    eprintln!("{injected} faults injected, {raised_count} raised");
}

/// The machine side of the hardware link (`hydrotwin rig`'s code) on a simulated clock: a
/// stream of its paired server's command frames at 1 kHz, randomly interleaved with
/// duplicates, replays of old frames, reordered pairs, frozen-counter episodes (newer
/// set-points under an old sequence number), garbage and a stranger's frames (another key,
/// sequence 10⁹ ahead, enable set). Every stale frame is rejected and counted exactly, the machine only
/// ever tracks the newest accepted set-points, and a frozen counter is silence: the
/// machine-side watchdog puts the valves to neutral 100 ms + one tick after the last fresh
/// frame, and fresh frames power them again.
#[test]
fn replayed_duplicated_reordered_and_frozen_commands_are_rejected_and_counted() {
    use control_core::machine::Arm;
    use control_core::sim::{Environment, MachineSim, Sensors};
    use hydrotwin::hardware::protocol::{Frame, LinkKey, Payload, encode};
    use hydrotwin::hardware::rig::{MachineSide, WATCHDOG_NS};

    let machine = hydrotwin::machines::load("excavator-cat215").unwrap();
    let Arm::Excavator(arm) = machine.arm else {
        panic!("an excavator")
    };
    let home: [f64; 4] = machine.home_rad().try_into().unwrap();
    let sim = MachineSim::new(
        &machine,
        *arm.chain(),
        home,
        Environment::empty(0.1),
        Sensors::new(3),
    )
    .unwrap();
    let key = LinkKey::new([0x31; 32]);
    let (server_epoch, machine_epoch) = (0x5e4e, 0x3ac4);
    let mut side = MachineSide::new(sim, key.clone(), machine_epoch);
    let from: std::net::SocketAddr = "127.0.0.1:4000".parse().unwrap();
    // Set-points that name their sequence number: the boom creeps up 1 µrad per frame.
    let setpoints = |sequence: u64| {
        let mut q = home;
        q[1] += (sequence % 20_000) as f64 * 1e-6;
        q
    };
    // The paired server's frames (naming the machine's epoch), under the link's key.
    let frame = |sequence: u64, q: [f64; 4], flags: u8| {
        encode(
            &Frame {
                epoch: server_epoch,
                peer_epoch: machine_epoch,
                sequence,
                timestamp_ns: sequence * TICK_NS,
                payload: Payload::Command {
                    setpoints_rad: q.to_vec(),
                    flags,
                },
            },
            &key,
        )
        .unwrap()
    };
    // A stranger's: the newest sequence and more, enable set, under another key.
    let stranger = LinkKey::new([0x99; 32]);
    let forged = |sequence: u64, q: [f64; 4]| {
        encode(
            &Frame {
                epoch: server_epoch,
                peer_epoch: machine_epoch,
                sequence,
                timestamp_ns: 0,
                payload: Payload::Command {
                    setpoints_rad: q.to_vec(),
                    flags: 1,
                },
            },
            &stranger,
        )
        .unwrap()
    };
    let mut rng = Random(0x5eed_c0de);
    let (mut newest, mut accepted, mut stale, mut invalid) = (0u64, 0u64, 0u64, 0u64);
    let mut last_fresh_tick = 0u64;
    let mut frozen_until = 0u64;
    let mut halts = Vec::new();
    let mut was_powered = false;
    for tick in 0..30_000u64 {
        let now = tick * TICK_NS;
        if tick < frozen_until {
            // A frozen counter: new set-points, the old sequence number.
            let mut q = setpoints(newest);
            q[0] += rng.unit() * 0.1;
            assert!(
                !side.receive(&frame(newest, q, 1), from, now),
                "tick {tick}"
            );
            stale += 1;
        } else {
            match rng.range(0, 100) {
                0..=4 if newest > 0 => {
                    assert!(!side.receive(&frame(newest, setpoints(newest), 1), from, now));
                    stale += 1;
                }
                5..=9 if newest > 600 => {
                    let old = newest - rng.range(1, 500);
                    assert!(!side.receive(&frame(old, setpoints(old), 1), from, now));
                    stale += 1;
                }
                10..=13 => {
                    // Reordered: the later frame arrives first, the earlier one is late.
                    assert!(side.receive(&frame(newest + 2, setpoints(newest + 2), 1), from, now));
                    assert!(!side.receive(&frame(newest + 1, setpoints(newest + 1), 1), from, now));
                    newest += 2;
                    accepted += 1;
                    stale += 1;
                    last_fresh_tick = tick;
                }
                14..=15 => {
                    let mut bytes = frame(newest + 1, setpoints(newest + 1), 1);
                    let at = rng.range(0, bytes.len() as u64) as usize;
                    bytes[at] ^= 0x20;
                    assert!(!side.receive(&bytes, from, now));
                    invalid += 1;
                }
                17 => {
                    let mut q = setpoints(newest);
                    q[2] -= 0.2;
                    assert!(!side.receive(&forged(newest + 1_000_000_000, q), from, now));
                    invalid += 1;
                }
                16 if tick > 1000 => frozen_until = tick + rng.range(50, 400),
                _ => {
                    newest += 1;
                    assert!(side.receive(&frame(newest, setpoints(newest), 1), from, now));
                    accepted += 1;
                    last_fresh_tick = tick;
                }
            }
        }
        assert_eq!(
            side.command_rad(),
            (newest > 0).then(|| setpoints(newest)),
            "tick {tick}: the newest accepted set-points, never an older or frozen one"
        );
        side.step(now, 1e-3).expect("the simulation steps");
        let since_fresh_ns = (tick - last_fresh_tick) * TICK_NS;
        assert_eq!(
            side.valves_powered(),
            newest > 0 && since_fresh_ns <= WATCHDOG_NS,
            "tick {tick}: {since_fresh_ns} ns since the last fresh command"
        );
        if was_powered && !side.valves_powered() {
            halts.push(tick - last_fresh_tick);
        }
        was_powered = side.valves_powered();
    }
    let stats = side.stats();
    assert_eq!(stats.accepted, accepted);
    assert_eq!(
        stats.stale, stale,
        "every duplicate, replay, late and frozen frame"
    );
    assert_eq!(stats.invalid, invalid);
    assert!(halts.len() >= 20, "{} frozen episodes halted", halts.len());
    assert!(
        halts.iter().all(|&h| h == WATCHDOG_NS / TICK_NS + 1),
        "{halts:?}"
    );
    eprintln!(
        "{} frames accepted, {} stale and {} invalid rejected; {} frozen-counter halts, each {} ticks after the last fresh frame",
        stats.accepted,
        stats.stale,
        stats.invalid,
        halts.len(),
        WATCHDOG_NS / TICK_NS + 1
    );

    // Not enabled (bit 0 clear) or "neutral now" (bit 1): neutral in that tick.
    for flags in [0u8, 3] {
        newest += 1;
        assert!(side.receive(&frame(newest, setpoints(newest), flags), from, 0));
        side.step(0, 1e-3).unwrap();
        assert!(!side.valves_powered(), "flags {flags}");
    }
}

/// A live machine that falls over (4 t in the bucket, swung over the side with the stick
/// out, over a trench: past its tipping line from the start): the loop reports the tip-over
/// and the fall as machine events, latches the e-stop in the tick it fell and holds it
/// latched; a reset and an enable are refused, and nothing moves again.
#[test]
fn a_live_machine_that_falls_over_latches_the_e_stop_and_says_so() {
    let mut s = Session::in_world(
        "excavator-cat215",
        Some(Environment::empty(0.1)),
        Some(vec![90.0, 30.0, -40.0, -60.0]),
        4000.0,
    );
    s.input([0.0; 6], true);
    assert_eq!(s.apply(SessionCommand::Enable), None);
    let mut events = Vec::new();
    let mut fell_at = None;
    for _ in 0..5000 {
        s.input([0.0; 6], true);
        let snap = s.step();
        while let Some(e) = s.core.take_event() {
            if matches!(e, MachineEvent::FellOver { .. }) {
                fell_at = Some(snap.tick);
            }
            events.push(e);
        }
        match fell_at {
            None => assert_ne!(snap.safety, SafetyState::EStopped, "tick {}", snap.tick),
            Some(t) if snap.tick > t => assert_eq!(snap.safety, SafetyState::EStopped),
            Some(_) => {}
        }
    }
    let kinds: Vec<&str> = events.iter().map(MachineEvent::kind).collect();
    let fell = kinds
        .iter()
        .position(|k| *k == "fell_over")
        .expect("it fell");
    assert!(kinds[..fell].contains(&"tip_over"), "{kinds:?}");
    let down = s.step();
    assert!(down.fallen, "the snapshot says it fell");
    let tilt = down.base_tilt.unwrap();
    assert!(tilt.roll_rad.abs() >= 29.9f64.to_radians(), "{tilt:?}");
    // A reset and an enable are refused, saying why; the e-stop holds and nothing moves.
    assert_eq!(
        s.apply(SessionCommand::Reset),
        Some(SafetyRefusal::MachineFallen)
    );
    assert_eq!(
        s.apply(SessionCommand::Enable),
        Some(SafetyRefusal::MachineFallen)
    );
    for _ in 0..500 {
        s.input([0.0, 0.0, 0.8, 0.0, 0.0, 0.0], true);
        let snap = s.step();
        assert_eq!(snap.safety, SafetyState::EStopped);
        assert_eq!(snap.base_tilt.unwrap().roll_rad, tilt.roll_rad);
    }
}

/// The operator curls the bucket to its limit in a live session: the cylinder comes to its
/// stop, the loop reports it as a machine event (once), and the session drives on; the
/// joint stays within the cushion of its limit.
#[test]
fn a_live_push_into_a_joint_limit_is_reported_and_ends_nothing() {
    let machine = hydrotwin::machines::load("excavator-cat215").unwrap();
    let limit = machine.joints[3].limit.max_rad;
    let mut start: Vec<f64> = machine.home_rad().iter().map(|q| q.to_degrees()).collect();
    start[3] = limit.to_degrees() - 15.0;
    let mut s = Session::in_world("excavator-cat215", None, Some(start), 0.0);
    s.input([0.0; 6], true);
    assert_eq!(s.apply(SessionCommand::Enable), None);
    let mut stops = Vec::new();
    let mut highest = f64::NEG_INFINITY;
    for k in 0..4000 {
        if k % 10 == 0 {
            // ry: the bucket angle, curling in at 80 % of full scale.
            s.input([0.0, 0.0, 0.0, 0.0, 0.8, 0.0], true);
        }
        let snap = s.step();
        assert_eq!(snap.safety, SafetyState::Running, "tick {}", snap.tick);
        highest = highest.max(snap.joints_rad[3]);
        while let Some(e) = s.core.take_event() {
            stops.push(e);
        }
    }
    assert!(
        matches!(
            stops.as_slice(),
            [MachineEvent::EndStop {
                joint: 3,
                end: StrokeEnd::Extended,
                ..
            }]
        ),
        "{stops:?}"
    );
    assert!(
        highest <= limit + 0.5f64.to_radians(),
        "{}° past the limit",
        (highest - limit).to_degrees()
    );
}
