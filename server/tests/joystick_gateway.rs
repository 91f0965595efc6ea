//! A joystick gateway over UDP on loopback (`docs/hardware-protocol.md`, kinds 3 and 4)
//! drives a simulated session: its state frames move the machine once enabled, it is sent a
//! joystick command frame every tick carrying the laws the loop computed, duplicated and
//! corrupted datagrams change nothing, and when it falls silent the command timeout halts
//! the machine. Both ends speak version 2 under the link's key: the session's first
//! command frames are hellos until the gateway names the session's epoch.

#![allow(
    clippy::too_many_lines,
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report; each test reads as one story, end to end"
)]

use hydrotwin::hardware::protocol::{
    Carries, Frame, LinkEnd, LinkHealth, LinkKey, Payload, Received,
};
use hydrotwin::launch::{BackendChoice, soil, spawn_machine};
use hydrotwin::session::live::{SessionCommand, SessionHandle, Snapshot};
use hydrotwin::session::safety::SafetyState;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

struct Gateway {
    socket: UdpSocket,
    session: Option<SocketAddr>,
    link: LinkEnd,
    /// The last state frame sent (resent as it was to repeat its sequence number).
    last: Vec<u8>,
    /// The laws of the fresh command frames.
    commands: Vec<[[f64; 3]; 6]>,
    /// State frames sent with a new sequence number, and repeating the last one.
    sent_fresh: u64,
    sent_repeated: u64,
}

impl Gateway {
    /// Takes every joystick command frame waiting (and learns where the session is).
    fn drain(&mut self) {
        let mut buffer = [0u8; 2048];
        while let Ok((n, from)) = self.socket.recv_from(&mut buffer) {
            self.session = Some(from);
            if let Received::Frame {
                frame:
                    Frame {
                        payload: Payload::JoystickCommand { axes },
                        ..
                    },
                ..
            } = self.link.accept(&buffer[..n], 0)
            {
                self.commands.push(axes);
            }
        }
    }

    fn state(&mut self, z_m: f64, deadman: bool, repeat_sequence: bool) {
        let Some(to) = self.session else { return };
        if repeat_sequence {
            self.sent_repeated += 1;
        } else {
            self.sent_fresh += 1;
            let mut pose = [0.0; 6];
            pose[2] = z_m;
            let payload = Payload::JoystickState {
                pose,
                velocity: [0.0; 6],
                buttons: u8::from(deadman),
            };
            self.link.seal_into(&payload, 0, &mut self.last).unwrap();
        }
        self.socket.send_to(&self.last, to).unwrap();
    }
}

/// Runs for `duration`, the gateway sending `z` every 10 ms while `sending`.
fn run(
    session: &mut SessionHandle,
    gateway: &mut Gateway,
    duration: Duration,
    send: Option<(f64, bool)>,
) -> Vec<Snapshot> {
    let start = Instant::now();
    let mut sent = start - Duration::from_secs(1);
    let mut out = Vec::new();
    while start.elapsed() < duration {
        gateway.drain();
        if let Some((z, repeat)) = send
            && sent.elapsed() >= Duration::from_millis(10)
        {
            gateway.state(z, true, repeat);
            sent = Instant::now();
        }
        while let Ok(s) = session.snapshots.try_recv() {
            out.push(s);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    out
}

#[test]
fn a_gateway_drives_feels_and_its_silence_halts() {
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    socket.set_nonblocking(true).unwrap();
    let address = socket.local_addr().unwrap();
    let key = LinkKey::new([0x42; 32]);
    let mut gateway = Gateway {
        socket,
        session: None,
        link: LinkEnd::new(key.clone(), Carries::JoystickCommand, 0x6a7e),
        last: Vec::new(),
        commands: Vec::new(),
        sent_fresh: 0,
        sent_repeated: 0,
    };
    let machine = hydrotwin::machines::load("excavator-cat215").unwrap();
    let mut session = spawn_machine(
        &machine,
        1000.0,
        BackendChoice::Sim {
            world: soil(&machine),
            payload_kg: 0.0,
            start_rad: None,
            seed: 1,
        },
        Some((address, key)),
    )
    .unwrap();

    // Command frames arrive every tick, from the start (hellos: the gateway has not named
    // the session's epoch yet), each authenticated.
    let idle = run(&mut session, &mut gateway, Duration::from_millis(300), None);
    assert!(
        gateway.session.is_some(),
        "the session sends joystick commands"
    );
    let heard = gateway.link.stats();
    assert!(
        heard.hellos > 150 && heard.invalid == 0 && heard.accepted == 0,
        "{heard:?} in 0.3 s"
    );
    let z0 = idle.last().unwrap().target[2];

    // Enabled, the gateway's handle (4 mm up) raises the target, under the laws it is sent.
    session.send(SessionCommand::Enable).unwrap();
    gateway.commands.clear();
    let driving = run(
        &mut session,
        &mut gateway,
        Duration::from_millis(800),
        Some((4e-3, false)),
    );
    let last = driving.last().unwrap();
    assert_eq!(last.safety, SafetyState::Running);
    assert!(
        last.target[2] - z0 > 0.02,
        "z target {z0} → {}",
        last.target[2]
    );
    let felt = gateway.commands.last().unwrap();
    assert!(
        felt[2][0] > 0.0 && felt[2][0].is_finite(),
        "z stiffness {felt:?}"
    );
    assert!(
        driving
            .iter()
            .rev()
            .take(50)
            .any(|s| s.joystick_laws[2][0] == felt[2][0]),
        "the laws sent are the loop's"
    );

    // Repeated sequence numbers (duplicates) are dropped: a frozen gateway counter is silence.
    let frozen = run(
        &mut session,
        &mut gateway,
        Duration::from_millis(400),
        Some((4e-3, true)),
    );
    assert!(
        frozen.iter().any(|s| s.safety == SafetyState::StreamLost),
        "duplicates do not keep the session alive"
    );

    // Latched: fresh frames alone do not restart it; enabling again does.
    let fresh = run(
        &mut session,
        &mut gateway,
        Duration::from_millis(100),
        Some((4e-3, false)),
    );
    assert!(fresh.iter().all(|s| s.safety != SafetyState::Running));
    session.send(SessionCommand::Enable).unwrap();

    // Fresh frames again, then silence: halted within the 100 ms timeout and a tick or so.
    let resumed = run(
        &mut session,
        &mut gateway,
        Duration::from_millis(300),
        Some((4e-3, false)),
    );
    assert_eq!(resumed.last().unwrap().safety, SafetyState::Running);
    let cut = run(&mut session, &mut gateway, Duration::from_millis(400), None);
    let halted = cut
        .iter()
        .position(|s| s.safety == SafetyState::StreamLost)
        .expect("silence halts");
    assert!(
        cut[halted].time_s - cut[0].time_s <= 0.13,
        "halted {} s after the last frame",
        cut[halted].time_s - cut[0].time_s
    );
    // Garbage on the socket is not input either.
    if let Some(to) = gateway.session {
        gateway.socket.send_to(b"not a frame", to).unwrap();
    }
    let after = run(&mut session, &mut gateway, Duration::from_millis(100), None);
    assert!(after.iter().all(|s| s.safety == SafetyState::StreamLost));
    // The session counted every datagram it was sent (loopback loses none).
    let link = after.last().unwrap().joystick_link.expect("a gateway link");
    assert_eq!(
        (
            link.stats.accepted,
            link.stats.stale,
            link.stats.invalid,
            link.stats.lost
        ),
        (gateway.sent_fresh, gateway.sent_repeated, 1, 0),
        "{link:?}"
    );
    assert_eq!(link.health, LinkHealth::Lost, "silent for 0.5 s");
    assert_eq!(
        after.last().unwrap().machine_link,
        None,
        "a simulated machine"
    );
    session.stop();
}
