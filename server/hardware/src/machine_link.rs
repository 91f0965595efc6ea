//! The hardware backend: the machine's I/O computer over UDP (`docs/hardware-protocol.md`).
//! Each tick it drains the socket without waiting, keeps the newest fresh sensor frame of
//! its paired machine, and sends one command frame under the link's key; the link's watchdog
//! turns silence into a fault, and the machine's status bits and restarts into the session's
//! machine faults.

use super::protocol::{
    COMMAND_ENABLE, COMMAND_NEUTRAL, Carries, LinkEnd, LinkHealth, LinkKey, LinkReport, Payload,
    Received, STATUS_MACHINE_ESTOP, STATUS_VALVES_POWERED, new_epoch,
};
use hydrotwin_session::backend::{BackendFault, MachineBackend, Measured, Valves};
use hydrotwin_session::safety::MachineFault;
use std::net::{SocketAddr, UdpSocket};
use std::time::Instant;

/// How long the valves may read unpowered after the session starts driving them (the
/// machine's answer to the first enabled commands on its way back), ns.
pub const VALVE_POWER_GRACE_NS: u64 = 250_000_000;

/// A machine over UDP.
pub struct HardwareBackend<const N: usize> {
    socket: UdpSocket,
    machine: SocketAddr,
    link: LinkEnd,
    started: Instant,
    latest: Option<Measured<N>>,
    /// The status bits of the newest sensor frame.
    status: u8,
    /// Since when the valves have been driven (enabled commands without a break), ns.
    driving_since_ns: Option<u64>,
    /// The machine restarted since the last tick asked.
    restarted: bool,
    buffer: Vec<u8>,
    /// The command payload, rewritten each tick in place (no allocation per tick).
    command: Payload,
    out: Vec<u8>,
}

impl<const N: usize> HardwareBackend<N> {
    /// Binds `local` and talks to the machine at `machine` under `key`, in a new epoch.
    pub fn connect(local: SocketAddr, machine: SocketAddr, key: LinkKey) -> std::io::Result<Self> {
        let epoch = new_epoch().map_err(std::io::Error::other)?;
        let socket = UdpSocket::bind(local)?;
        socket.set_nonblocking(true)?;
        Ok(Self {
            socket,
            machine,
            link: LinkEnd::new(key, Carries::Sensor(N), epoch),
            started: Instant::now(),
            latest: None,
            status: 0,
            driving_since_ns: None,
            restarted: false,
            buffer: vec![0; 2048],
            command: Payload::Command {
                setpoints_rad: Vec::with_capacity(N),
                flags: 0,
            },
            out: Vec::with_capacity(256),
        })
    }

    fn now_ns(&self) -> u64 {
        self.started.elapsed().as_nanos() as u64
    }
}

impl<const N: usize> MachineBackend<N> for HardwareBackend<N> {
    fn link(&self) -> Option<LinkReport> {
        Some(self.link.report(self.now_ns()))
    }

    fn machine_fault(&mut self) -> Option<MachineFault> {
        let now = self.now_ns();
        if std::mem::take(&mut self.restarted) {
            return Some(MachineFault::Restarted);
        }
        let driven_long = self
            .driving_since_ns
            .is_some_and(|since| now.saturating_sub(since) > VALVE_POWER_GRACE_NS);
        if self.link.health(now) == LinkHealth::Lost {
            Some(MachineFault::LinkLost)
        } else if self.status & STATUS_MACHINE_ESTOP != 0 {
            Some(MachineFault::MachineEStop)
        } else if driven_long && self.status & STATUS_VALVES_POWERED == 0 {
            Some(MachineFault::ValvesUnpowered)
        } else {
            None
        }
    }

    fn measure(&mut self) -> Result<Measured<N>, BackendFault> {
        // Until nothing more is waiting; any error (an ICMP refusal relayed by the OS) is left
        // to the watchdog, which sees the silence.
        while let Ok((size, from)) = self.socket.recv_from(&mut self.buffer) {
            if from != self.machine {
                continue; // not our machine
            }
            let now = self.now_ns();
            let Received::Frame {
                frame, restarted, ..
            } = self.link.accept(&self.buffer[..size], now)
            else {
                continue;
            };
            self.restarted |= restarted;
            if let Payload::Sensor {
                joints_rad,
                pressures_pa,
                status,
            } = frame.payload
                && let (Ok(joints_rad), Ok(pressures_pa)) = (
                    <[f64; N]>::try_from(joints_rad),
                    <[[f64; 2]; N]>::try_from(pressures_pa),
                )
            {
                self.latest = Some(Measured {
                    joints_rad,
                    pressures_pa,
                });
                self.status = status;
            }
        }
        match (self.link.health(self.now_ns()), self.latest) {
            (LinkHealth::Lost, _) => {
                Err(BackendFault::LinkLost("no sensor frame for 100 ms".into()))
            }
            (_, Some(m)) => Ok(m),
            (_, None) => Err(BackendFault::LinkLost("no sensor frame yet".into())),
        }
    }

    fn command(&mut self, valves: Valves<'_, N>, _dt_s: f64) -> Result<(), BackendFault> {
        let now = self.now_ns();
        let held = self.latest.map(|m| m.joints_rad);
        if let Payload::Command {
            setpoints_rad,
            flags,
        } = &mut self.command
        {
            setpoints_rad.clear();
            match valves {
                Valves::Track(q) => {
                    setpoints_rad.extend_from_slice(q);
                    *flags = COMMAND_ENABLE;
                    self.driving_since_ns.get_or_insert(now);
                }
                Valves::Neutral => {
                    setpoints_rad.extend_from_slice(&held.unwrap_or([0.0; N]));
                    *flags = COMMAND_NEUTRAL;
                    self.driving_since_ns = None;
                }
            }
        }
        self.link
            .seal_into(&self.command, now, &mut self.out)
            .map_err(|e| BackendFault::LinkLost(e.to_string()))?;
        match self.socket.send_to(&self.out, self.machine) {
            Ok(_) => Ok(()),
            // A full send buffer drops this frame; the next tick sends a fresh one.
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => Ok(()),
            Err(e) => Err(BackendFault::LinkLost(e.to_string())),
        }
    }
}
