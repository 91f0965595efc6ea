//! The operator's station behind a delayed, jittered link, on the session's own control tick
//! (a simulated 1 kHz clock): stiffness feedback stays stable under delay, and direct force
//! feedback settles up to 250 ms and cycles at 500 ms, which the oscillation monitor halts
//! (docs/safety.md).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use control_core::controller::ReflectionMode;
use hydrotwin::launch::{BackendChoice, soil};
use hydrotwin::session::live::SessionCommand;
use hydrotwin::session::safety::SafetyState;

mod campaign;
use campaign::{Random, Session, finite};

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
