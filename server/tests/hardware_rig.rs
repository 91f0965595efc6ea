//! The hardware backend against `hydrotwin rig` over real UDP on loopback: with 10 % of the
//! sensor frames lost and 50 ms of delay the session keeps running and the operator's
//! joystick moves the rig's machine; when the rig is killed (the link cut) the session faults
//! within the watchdog time and sends the valves neutral.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use control_core::controller::{Controller, ControllerConfig};
use control_core::dynamics::{ExcavatorGravity, Parameterised};
use control_core::machine::{Arm, LinkInertia};
use hydrotwin::hardware::backend::HardwareBackend;
use hydrotwin::hardware::protocol::LinkHealth;
use hydrotwin::session::live::{SessionCommand, SessionCore, SessionHandle, Snapshot, spawn};
use hydrotwin::session::safety::SafetyState;
use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn rig(args: &[&str]) -> (Child, SocketAddr) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_hydrotwin"))
        .args([
            "rig",
            "--machine",
            "excavator-cat215",
            "--listen",
            "127.0.0.1:0",
        ])
        .args(args)
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let line = lines.next().unwrap().unwrap();
    let addr = line
        .split_whitespace()
        .find_map(|w| w.parse::<SocketAddr>().ok())
        .unwrap_or_else(|| panic!("no address in {line:?}"));
    std::thread::spawn(move || for _ in lines {});
    (child, addr)
}

fn session(machine_addr: SocketAddr) -> SessionHandle {
    let machine = hydrotwin::machines::load("excavator-cat215").unwrap();
    let Arm::Excavator(arm) = machine.arm else {
        panic!("excavator")
    };
    let q0: [f64; 4] = machine.home_rad().try_into().unwrap();
    let links: [LinkInertia; 4] = machine.links.clone().try_into().unwrap();
    let model = Box::new(Parameterised {
        model: ExcavatorGravity,
        parameters: ExcavatorGravity::parameters(arm.chain(), &links),
    });
    let controller =
        Controller::new(&machine, arm, arm, model, ControllerConfig::default(), q0).unwrap();
    let backend =
        HardwareBackend::<4>::connect("127.0.0.1:0".parse().unwrap(), machine_addr).unwrap();
    spawn(Box::new(
        SessionCore::new(controller, Box::new(backend), None, 1000.0).unwrap(),
    ))
    .unwrap()
}

fn run_for(session: &mut SessionHandle, duration: Duration, drive: bool) -> Vec<Snapshot> {
    let start = Instant::now();
    let mut sent = Instant::now() - Duration::from_secs(1);
    let mut out = Vec::new();
    while start.elapsed() < duration {
        if drive && sent.elapsed() >= Duration::from_millis(10) {
            let mut pose = [0.0; 6];
            pose[2] = 4e-3;
            session
                .send(SessionCommand::Joystick {
                    pose,
                    velocity: [0.0; 6],
                    deadman: true,
                })
                .unwrap();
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
fn the_hardware_backend_rides_a_lossy_link_and_halts_when_it_is_cut() {
    let (mut child, addr) = rig(&["--loss", "0.1", "--delay-ms", "50"]);
    let mut s = session(addr);
    // The rig answers once it has heard a command; give the link a moment.
    let warmup = run_for(&mut s, Duration::from_millis(500), false);
    assert!(
        warmup.iter().rev().take(100).all(|x| !x.faulted),
        "the link came up"
    );
    let boom0 = warmup.last().unwrap().joints_rad[1];

    s.send(SessionCommand::Enable).unwrap();
    let driving = run_for(&mut s, Duration::from_millis(1500), true);
    let faulted = driving.iter().filter(|x| x.faulted).count();
    assert!(
        faulted * 100 <= driving.len(),
        "{faulted} of {} ticks faulted",
        driving.len()
    );
    assert!(
        driving
            .iter()
            .filter(|x| x.safety == SafetyState::Running)
            .count()
            > driving.len() / 2
    );
    let last = driving.last().unwrap();
    // The session's counters see the rig's 10 % loss.
    let link = last.machine_link.expect("a machine link");
    let share_lost = link.stats.lost as f64 / (link.stats.accepted + link.stats.lost) as f64;
    assert!(
        link.stats.accepted > 500 && (0.05..0.15).contains(&share_lost),
        "{link:?}: {share_lost} lost"
    );
    assert_eq!(link.health, LinkHealth::Healthy, "{link:?}");
    assert!(
        (last.joints_rad[1] - boom0).abs() > 0.01,
        "the rig's boom moved: {boom0} → {}",
        last.joints_rad[1]
    );

    // Cut the link.
    child.kill().unwrap();
    child.wait().unwrap();
    let cut = run_for(&mut s, Duration::from_millis(500), true);
    let first_fault = cut
        .iter()
        .position(|x| x.faulted)
        .expect("the session faults");
    assert!(
        cut[first_fault].time_s - cut[0].time_s <= 0.2,
        "faulted {} s after the cut",
        cut[first_fault].time_s - cut[0].time_s
    );
    assert!(
        cut[first_fault..].iter().all(|x| x.faulted),
        "and stays faulted"
    );
    let link = cut.last().unwrap().machine_link.expect("a machine link");
    assert_eq!(link.health, LinkHealth::Lost, "{link:?}");
    s.stop();
}

/// `hydrotwin rig` alone, driven by a bare UDP client: its sensor frames say the valves are
/// powered (status bit 0) while fresh enabled commands arrive; silence, and then a replayed
/// old command stream, leave them neutral by the machine-side watchdog within 100 ms (plus
/// the scheduling of two processes on loopback); fresh commands power them again.
#[test]
fn the_rig_puts_its_valves_neutral_by_itself_without_fresh_commands() {
    use hydrotwin::hardware::protocol::{Frame, Payload, Received, Receiver, encode};
    use hydrotwin::hardware::rig::STATUS_VALVES_POWERED;
    use std::net::UdpSocket;

    let (mut child, addr) = rig(&[]);
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    socket.set_nonblocking(true).unwrap();
    let home: [f64; 4] = hydrotwin::machines::load("excavator-cat215")
        .unwrap()
        .home_rad()
        .try_into()
        .unwrap();
    let command = |sequence: u32| {
        encode(&Frame {
            sequence,
            timestamp_ns: 0,
            payload: Payload::Command {
                setpoints_rad: home.to_vec(),
                flags: 1,
            },
        })
        .unwrap()
    };
    let mut receiver = Receiver::default();
    let started = Instant::now();
    let mut buffer = vec![0u8; 2048];
    // Sends `sequences` (one each millisecond) for `duration` and returns when each sensor
    // frame arrived (s since the start) with its valves-powered bit.
    let mut exchange = |sequences: &mut dyn Iterator<Item = u32>, duration: Duration| {
        let until = Instant::now() + duration;
        let mut frames = Vec::new();
        while Instant::now() < until {
            if let Some(sequence) = sequences.next() {
                socket.send_to(&command(sequence), addr).unwrap();
            }
            while let Ok((size, _)) = socket.recv_from(&mut buffer) {
                let now = started.elapsed();
                if let Received::Frame { frame, .. } =
                    receiver.accept(&buffer[..size], now.as_nanos() as u64)
                    && let Payload::Sensor { status, .. } = frame.payload
                {
                    frames.push((now.as_secs_f64(), status & STATUS_VALVES_POWERED != 0));
                }
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        frames
    };
    let driving = exchange(&mut (1..), Duration::from_millis(500));
    let tail = &driving[driving.len() / 2..];
    assert!(
        !tail.is_empty() && tail.iter().all(|(_, powered)| *powered),
        "powered while fresh commands arrive: {} frames",
        driving.len()
    );

    let cut_at = started.elapsed().as_secs_f64();
    let silent = exchange(&mut std::iter::empty(), Duration::from_millis(400));
    let neutral = silent
        .iter()
        .find(|(_, powered)| !powered)
        .expect("the watchdog puts the valves to neutral");
    let after_s = neutral.0 - cut_at;
    assert!(
        (0.09..=0.2).contains(&after_s),
        "neutral {after_s} s after the last command (watchdog 0.1 s)"
    );
    assert!(
        silent
            .iter()
            .skip_while(|(_, powered)| *powered)
            .all(|(_, powered)| !powered),
        "and stays neutral"
    );

    // A replay of the old stream (sequence numbers it has seen) is not fresh.
    let replay = exchange(&mut (1..100).cycle(), Duration::from_millis(400));
    assert!(!replay.is_empty() && replay.iter().all(|(_, powered)| !powered));

    let resumed = exchange(&mut (10_000..), Duration::from_millis(300));
    assert!(resumed.last().is_some_and(|(_, powered)| *powered));
    child.kill().unwrap();
    child.wait().unwrap();
}

/// A trainer starts a hardware session on the rig through `hydrotwin serve`'s REST; it
/// streams the rig's joints like any other session.
#[test]
fn serve_runs_a_hardware_session_named_by_address() {
    let (mut child, rig_addr) = rig(&[]);
    let runtime = tokio::runtime::Runtime::new().unwrap();
    runtime.block_on(async {
        let server = hydrotwin::serve::start(hydrotwin::serve::ServeConfig {
            bind: "127.0.0.1:0".parse().unwrap(),
            sessions: Vec::new(),
            ..hydrotwin::serve::ServeConfig::default()
        })
        .await
        .unwrap();
        let spec: hydrotwin::serve::spec::SessionSpec = serde_json::from_value(
            serde_json::json!({"backend": "hardware", "address": rig_addr.to_string()}),
        )
        .unwrap();
        let session = server.state.start_session(&spec).unwrap();
        assert_eq!(session.info.backend, "hardware");
        let mut frames = session.subscribe().unwrap();
        // Frames carry the rig's measured joints once the link is up.
        let deadline = Instant::now() + Duration::from_secs(5);
        let joints = loop {
            assert!(Instant::now() < deadline, "no joints from the rig");
            let frame = tokio::time::timeout(Duration::from_secs(2), frames.recv())
                .await
                .unwrap()
                .unwrap();
            let (_, payload) = frame
                .messages
                .iter()
                .find(|(t, _)| *t == hydrotwin::record::Topic::Joints)
                .unwrap();
            let v: serde_json::Value = serde_json::from_slice(payload).unwrap();
            let q: Vec<Option<f64>> = v["measured_rad"]
                .as_array()
                .unwrap()
                .iter()
                .map(serde_json::Value::as_f64)
                .collect();
            if q.iter().all(Option::is_some) {
                break q;
            }
        };
        assert_eq!(joints.len(), 4);
        let status = session.describe()["status"].clone();
        assert_eq!(status["faulted"], false, "{status}");
        let machine = &status["links"]["machine"];
        assert!(machine["accepted"].as_u64() > Some(0), "{status}");
        assert_eq!(machine["invalid"], 0, "{status}");
        assert!(status["links"]["joystick"].is_null(), "{status}");
        server.shutdown().await;
    });
    child.kill().unwrap();
    child.wait().unwrap();
}
