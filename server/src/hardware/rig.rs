//! `hydrotwin rig`: the simulated machine behind the hardware protocol, so the hardware
//! backend can be tested end to end over real UDP. It takes command frames from whoever
//! sends them, runs the simulation in real time at 1 kHz with the machine-side watchdog
//! (valves neutral without a fresh enabled command for 100 ms), and answers with sensor
//! frames through injectable impairments: loss, delay, duplication, corruption and a freeze
//! (the link cut).

use super::protocol::{Frame, Payload, Received, Receiver, encode};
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
const WATCHDOG_NS: u64 = 100_000_000;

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

fn rig_loop<const N: usize>(
    mut sim: MachineSim<N>,
    socket: &UdpSocket,
    impairments: Impairments,
    seed: u64,
    stop: &Arc<AtomicBool>,
) {
    let started = Instant::now();
    let mut receiver = Receiver::default();
    let mut rng = Rng(seed ^ 0x7269_6721);
    let mut peer: Option<SocketAddr> = None;
    let mut command: Option<([f64; N], u8, u64)> = None;
    let mut outgoing: VecDeque<(Instant, Vec<u8>)> = VecDeque::new();
    let mut buffer = vec![0u8; 2048];
    let mut sequence = 0u32;
    run_fixed_rate(Duration::from_millis(1), stop, |_, _| {
        let now = started.elapsed();
        let now_ns = now.as_nanos() as u64;
        while let Ok((size, from)) = socket.recv_from(&mut buffer) {
            if let Received::Frame { frame, .. } = receiver.accept(&buffer[..size], now_ns)
                && let Payload::Command {
                    setpoints_rad,
                    flags,
                } = frame.payload
                && let Ok(q) = <[f64; N]>::try_from(setpoints_rad)
            {
                peer = Some(from);
                command = Some((q, flags, now_ns));
            }
        }
        let fresh = command.filter(|(_, flags, at)| {
            flags & 1 == 1 && flags & 2 == 0 && now_ns.saturating_sub(*at) <= WATCHDOG_NS
        });
        let stepped = match fresh {
            Some((q, _, _)) => sim.step(&q, 1e-3),
            None => sim.step_neutral(1e-3),
        };
        if stepped.is_err() {
            return false;
        }
        let (joints, pressures) = sim.measure();
        sequence = sequence.wrapping_add(1);
        let frame = Frame {
            sequence,
            timestamp_ns: now_ns,
            payload: Payload::Sensor {
                joints_rad: joints.to_vec(),
                pressures_pa: pressures.to_vec(),
                status: 1,
            },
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
