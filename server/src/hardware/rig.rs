//! `hydrotwin rig`: the simulated machine behind the hardware protocol, so the hardware
//! backend can be tested end to end over real UDP. It takes command frames from whoever
//! sends them, runs the simulation in real time at 1 kHz with the machine-side watchdog
//! (valves neutral without a fresh enabled command for 100 ms), and answers with sensor
//! frames through injectable impairments: loss, delay, duplication, corruption and a freeze
//! (the link cut).

use super::protocol::{Carries, Frame, LinkStats, Payload, Received, Receiver, encode};
use crate::session::timing::run_fixed_rate;
use control_core::machine::{Arm, Machine};
use control_core::sim::{Environment, MachineSim, Rng, Sensors};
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

/// Runs the rig for `machine` on `socket` until `stop` is set.
pub fn run(
    machine: &Machine,
    socket: UdpSocket,
    impairments: Impairments,
    seed: u64,
    stop: &Arc<AtomicBool>,
) -> Result<(), String> {
    socket
        .set_nonblocking(true)
        .map_err(|e| format!("socket: {e}"))?;
    let world = Environment::empty(0.1);
    match machine.arm {
        Arm::Excavator(arm) => {
            let q0: [f64; 4] = machine.home_rad().try_into().map_err(|_| "not 4 joints")?;
            let sim = MachineSim::new(machine, *arm.chain(), q0, world, Sensors::new(seed))
                .map_err(|e| e.to_string())?;
            rig_loop(sim, &socket, impairments, seed, stop);
        }
        Arm::FellerBuncher(arm) => {
            let q0: [f64; 5] = machine.home_rad().try_into().map_err(|_| "not 5 joints")?;
            let sim = MachineSim::new(machine, *arm.chain(), q0, world, Sensors::new(seed))
                .map_err(|e| e.to_string())?;
            rig_loop(sim, &socket, impairments, seed, stop);
        }
    }
    Ok(())
}

/// Sensor status bit 0: the valves are powered (driven from a fresh enabled command).
pub const STATUS_VALVES_POWERED: u8 = 1;

/// The machine side of the link on the caller's clock: takes command frames (accepted only
/// when newer by sequence, so duplicates, replays and reordered frames are dropped and
/// counted), drives the valves only from a fresh enabled command — the machine-side
/// watchdog: no newer enabled command for 100 ms, or bit 1 (neutral now), and the valves go
/// to neutral by themselves — and makes each tick's sensor frame.
pub struct MachineSide<const N: usize> {
    sim: MachineSim<N>,
    receiver: Receiver,
    /// The newest accepted command: set-points, flags, when it arrived (ns).
    command: Option<([f64; N], u8, u64)>,
    sequence: u32,
    powered: bool,
}

impl<const N: usize> MachineSide<N> {
    /// The machine side of `sim`, valves neutral until a command arrives.
    pub fn new(sim: MachineSim<N>) -> Self {
        Self {
            sim,
            receiver: Receiver::carrying(Carries::Command(N)),
            command: None,
            sequence: 0,
            powered: false,
        }
    }

    /// Takes one datagram received at `now_ns`; true when it was a newer command frame
    /// for this machine's joint count.
    pub fn receive(&mut self, bytes: &[u8], now_ns: u64) -> bool {
        if let Received::Frame { frame, .. } = self.receiver.accept(bytes, now_ns)
            && let Payload::Command {
                setpoints_rad,
                flags,
            } = frame.payload
            && let Ok(q) = <[f64; N]>::try_from(setpoints_rad)
        {
            self.command = Some((q, flags, now_ns));
            return true;
        }
        false
    }

    /// One tick of `dt_s` at `now_ns`: the valves track the newest command while it is
    /// enabled and at most [`WATCHDOG_NS`] old, else neutral. Returns the sensor frame
    /// (status bit 0: [`STATUS_VALVES_POWERED`]), or `None` when the simulation failed.
    pub fn step(&mut self, now_ns: u64, dt_s: f64) -> Option<Frame> {
        let fresh = self.command.filter(|(_, flags, at)| {
            flags & 1 == 1 && flags & 2 == 0 && now_ns.saturating_sub(*at) <= WATCHDOG_NS
        });
        self.powered = fresh.is_some();
        let stepped = match fresh {
            Some((q, _, _)) => self.sim.step(&q, dt_s),
            None => self.sim.step_neutral(dt_s),
        };
        stepped.ok()?;
        let (joints, pressures) = self.sim.measure();
        self.sequence = self.sequence.wrapping_add(1);
        Some(Frame {
            sequence: self.sequence,
            timestamp_ns: now_ns,
            payload: Payload::Sensor {
                joints_rad: joints.to_vec(),
                pressures_pa: pressures.to_vec(),
                status: if self.powered {
                    STATUS_VALVES_POWERED
                } else {
                    0
                },
            },
        })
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
    /// reordered frames; invalid).
    pub fn stats(&self) -> LinkStats {
        self.receiver.stats()
    }
}

fn rig_loop<const N: usize>(
    sim: MachineSim<N>,
    socket: &UdpSocket,
    impairments: Impairments,
    seed: u64,
    stop: &Arc<AtomicBool>,
) {
    let started = Instant::now();
    let mut machine = MachineSide::new(sim);
    let mut rng = Rng::new(seed ^ 0x7269_6721);
    let mut peer: Option<SocketAddr> = None;
    let mut outgoing: VecDeque<(Instant, Vec<u8>)> = VecDeque::new();
    let mut buffer = vec![0u8; 2048];
    run_fixed_rate(Duration::from_millis(1), stop, |_, _| {
        let now = started.elapsed();
        let now_ns = now.as_nanos() as u64;
        while let Ok((size, from)) = socket.recv_from(&mut buffer) {
            if machine.receive(&buffer[..size], now_ns) {
                peer = Some(from);
            }
        }
        let Some(frame) = machine.step(now_ns, 1e-3) else {
            return false;
        };
        let frozen = impairments.freeze_after.is_some_and(|after| now >= after);
        if let (Some(_), Ok(mut bytes), false) = (peer, encode(&frame), frozen)
            && rng.uniform() >= impairments.loss
        {
            if rng.uniform() < impairments.corrupt {
                let at = (rng.uniform() * bytes.len() as f64) as usize % bytes.len();
                bytes[at] ^= 0x5a;
            }
            let due = Instant::now() + impairments.delay;
            if rng.uniform() < impairments.duplicate {
                outgoing.push_back((due, bytes.clone()));
            }
            outgoing.push_back((due, bytes));
        }
        while let (Some((due, _)), Some(to)) = (outgoing.front(), peer) {
            if *due > Instant::now() {
                break;
            }
            if let Some((_, bytes)) = outgoing.pop_front() {
                let _ = socket.send_to(&bytes, to);
            }
        }
        true
    });
}
