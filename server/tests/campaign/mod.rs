//! What the campaigns share: a session's own control tick (`SessionTick`) on a simulated
//! 1 kHz clock, and a small deterministic generator so that a failure names its case.

#![allow(
    dead_code,
    clippy::unwrap_used,
    reason = "test helpers: each campaign file uses some; a panic is the failure report"
)]

use control_core::sim::Environment;
use hydrotwin::launch::{BackendChoice, session_core, soil};
use hydrotwin::session::live::{SessionCommand, SessionTick, Snapshot};
use hydrotwin::session::safety::{COMMAND_TIMEOUT_NS, SafetyRefusal};

pub const TICK_NS: u64 = 1_000_000;
/// The command timeout in ticks.
pub const TIMEOUT_TICKS: u64 = COMMAND_TIMEOUT_NS / TICK_NS;

/// A small deterministic generator (xorshift64*), so a failure names a reproducible case.
pub struct Random(pub u64);

impl Random {
    pub fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    /// Uniform in `lo..hi`.
    pub fn range(&mut self, lo: u64, hi: u64) -> u64 {
        lo + self.next() % (hi - lo)
    }

    /// Uniform in −1…1.
    pub fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

/// A simulated session of `machine` and its simulated clock.
pub struct Session {
    pub core: Box<dyn SessionTick>,
    pub tick: u64,
}

impl Session {
    /// `machine` in `world` from `start_deg` (home when `None`), carrying `payload_kg`.
    pub fn in_world(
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

    pub fn new(machine: &str, seed: u64) -> Session {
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

    pub fn now_ns(&self) -> u64 {
        self.tick * TICK_NS
    }

    pub fn apply(&mut self, command: SessionCommand) -> Option<SafetyRefusal> {
        let now = self.now_ns();
        self.core.apply(command, self.tick, now).refused
    }

    pub fn step(&mut self) -> Snapshot {
        let now = self.now_ns();
        let s = self.core.step(self.tick, now);
        self.tick += 1;
        s
    }

    /// The operator's handle at `pose` (a share of the ±5 mm / ±7° range), deadman as given.
    pub fn input(&mut self, pose: [f64; 6], deadman: bool) {
        let scaled = std::array::from_fn(|a| pose[a] * if a < 3 { 5e-3 } else { 0.122 });
        self.apply(SessionCommand::Joystick {
            pose: scaled,
            velocity: [0.0; 6],
            deadman,
        });
    }
}

pub fn finite(values: &[f64]) -> bool {
    values.iter().all(|v| v.is_finite())
}
