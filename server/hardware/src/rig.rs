//! `hydrotwin rig`: the simulated machine behind the hardware protocol, so the hardware
//! backend can be tested end to end over real UDP. It takes command frames only from its
//! paired peer (authenticated by the link's key, naming the rig's epoch, newer than the last),
//! runs the simulation in real time at 1 kHz with the machine-side watchdog
//! (valves neutral without a fresh enabled command for 100 ms), and answers with sensor
//! frames through injectable impairments: loss, delay, duplication, corruption and a freeze
//! (the link cut).

use super::protocol::{
    COMMAND_ENABLE, COMMAND_NEUTRAL, Carries, LinkEnd, LinkHealth, LinkKey, LinkStats, Payload,
    Received, new_epoch,
};
pub use super::protocol::{STATUS_MACHINE_ESTOP, STATUS_VALVES_POWERED};
use control_core::arm::{ArmJob, ArmKind};
use control_core::machine::Machine;
use control_core::sim::{Environment, MachineSim, Rng, Sensors};
use hydrotwin_session::timing::run_fixed_rate;
use std::collections::VecDeque;
use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

/// What the rig does to its sensor frames.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Impairments {
    /// Share of frames dropped.
    pub loss: f64,
    /// Added one-way delay.
    pub delay: Duration,
    /// Share of frames sent twice.
    pub duplicate: f64,
    /// Share of frames with a byte flipped.
    pub corrupt: f64,
    /// Stop sending after this long (the link cut).
    pub freeze_after: Option<Duration>,
}

/// Machine-side watchdog, ns.
pub const WATCHDOG_NS: u64 = 100_000_000;

/// Runs the rig for `machine` on `socket` under `key` until `stop` is set.
pub fn run(
    machine: &Machine,
    socket: UdpSocket,
    key: LinkKey,
    impairments: Impairments,
    seed: u64,
    stop: &Arc<AtomicBool>,
) -> Result<(), String> {
    let epoch = new_epoch()?;
    socket
        .set_nonblocking(true)
        .map_err(|e| format!("socket: {e}"))?;
    machine.on_arm(Rig {
        socket: &socket,
        key,
        epoch,
        impairments,
        seed,
        stop,
    })?;
    Ok(())
}

/// The rig's machine on a machine's arm, from its home pose in an empty world.
struct Rig<'a> {
    socket: &'a UdpSocket,
    key: LinkKey,
    epoch: u64,
    impairments: Impairments,
    seed: u64,
    stop: &'a Arc<AtomicBool>,
}

impl ArmJob for Rig<'_> {
    type Output = Result<(), String>;

    fn run<const N: usize, A: ArmKind<N>>(self, machine: &Machine, arm: A) -> Self::Output {
        let q0: [f64; N] = machine
            .home_rad()
            .try_into()
            .map_err(|_| format!("not {N} joints"))?;
        let world = Environment::empty(machine.arm.tool_radius_m());
        let sim = MachineSim::new(machine, *arm.chain(), q0, world, Sensors::new(self.seed))
            .map_err(|e| e.to_string())?;
        rig_loop(
            MachineSide::new(sim, self.key, self.epoch),
            self.socket,
            self.impairments,
            self.seed,
            self.stop,
        );
        Ok(())
    }
}

/// The machine side of the link on the caller's clock: takes command frames only from its
/// paired peer (fresh frames of its [`LinkEnd`]: authenticated, naming this run's epoch,
/// newer than the last, so duplicates, replays, reordered frames and strangers are dropped
/// and counted), drives the valves only from a fresh enabled command — the machine-side
/// watchdog: no newer enabled command for 100 ms, or bit 1 (neutral now), and the valves go
/// to neutral by themselves — and makes each tick's sensor frame for its peer: the address
/// of the newest fresh command, or, while none arrives, of the newest hello (a server that
/// has not heard this run yet learns its epoch from the answer).
pub struct MachineSide<const N: usize> {
    sim: MachineSim<N>,
    link: LinkEnd,
    /// The newest accepted command: set-points, flags, when it arrived (ns).
    command: Option<([f64; N], u8, u64)>,
    reply_to: Option<SocketAddr>,
    powered: bool,
    /// The machine's own e-stop: valves neutral while pressed (status bit 1).
    pub estop_pressed: bool,
    /// The valves' power supply (on): off, the valves stay neutral whatever is commanded.
    pub valve_supply: bool,
}

impl<const N: usize> MachineSide<N> {
    /// The machine side of `sim` under `key` in its run `epoch`, valves neutral until a
    /// command arrives.
    pub fn new(sim: MachineSim<N>, key: LinkKey, epoch: u64) -> Self {
        Self {
            sim,
            link: LinkEnd::new(key, Carries::Command(N), epoch),
            command: None,
            reply_to: None,
            powered: false,
            estop_pressed: false,
            valve_supply: true,
        }
    }

    /// Takes one datagram from `from` received at `now_ns`; true when it was a fresh
    /// command frame of the paired peer.
    pub fn receive(&mut self, bytes: &[u8], from: SocketAddr, now_ns: u64) -> bool {
        match self.link.accept(bytes, now_ns) {
            Received::Frame {
                frame:
                    super::protocol::Frame {
                        payload:
                            Payload::Command {
                                setpoints_rad,
                                flags,
                            },
                        ..
                    },
                ..
            } => {
                let Ok(q) = <[f64; N]>::try_from(setpoints_rad) else {
                    return false; // the link admits only N set-points
                };
                self.command = Some((q, flags, now_ns));
                self.reply_to = Some(from);
                true
            }
            Received::Hello { .. } if self.link.health(now_ns) != LinkHealth::Healthy => {
                self.reply_to = Some(from);
                false
            }
            _ => false,
        }
    }

    /// One tick of `dt_s` at `now_ns`: the valves track the newest command while it is
    /// enabled and at most [`WATCHDOG_NS`] old, the e-stop is not pressed and the valves'
    /// supply is on, else neutral.
    /// Returns the sensor payload (status: [`STATUS_VALVES_POWERED`],
    /// [`STATUS_MACHINE_ESTOP`]), or `None` when the simulation failed.
    pub fn step(&mut self, now_ns: u64, dt_s: f64) -> Option<Payload> {
        let fresh = self.command.filter(|(_, flags, at)| {
            flags & COMMAND_ENABLE != 0
                && flags & COMMAND_NEUTRAL == 0
                && now_ns.saturating_sub(*at) <= WATCHDOG_NS
        });
        let fresh = fresh.filter(|_| self.valve_supply && !self.estop_pressed);
        self.powered = fresh.is_some();
        let stepped = match fresh {
            Some((q, _, _)) => self.sim.step(&q, dt_s),
            None => self.sim.step_neutral(dt_s),
        };
        stepped.ok()?;
        let (joints, pressures) = self.sim.measure();
        let status = if self.powered {
            STATUS_VALVES_POWERED
        } else {
            0
        } | if self.estop_pressed {
            STATUS_MACHINE_ESTOP
        } else {
            0
        };
        Some(Payload::Sensor {
            joints_rad: joints.to_vec(),
            pressures_pa: pressures.to_vec(),
            status,
        })
    }

    /// Seals `payload` made at `now_ns` as this side's next frame into `out`; where to send
    /// it (`None`: no peer has spoken yet).
    pub fn seal(
        &mut self,
        payload: &Payload,
        now_ns: u64,
        out: &mut Vec<u8>,
    ) -> Option<SocketAddr> {
        let to = self.reply_to?;
        self.link.seal_into(payload, now_ns, out).ok()?;
        Some(to)
    }

    /// Whether the last tick drove the valves.
    pub fn valves_powered(&self) -> bool {
        self.powered
    }

    /// The set-points of the newest accepted command.
    pub fn command_rad(&self) -> Option<[f64; N]> {
        self.command.map(|(q, _, _)| q)
    }

    /// The command link's counters (accepted, lost, stale: duplicates, replays and
    /// reordered frames; invalid, unauthenticated among them; hellos, restarts).
    pub fn stats(&self) -> LinkStats {
        self.link.stats()
    }
}

fn rig_loop<const N: usize>(
    mut machine: MachineSide<N>,
    socket: &UdpSocket,
    impairments: Impairments,
    seed: u64,
    stop: &Arc<AtomicBool>,
) {
    let started = Instant::now();
    let mut rng = Rng::new(seed ^ 0x7269_6721);
    let mut outgoing: VecDeque<(Instant, SocketAddr, Vec<u8>)> = VecDeque::new();
    let mut buffer = vec![0u8; 2048];
    run_fixed_rate(Duration::from_millis(1), stop, |_, _| {
        let now = started.elapsed();
        let now_ns = now.as_nanos() as u64;
        while let Ok((size, from)) = socket.recv_from(&mut buffer) {
            machine.receive(&buffer[..size], from, now_ns);
        }
        let Some(payload) = machine.step(now_ns, 1e-3) else {
            return false;
        };
        let frozen = impairments.freeze_after.is_some_and(|after| now >= after);
        let mut bytes = Vec::with_capacity(256);
        if let (Some(to), false) = (machine.seal(&payload, now_ns, &mut bytes), frozen)
            && rng.uniform() >= impairments.loss
        {
            if rng.uniform() < impairments.corrupt {
                let at = (rng.uniform() * bytes.len() as f64) as usize % bytes.len();
                bytes[at] ^= 0x5a;
            }
            let due = Instant::now() + impairments.delay;
            if rng.uniform() < impairments.duplicate {
                outgoing.push_back((due, to, bytes.clone()));
            }
            outgoing.push_back((due, to, bytes));
        }
        while let Some((due, _, _)) = outgoing.front() {
            if *due > Instant::now() {
                break;
            }
            if let Some((_, to, bytes)) = outgoing.pop_front() {
                let _ = socket.send_to(&bytes, to);
            }
        }
        true
    });
}
