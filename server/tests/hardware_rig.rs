//! The hardware backend against `hydrotwin rig` over real UDP on loopback, both ends under
//! the machine's link key: with 10 % of the sensor frames lost and 50 ms of delay the session
//! keeps running and the operator's joystick moves the rig's machine; when the rig is killed
//! (the link cut) the session faults within the watchdog time and sends the valves neutral;
//! the rig's machine side in this process faults the session with the machine's own causes
//! (a cut, its e-stop, its valves' supply, a restart), each latched until enabled again.

#![allow(
    clippy::too_many_lines,
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report; each test reads as one story, end to end"
)]

use hydrotwin::hardware::machine_link::HardwareBackend;
use hydrotwin::hardware::protocol::{LinkHealth, LinkKey};
use hydrotwin::session::live::{SessionCommand, SessionCore, SessionHandle, Snapshot, spawn};
use hydrotwin::session::safety::SafetyState;
use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod common;

/// A data directory of its own with the excavator's link key, `link-keys/excavator-cat215.key`
/// (as `hydrotwin serve` reads it), and the key.
fn data_dir(name: &str) -> (PathBuf, LinkKey) {
    let dir = std::env::temp_dir().join(format!("hydrotwin-rig-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("link-keys")).unwrap();
    let key = LinkKey::write_new(&key_path(&dir)).unwrap();
    (dir, key)
}

fn key_path(dir: &Path) -> PathBuf {
    dir.join("link-keys").join("excavator-cat215.key")
}

fn rig(dir: &Path, args: &[&str]) -> (Child, SocketAddr) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_hydrotwin"))
        .args([
            "rig",
            "--machine",
            "excavator-cat215",
            "--listen",
            "127.0.0.1:0",
            "--key-file",
        ])
        .arg(key_path(dir))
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

fn session(machine_addr: SocketAddr, key: LinkKey) -> SessionHandle {
    let (_, _, _, controller) = common::excavator_at_home();
    let backend =
        HardwareBackend::<4>::connect("127.0.0.1:0".parse().unwrap(), machine_addr, key).unwrap();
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
    let (dir, key) = data_dir("lossy");
    let (mut child, addr) = rig(&dir, &["--loss", "0.1", "--delay-ms", "50"]);
    let mut s = session(addr, key);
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
    let _ = std::fs::remove_dir_all(dir);
}

/// `hydrotwin rig` alone, driven by a bare UDP client: its sensor frames say the valves are
/// powered (status bit 0) while fresh enabled commands arrive; silence, and then a replayed
/// old command stream, leave them neutral by the machine-side watchdog within 100 ms (plus
/// the scheduling of two processes on loopback); fresh commands power them again.
#[test]
fn the_rig_puts_its_valves_neutral_by_itself_without_fresh_commands() {
    use hydrotwin::hardware::protocol::{Carries, LinkEnd, Payload, Received};
    use hydrotwin::hardware::rig::STATUS_VALVES_POWERED;
    use std::net::UdpSocket;

    let (dir, key) = data_dir("watchdog");
    let (mut child, addr) = rig(&dir, &[]);
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    socket.set_nonblocking(true).unwrap();
    let home: [f64; 4] = hydrotwin::machines::load("excavator-cat215")
        .unwrap()
        .home_rad()
        .try_into()
        .unwrap();
    let command = Payload::Command {
        setpoints_rad: home.to_vec(),
        flags: 1,
    };
    let mut client = LinkEnd::new(key, Carries::Sensor(4), 0xc1);
    let started = Instant::now();
    let mut buffer = vec![0u8; 2048];
    let mut recorded: Vec<Vec<u8>> = Vec::new();
    // Sends what `next` gives (one each millisecond: `Some(None)` a fresh command, recorded;
    // `Some(Some(i))` the i-th recorded one again; `None` nothing) for `duration` and returns
    // when each fresh sensor frame arrived (s since the start) with its valves-powered bit.
    let mut exchange = |next: &mut dyn FnMut() -> Option<Option<usize>>, duration: Duration| {
        let until = Instant::now() + duration;
        let mut frames = Vec::new();
        while Instant::now() < until {
            let now_ns = started.elapsed().as_nanos() as u64;
            match next() {
                Some(None) => {
                    let mut out = Vec::new();
                    client.seal_into(&command, now_ns, &mut out).unwrap();
                    socket.send_to(&out, addr).unwrap();
                    recorded.push(out);
                }
                Some(Some(i)) => {
                    socket.send_to(&recorded[i % recorded.len()], addr).unwrap();
                }
                None => {}
            }
            while let Ok((size, _)) = socket.recv_from(&mut buffer) {
                let now = started.elapsed();
                if let Received::Frame { frame, .. } =
                    client.accept(&buffer[..size], now.as_nanos() as u64)
                    && let Payload::Sensor { status, .. } = frame.payload
                {
                    frames.push((now.as_secs_f64(), status & STATUS_VALVES_POWERED != 0));
                }
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        frames
    };
    let driving = exchange(&mut || Some(None), Duration::from_millis(500));
    let tail = &driving[driving.len() / 2..];
    assert!(
        !tail.is_empty() && tail.iter().all(|(_, powered)| *powered),
        "powered while fresh commands arrive: {} frames",
        driving.len()
    );

    let cut_at = started.elapsed().as_secs_f64();
    let silent = exchange(&mut || None, Duration::from_millis(400));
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

    // A replay of the old stream (authenticated, but sequence numbers it has seen) is not
    // fresh.
    let mut i = 0;
    let replay = exchange(
        &mut || {
            i += 1;
            Some(Some(i))
        },
        Duration::from_millis(400),
    );
    assert!(!replay.is_empty() && replay.iter().all(|(_, powered)| !powered));

    let resumed = exchange(&mut || Some(None), Duration::from_millis(300));
    assert!(resumed.last().is_some_and(|(_, powered)| *powered));
    child.kill().unwrap();
    child.wait().unwrap();
    let _ = std::fs::remove_dir_all(dir);
}

/// A trainer starts a hardware session on the rig through `hydrotwin serve`'s REST; it
/// streams the rig's joints like any other session.
#[test]
fn serve_runs_a_hardware_session_named_by_address() {
    let (dir, _) = data_dir("serve");
    let (mut child, rig_addr) = rig(&dir, &[]);
    let runtime = tokio::runtime::Runtime::new().unwrap();
    runtime.block_on(async {
        let server = hydrotwin::serve::start(hydrotwin::serve::ServeConfig {
            bind: "127.0.0.1:0".parse().unwrap(),
            sessions: Vec::new(),
            data_dir: Some(dir.clone()),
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
    let _ = std::fs::remove_dir_all(dir);
}

/// What the test does to its in-process machine, between the machine's ticks.
#[derive(Default)]
struct Knobs {
    /// The link cut both ways.
    cut: std::sync::atomic::AtomicBool,
    /// The machine's own e-stop pressed.
    estop: std::sync::atomic::AtomicBool,
    /// Its valves' supply off.
    unpowered: std::sync::atomic::AtomicBool,
    /// Restart the I/O computer (a new epoch) at the next tick.
    restart: std::sync::atomic::AtomicBool,
    /// Ticks the valves were powered.
    powered_ticks: std::sync::atomic::AtomicU64,
    stop: Arc<std::sync::atomic::AtomicBool>,
}

use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;

/// The rig's machine side (`MachineSide`, as `hydrotwin rig` runs it) in a thread of this
/// test, at 1 kHz over real UDP on loopback, with the [`Knobs`].
fn machine_in_process(
    key: LinkKey,
    knobs: Arc<Knobs>,
) -> (std::thread::JoinHandle<()>, SocketAddr) {
    use control_core::sim::{Environment, MachineSim, Sensors};
    use hydrotwin::hardware::rig::MachineSide;
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    socket.set_nonblocking(true).unwrap();
    let addr = socket.local_addr().unwrap();
    let (machine, arm, q0, _) = common::excavator_at_home();
    let make = move |epoch: u64| {
        let sim = MachineSim::new(
            &machine,
            *arm.chain(),
            q0,
            Environment::empty(0.1),
            Sensors::new(1),
        )
        .unwrap();
        MachineSide::new(sim, key.clone(), epoch)
    };
    let thread = std::thread::spawn(move || {
        let started = Instant::now();
        let mut side = make(0xa1);
        let mut epoch = 0xa1;
        let (mut buffer, mut out) = (vec![0u8; 2048], Vec::new());
        let stop = Arc::clone(&knobs.stop);
        hydrotwin::session::timing::run_fixed_rate(Duration::from_millis(1), &stop, |_, _| {
            let now_ns = started.elapsed().as_nanos() as u64;
            if knobs.restart.swap(false, Relaxed) {
                epoch += 1;
                side = make(epoch);
            }
            side.estop_pressed = knobs.estop.load(Relaxed);
            side.valve_supply = !knobs.unpowered.load(Relaxed);
            let cut = knobs.cut.load(Relaxed);
            while let Ok((size, from)) = socket.recv_from(&mut buffer) {
                if !cut {
                    side.receive(&buffer[..size], from, now_ns);
                }
            }
            let Some(payload) = side.step(now_ns, 1e-3) else {
                return false;
            };
            if side.valves_powered() {
                knobs.powered_ticks.fetch_add(1, Relaxed);
            }
            if let (Some(to), false) = (side.seal(&payload, now_ns, &mut out), cut) {
                let _ = socket.send_to(&out, to);
            }
            true
        });
    });
    (thread, addr)
}

fn states(snapshots: &[Snapshot]) -> Vec<(SafetyState, Option<MachineFault>)> {
    let mut out: Vec<(SafetyState, Option<MachineFault>)> = Vec::new();
    for s in snapshots {
        if out.last() != Some(&(s.safety, s.machine_fault)) {
            out.push((s.safety, s.machine_fault));
        }
    }
    out
}

use hydrotwin::session::safety::{MachineFault, SafetyRefusal};

/// Issue 18 item 2, and the restart of item 1, against the machine side over real UDP: a
/// 300 ms cut with the deadman held faults the session (link lost), and when the link comes
/// back it does not drive again — the machine's valves stay unpowered for 400 ms of the
/// operator's input — until the operator enables (before, it drove 1 ms after the link
/// returned); the machine's own e-stop and its valves' supply off fault it with their cause,
/// an enable refused while the e-stop is pressed; a restart of the machine's I/O computer is
/// a clean re-pairing that waits for an enable (before, a restart at sequence 1 left the
/// session faulted for good).
#[test]
fn machine_faults_latch_until_the_operator_enables_again() {
    let key = LinkKey::new([0x24; 32]);
    let knobs = Arc::new(Knobs::default());
    let (thread, addr) = machine_in_process(key.clone(), Arc::clone(&knobs));
    let mut s = session(addr, key);
    let warmup = run_for(&mut s, Duration::from_millis(300), false);
    assert_eq!(
        warmup.last().unwrap().safety,
        SafetyState::Disabled,
        "{:?}",
        states(&warmup)
    );
    s.send(SessionCommand::Enable).unwrap();
    let driving = run_for(&mut s, Duration::from_millis(300), true);
    assert_eq!(
        driving.last().unwrap().safety,
        SafetyState::Running,
        "{:?}",
        states(&driving)
    );

    // The cut: faulted within the watchdog's 100 ms (and the scheduling), the cause said.
    knobs.cut.store(true, Relaxed);
    let cut = run_for(&mut s, Duration::from_millis(300), true);
    let at = cut
        .iter()
        .position(|x| x.safety == SafetyState::MachineFault)
        .unwrap_or_else(|| panic!("{:?}", states(&cut)));
    assert!(
        cut[at].time_s - cut[0].time_s <= 0.2,
        "{} s",
        cut[at].time_s - cut[0].time_s
    );
    assert_eq!(cut[at].machine_fault, Some(MachineFault::LinkLost));
    // Back: the operator keeps pushing, the machine is not driven.
    knobs.cut.store(false, Relaxed);
    std::thread::sleep(Duration::from_millis(50));
    let powered_before = knobs.powered_ticks.load(Relaxed);
    let back = run_for(&mut s, Duration::from_millis(400), true);
    assert!(
        back.iter().all(|x| x.safety == SafetyState::MachineFault),
        "{:?}",
        states(&back)
    );
    assert_eq!(
        knobs.powered_ticks.load(Relaxed),
        powered_before,
        "valves powered"
    );
    assert_eq!(
        back.last().unwrap().machine_link.unwrap().health,
        LinkHealth::Healthy
    );
    s.send(SessionCommand::Enable).unwrap();
    let resumed = run_for(&mut s, Duration::from_millis(200), true);
    assert_eq!(
        resumed.last().unwrap().safety,
        SafetyState::Running,
        "{:?}",
        states(&resumed)
    );
    assert!(knobs.powered_ticks.load(Relaxed) > powered_before);

    // The machine's own e-stop: faulted with its cause; an enable is refused while pressed.
    knobs.estop.store(true, Relaxed);
    let pressed = run_for(&mut s, Duration::from_millis(200), true);
    let last = pressed.last().unwrap();
    assert_eq!(
        (last.safety, last.machine_fault),
        (SafetyState::MachineFault, Some(MachineFault::MachineEStop)),
        "{:?}",
        states(&pressed)
    );
    while s.applied.try_recv().is_ok() {}
    s.send(SessionCommand::Enable).unwrap();
    run_for(&mut s, Duration::from_millis(50), true);
    let refused = std::iter::from_fn(|| s.applied.try_recv().ok())
        .find(|a| a.command == SessionCommand::Enable)
        .unwrap();
    assert_eq!(
        refused.refused,
        Some(SafetyRefusal::MachineFault(MachineFault::MachineEStop))
    );
    knobs.estop.store(false, Relaxed);
    run_for(&mut s, Duration::from_millis(50), true);
    s.send(SessionCommand::Enable).unwrap();
    let released = run_for(&mut s, Duration::from_millis(200), true);
    assert_eq!(
        released.last().unwrap().safety,
        SafetyState::Running,
        "{:?}",
        states(&released)
    );

    // The valves' supply off while driven: faulted once the grace has passed.
    knobs.unpowered.store(true, Relaxed);
    let unpowered = run_for(&mut s, Duration::from_millis(500), true);
    let last = unpowered.last().unwrap();
    assert_eq!(
        (last.safety, last.machine_fault),
        (
            SafetyState::MachineFault,
            Some(MachineFault::ValvesUnpowered)
        ),
        "{:?}",
        states(&unpowered)
    );
    knobs.unpowered.store(false, Relaxed);
    s.send(SessionCommand::Enable).unwrap();
    let repowered = run_for(&mut s, Duration::from_millis(300), true);
    assert_eq!(
        repowered.last().unwrap().safety,
        SafetyState::Running,
        "{:?}",
        states(&repowered)
    );

    // A restart of the machine's I/O computer: a new epoch, a clean re-pairing, an enable.
    knobs.restart.store(true, Relaxed);
    let restarted = run_for(&mut s, Duration::from_millis(600), true);
    let link = restarted.last().unwrap().machine_link.unwrap();
    assert_eq!(
        link.health,
        LinkHealth::Healthy,
        "{link:?}: {:?}",
        states(&restarted)
    );
    assert_eq!(link.stats.restarts, 1, "{link:?}");
    // Held on stale values for the watchdog's 100 ms (the new run's first frames are hellos),
    // then faulted, and not driving again by itself.
    let faulted = restarted
        .iter()
        .position(|x| x.safety == SafetyState::MachineFault)
        .unwrap_or_else(|| panic!("{:?}", states(&restarted)));
    assert!(restarted[faulted].time_s - restarted[0].time_s <= 0.2);
    assert!(
        restarted[faulted..]
            .iter()
            .all(|x| x.safety == SafetyState::MachineFault),
        "{:?}",
        states(&restarted)
    );
    s.send(SessionCommand::Enable).unwrap();
    let again = run_for(&mut s, Duration::from_millis(300), true);
    assert_eq!(
        again.last().unwrap().safety,
        SafetyState::Running,
        "{:?}",
        states(&again)
    );
    s.stop();
    knobs.stop.store(true, Relaxed);
    thread.join().unwrap();
}
