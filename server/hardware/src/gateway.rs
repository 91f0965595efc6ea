//! The joystick gateway over UDP (`docs/hardware-protocol.md`, kinds 3 and 4): each tick the
//! loop drains the gateway's joystick state frames without waiting (the newest wins; late and
//! duplicated ones are dropped by sequence) and sends one joystick command frame with the
//! laws the operator should feel, under the link's key (a frame not authenticated, not naming
//! this run's epoch or not newer is dropped). A silent gateway is the operator's silence: the session's
//! command timeout (100 ms) halts the machine.

use super::protocol::{Carries, LinkEnd, LinkKey, LinkReport, Payload, Received, new_epoch};
use hydrotwin_session::backend::{HandleInput, JoystickDevice};
use std::net::{SocketAddr, UdpSocket};
use std::time::Instant;

/// Buttons bit: the deadman is held.
const DEADMAN: u8 = 1;

/// A joystick gateway at a UDP address.
pub struct JoystickGateway {
    socket: UdpSocket,
    gateway: SocketAddr,
    link: LinkEnd,
    started: Instant,
    buffer: Vec<u8>,
    out: Vec<u8>,
}

impl JoystickGateway {
    /// Binds `local` and talks to the gateway at `gateway` under `key`, in a new epoch.
    pub fn connect(local: SocketAddr, gateway: SocketAddr, key: LinkKey) -> std::io::Result<Self> {
        let epoch = new_epoch().map_err(std::io::Error::other)?;
        let socket = UdpSocket::bind(local)?;
        socket.set_nonblocking(true)?;
        Ok(Self {
            socket,
            gateway,
            link: LinkEnd::new(key, Carries::JoystickState, epoch),
            started: Instant::now(),
            buffer: vec![0; 2048],
            out: Vec::with_capacity(256),
        })
    }

    /// The local address (the gateway sends its state frames here).
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.socket.local_addr()
    }
}

impl JoystickDevice for JoystickGateway {
    fn link(&self) -> Option<LinkReport> {
        Some(self.link.report(self.started.elapsed().as_nanos() as u64))
    }

    fn poll(&mut self) -> Option<HandleInput> {
        let mut newest = None;
        while let Ok((size, from)) = self.socket.recv_from(&mut self.buffer) {
            if from != self.gateway {
                continue;
            }
            let now = self.started.elapsed().as_nanos() as u64;
            if let Received::Frame { frame, .. } = self.link.accept(&self.buffer[..size], now)
                && let Payload::JoystickState {
                    pose,
                    velocity,
                    buttons,
                } = frame.payload
            {
                newest = Some(HandleInput {
                    pose,
                    velocity,
                    deadman: buttons & DEADMAN != 0,
                });
            }
        }
        newest
    }

    fn command(&mut self, laws: &[[f64; 3]; 6]) {
        let now = self.started.elapsed().as_nanos() as u64;
        let payload = Payload::JoystickCommand { axes: *laws };
        // Non-finite laws cannot be framed; a lost frame is replaced by the next tick's.
        if self.link.seal_into(&payload, now, &mut self.out).is_ok() {
            let _ = self.socket.send_to(&self.out, self.gateway);
        }
    }
}
