//! Fault campaigns on the session's own control tick (`SessionTick`, the code the loop thread
//! runs), driven on a simulated 1 kHz clock, faster than real time: many random cuts of the
//! operator's stream, the e-stop in every control and reflection mode, the deadman released
//! mid-motion, sensor faults. Each has a pass criterion that can fail (docs/safety.md).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use control_core::controller::{ControlMode, ReflectionMode};
use control_core::sim::{Channel, Environment, FaultKind, MachineEvent, StrokeEnd};
use hydrotwin::launch::{BackendChoice, session_core, soil};
use hydrotwin::scenario::FaultKindName;
use hydrotwin::session::live::{SessionCommand, SessionTick, Snapshot};
use hydrotwin::session::safety::{COMMAND_TIMEOUT_NS, SafetyRefusal, SafetyState};

const TICK_NS: u64 = 1_000_000;
/// The command timeout in ticks.
const TIMEOUT_TICKS: u64 = COMMAND_TIMEOUT_NS / TICK_NS;

/// A small deterministic generator (xorshift64*), so a failure names a reproducible case.
struct Random(u64);

impl Random {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    /// Uniform in `lo..hi`.
    fn range(&mut self, lo: u64, hi: u64) -> u64 {
        lo + self.next() % (hi - lo)
    }

    /// Uniform in −1…1.
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

/// A simulated session of `machine` and its simulated clock.
struct Session {
    core: Box<dyn SessionTick>,
    tick: u64,
}

impl Session {
    /// `machine` in `world` from `start_deg` (home when `None`), carrying `payload_kg`.
    fn in_world(
        machine: &str,
        world: Option<Environment>,
        start_deg: Option<Vec<f64>>,
        payload_kg: f64,
    ) -> Session {
        let machine = hydrotwin::machines::load(machine).unwrap();
        let core = session_core(
            &machine,
            1000.0,
            BackendChoice::Sim {
                world: world.unwrap_or_else(|| soil(&machine)),
                payload_kg,
                start_rad: start_deg.map(|q| q.iter().map(|d| d.to_radians()).collect()),
                seed: 3,
            },
            None,
        )
        .unwrap();
        Session { core, tick: 0 }
    }

    fn new(machine: &str, seed: u64) -> Session {
        let machine = hydrotwin::machines::load(machine).unwrap();
        let core = session_core(
            &machine,
            1000.0,
            BackendChoice::Sim {
                world: soil(&machine),
                payload_kg: 0.0,
                start_rad: None,
                seed,
            },
            None,
        )
        .unwrap();
        Session { core, tick: 0 }
    }

    fn now_ns(&self) -> u64 {
        self.tick * TICK_NS
    }

    fn apply(&mut self, command: SessionCommand) -> Option<SafetyRefusal> {
        let now = self.now_ns();
        self.core.apply(command, self.tick, now).refused
    }

    fn step(&mut self) -> Snapshot {
        let now = self.now_ns();
        let s = self.core.step(self.tick, now);
        self.tick += 1;
        s
    }

    /// The operator's handle at `pose` (a share of the ±5 mm / ±7° range), deadman as given.
    fn input(&mut self, pose: [f64; 6], deadman: bool) {
        let scaled = std::array::from_fn(|a| pose[a] * if a < 3 { 5e-3 } else { 0.122 });
        self.apply(SessionCommand::Joystick {
            pose: scaled,
            velocity: [0.0; 6],
            deadman,
        });
    }
}

fn finite(values: &[f64]) -> bool {
    values.iter().all(|v| v.is_finite())
}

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

/// The operator's station behind a delayed link: the simulated maglev joystick held by a
/// hand that pushes the handle down with a steady 3 N (the operator wants the bucket on the
/// ground, pressed in), its handle state reaching the session `delay` (+ up to `jitter`)
/// later and the joystick laws coming back as late, in order (a FIFO link).
struct DelayedStation {
    joystick: control_core::master::MaglevJoystick,
    tick: u64,
    delay_ticks: u64,
    jitter_ticks: u64,
    rng: Random,
    /// Handle states on their way to the session: (due tick, state).
    up: std::collections::VecDeque<(u64, hydrotwin::session::backend::HandleInput)>,
    /// Laws on their way to the joystick: (due tick, laws).
    down: std::collections::VecDeque<(u64, [[f64; 3]; 6])>,
    /// The hand's steady push down, N.
    push_n: f64,
}

impl DelayedStation {
    fn new(machine: &control_core::machine::Machine, delay_ms: u64, jitter_ms: u64) -> Self {
        use control_core::master::{AxisLaw, MaglevJoystick, MaglevParams, MasterCommand};
        let idle = AxisLaw {
            stiffness: 600.0,
            damping: 60.0,
            offset: 0.0,
            detent: None,
        };
        DelayedStation {
            joystick: MaglevJoystick::new(
                MaglevParams::from_description(&machine.joystick).unwrap(),
                control_core::analysis::HandModel::default(),
                MasterCommand { axes: [idle; 6] },
            ),
            tick: 0,
            delay_ticks: delay_ms,
            jitter_ticks: jitter_ms,
            rng: Random(0xde1a_0000 + delay_ms),
            up: Default::default(),
            down: Default::default(),
            push_n: 2.0,
        }
    }

    /// When something sent now arrives: after the delay and its jitter, never before what
    /// was sent earlier.
    fn due(&mut self, last_due: Option<u64>) -> u64 {
        let jitter = if self.jitter_ticks > 0 {
            self.rng.range(0, self.jitter_ticks + 1)
        } else {
            0
        };
        let due = self.tick + self.delay_ticks + jitter;
        last_due.map_or(due, |last| due.max(last))
    }
}

impl hydrotwin::session::backend::JoystickDevice for DelayedStation {
    fn poll(&mut self) -> Option<hydrotwin::session::backend::HandleInput> {
        use control_core::master::{AxisLaw, HandInput, Master, MasterCommand};
        // The laws that have arrived, then one millisecond of the hand on the handle.
        while let Some((_, laws)) = self.down.front().filter(|(at, _)| *at <= self.tick) {
            let axes = laws.map(|[stiffness, damping, offset]| AxisLaw {
                stiffness,
                damping,
                offset,
                detent: None,
            });
            self.joystick.command(&MasterCommand { axes });
            self.down.pop_front();
        }
        let push = -self.push_n * (self.tick as f64 / 1000.0).min(1.0);
        let mut hand = HandInput {
            gripping: true,
            ..HandInput::default()
        };
        hand.force[2] = push;
        self.joystick.step(&hand, 1e-3);
        let state = self.joystick.state();
        let due = self.due(self.up.back().map(|(at, _)| *at));
        self.up.push_back((
            due,
            hydrotwin::session::backend::HandleInput {
                pose: state.pose,
                velocity: state.velocity,
                deadman: true,
            },
        ));
        self.tick += 1;
        let mut newest = None;
        while let Some((_, input)) = self.up.front().filter(|(at, _)| *at < self.tick) {
            newest = Some(*input);
            self.up.pop_front();
        }
        newest
    }

    fn command(&mut self, laws: &[[f64; 3]; 6]) {
        let due = self.due(self.down.back().map(|(at, _)| *at));
        self.down.push_back((due, *laws));
    }
}

/// What a delayed run did: the true contact force's spread over its last 2 s (N), its
/// largest magnitude (N), whether the session left `running` after its first second (the
/// delayed heartbeat must not time out).
#[derive(Debug)]
struct DelayedRun {
    spread_n: f64,
    largest_n: f64,
    halted: bool,
    /// The boom's largest rate over the last second, rad/s.
    last_boom_rate: f64,
    /// When the session halted as `unstable`, s (the operator enables again `hold_ticks`
    /// later).
    trips_s: Vec<f64>,
    /// Whole contact cycles: the bucket pressed in with more than 20 kN, lifted off (under
    /// 1 kN for 0.5 s: not a bounce), pressed in again.
    contact_cycles: usize,
    /// The largest force of each press, N.
    press_peaks_n: Vec<f64>,
}

/// The boom's largest rate over the last `ticks` of `boom` (rad at 1 kHz), rad/s.
fn boom_rate(boom: &[f64], ticks: usize) -> f64 {
    boom[boom.len().saturating_sub(ticks)..]
        .windows(100)
        .map(|w| ((w[99] - w[0]) / 0.099).abs())
        .fold(0.0, f64::max)
}

fn delayed_run(
    reflection: ReflectionMode,
    push_n: f64,
    delay_ms: u64,
    jitter_ms: u64,
    duration_s: f64,
    hold_ticks: u64,
) -> DelayedRun {
    let machine = hydrotwin::machines::load("excavator-cat215").unwrap();
    let mut station = DelayedStation::new(&machine, delay_ms, jitter_ms);
    station.push_n = push_n;
    let core = hydrotwin::launch::session_core_with_device(
        &machine,
        1000.0,
        BackendChoice::Sim {
            world: soil(&machine),
            payload_kg: 0.0,
            start_rad: None,
            seed: 5,
        },
        Some(Box::new(station)),
    )
    .unwrap();
    let mut s = Session { core, tick: 0 };
    assert_eq!(s.apply(SessionCommand::SetReflection(reflection)), None);
    assert_eq!(s.apply(SessionCommand::Enable), None);
    let ticks = (duration_s * 1000.0) as u64;
    let mut force_z = Vec::with_capacity(ticks as usize);
    let mut boom = Vec::with_capacity(ticks as usize);
    let mut halted = false;
    let mut trips_s = Vec::new();
    let mut tripped_at: Option<u64> = None;
    let (mut pressed, mut lifted, mut clear_ticks, mut contact_cycles) = (false, false, 0, 0);
    let mut press_peaks_n: Vec<f64> = Vec::new();
    for _ in 0..ticks {
        let snap = s.step();
        assert!(finite(&snap.setpoints_rad[..4]), "{snap:?}");
        halted |= snap.safety != SafetyState::Running && snap.tick > 1000;
        assert_eq!(
            snap.sensor_faults, 0,
            "healthy transducers, tick {}",
            snap.tick
        );
        let f = if snap.true_force[2].is_finite() {
            snap.true_force[2]
        } else {
            0.0
        };
        force_z.push(f);
        boom.push(snap.joints_rad[1]);
        match (tripped_at, snap.safety) {
            (None, SafetyState::Unstable) => {
                trips_s.push(snap.time_s);
                tripped_at = Some(snap.tick);
            }
            (Some(at), SafetyState::Unstable) if snap.tick >= at + hold_ticks => {
                assert_eq!(s.apply(SessionCommand::Enable), None);
                tripped_at = None;
            }
            (Some(_), SafetyState::Unstable) | (None, _) => {}
            (Some(_), other) => panic!(
                "tick {}: {other:?} — latched until the operator enables again",
                snap.tick
            ),
        }
        if f.abs() > 20e3 {
            if !pressed || lifted {
                press_peaks_n.push(0.0);
            }
            contact_cycles += usize::from(pressed && lifted);
            (pressed, lifted, clear_ticks) = (true, false, 0);
        } else if pressed && f.abs() < 1e3 {
            clear_ticks += 1;
            lifted |= clear_ticks >= 500;
        } else {
            clear_ticks = 0;
        }
        if let Some(peak) = press_peaks_n.last_mut().filter(|_| !lifted) {
            *peak = peak.max(f.abs());
        }
    }
    if std::env::var("CAMPAIGN_DEBUG").is_ok() {
        eprintln!(
            "force every 0.5 s: {:?}",
            force_z
                .iter()
                .step_by(500)
                .map(|f| (f / 100.0).round() / 10.0)
                .collect::<Vec<_>>()
        );
    }
    let tail = &force_z[force_z.len() - 2000..];
    let max = tail.iter().copied().fold(f64::MIN, f64::max);
    let min = tail.iter().copied().fold(f64::MAX, f64::min);
    DelayedRun {
        spread_n: max - min,
        largest_n: force_z.iter().map(|f| f.abs()).fold(0.0, f64::max),
        halted,
        last_boom_rate: boom_rate(&boom, 1000),
        trips_s,
        contact_cycles,
        press_peaks_n,
    }
}

/// 0–500 ms of link delay (with up to 50 ms of jitter, in order) between the operator's
/// station and the machine while the operator presses the bucket into the ground under
/// stiffness feedback: at every delay the force loop settles (the handle is only ever
/// stiffened, never pushed back) — no sustained oscillation, the boom at rest — and the
/// delayed heartbeat never times out. (The servos follow ~0.3 s behind their set-points, so
/// the target the handle stopped has run ahead into the ground and the push goes on rising
/// to the boom's relief before it settles: 30 s.)
#[test]
fn link_delay_leaves_stiffness_feedback_stable() {
    for delay_ms in [0u64, 100, 250, 500] {
        let run = delayed_run(ReflectionMode::Stiffness, 2.0, delay_ms, 50, 30.0, 0);
        eprintln!("{delay_ms} ms of delay: {run:?}");
        assert!(!run.halted, "{delay_ms} ms: {run:?}");
        assert!(
            run.largest_n > 5e3,
            "{delay_ms} ms: the bucket reached the ground: {run:?}"
        );
        assert!(run.spread_n < 2e3, "{delay_ms} ms: settled: {run:?}");
        assert!(
            run.last_boom_rate < 0.005,
            "{delay_ms} ms: at rest: {run:?}"
        );
    }
}

/// The same station under direct force feedback (`offset = −K_f·f_e`), the hand pushing with
/// 1.5 N (what 25 kN on the ground balances). Up to 250 ms of delay the loop settles and
/// nothing trips. At 500 ms it goes round a limit cycle — the bucket pressed in to the
/// saturation, lifted off, pressed in again — every 11 s or so on the hydraulic twin (its
/// servos follow ~0.3 s behind and its pumps limit the flow): sustained, not decaying. The
/// controller's oscillation monitor counts two whole cycles within 10 s (a cycle up to 6.7 s
/// long; a contact made and released twice within 30 s is not an oscillation), so it does
/// not halt this slower cycle: a known gap (docs/safety.md), checked here as such so that a
/// monitor that learns to catch it changes this test.
#[test]
fn link_delay_under_direct_force_feedback_settles_to_250_ms_and_cycles_at_500() {
    for delay_ms in [0u64, 100, 250] {
        let run = delayed_run(ReflectionMode::DirectForce, 1.5, delay_ms, 50, 40.0, 0);
        eprintln!("{delay_ms} ms of delay, direct: {run:?}");
        assert!(
            run.largest_n > 5e3,
            "{delay_ms} ms: reached the ground: {run:?}"
        );
        assert!(run.trips_s.is_empty(), "{delay_ms} ms: {run:?}");
        assert!(!run.halted, "{delay_ms} ms: {run:?}");
        assert!(run.spread_n < 2e3, "{delay_ms} ms: settled: {run:?}");
        assert!(
            run.last_boom_rate < 0.005,
            "{delay_ms} ms: at rest: {run:?}"
        );
        assert!(run.contact_cycles <= 1, "{delay_ms} ms: decayed: {run:?}");
    }
    let run = delayed_run(ReflectionMode::DirectForce, 1.5, 500, 50, 40.0, 1);
    eprintln!("500 ms of delay, direct: {run:?}");
    assert!(run.contact_cycles >= 3, "sustained: {run:?}");
    let peaks = &run.press_peaks_n;
    assert!(
        peaks.iter().all(|p| *p > 0.5 * peaks[0]),
        "not decaying: {run:?}"
    );
    assert!(
        run.trips_s.is_empty(),
        "the monitor caught the 11 s cycle: update this test and docs/safety.md: {run:?}"
    );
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
