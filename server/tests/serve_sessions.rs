//! Session management, the catalog and replay, over real sockets on 127.0.0.1: a trainer
//! starts several sessions (another machine, a scenario's world, a trainee, position
//! control) and ends one (its clients' streams end, its recording is closed and
//! catalogued); bad requests are refused with the field at fault, other roles with 403;
//! recordings are listed, downloaded and read back whole; a replay streams the recorded
//! frames again, in order, through the same `foxglove.websocket.v1` path; every command is in
//! the event log with its outcome; sign-in sets a cookie that then authorises; a scenario run
//! keeps its scores under the trainee; the SQLite file outlives the server.

#![allow(
    clippy::too_many_lines,
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report; each test reads as one story, end to end"
)]

use futures_util::{SinkExt, StreamExt};
use hydrotwin::catalog::Catalog;
use hydrotwin::serve::auth::{Role, TokenEntry};
use hydrotwin::serve::{ServeConfig, start};
use serde_json::{Value, json};
use std::net::SocketAddr;
use std::time::Duration;
use tokio::time::timeout;
use tokio_tungstenite::tungstenite::Message;

mod common;
use common::{Socket, http};

fn bearer(token: &str) -> String {
    format!("Authorization: Bearer {token}\r\n")
}

async fn connect(addr: SocketAddr, session: &str) -> Socket {
    connect_as(addr, session, None).await
}

/// Connects to `session` with a token (or none) and reads the three hello messages.
async fn connect_as(addr: SocketAddr, session: &str, token: Option<&str>) -> Socket {
    let token = token.map(|t| format!("&token={t}")).unwrap_or_default();
    let mut socket = common::open(addr, &format!("?session={session}{token}")).await;
    for _ in 0..3 {
        next_message(&mut socket).await;
    }
    socket
}

async fn next_message(socket: &mut Socket) -> Message {
    timeout(Duration::from_secs(5), socket.next())
        .await
        .expect("a message within 5 s")
        .expect("the stream is open")
        .unwrap()
}

/// `(log time, JSON)` of a message data frame.
fn data(message: &Message) -> Option<(u64, Value)> {
    match message {
        Message::Binary(b) if b[0] == 1 => Some((
            u64::from_le_bytes(b[5..13].try_into().unwrap()),
            serde_json::from_slice(&b[13..]).unwrap(),
        )),
        _ => None,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn trainers_manage_sessions_recordings_replays_and_the_catalog_keeps_them() {
    let dir = std::env::temp_dir().join(format!("hydrotwin-sessions-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let token = |t: &str, role, name: &str| TokenEntry {
        token: t.into(),
        role,
        name: name.into(),
    };
    let config = ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        tokens: vec![
            token("trainer-1", Role::Trainer, "tom"),
            token("op-1", Role::Operator, "olivia"),
            token("sup-1", Role::Supervisor, "sam"),
        ],
        data_dir: Some(dir.clone()),
        ..ServeConfig::default()
    };
    let server = start(config).await.unwrap();
    let addr = server.addr;
    let trainer = bearer("trainer-1");

    // Start a feller-buncher in the tree-cutting world, position control, for a trainee.
    let spec = json!({"machine": "feller-buncher-cat325", "scenario": "tree-cutting",
                      "trainee": "tina", "control_mode": "position", "load_model": "static"});
    let created = http(addr, "POST", "/api/sessions", &trainer, &spec.to_string()).await;
    assert_eq!(
        created.status,
        201,
        "{}",
        String::from_utf8_lossy(&created.body)
    );
    let s2 = created.json();
    assert_eq!(s2["id"], "s2");
    assert_eq!(s2["machine"], "feller-buncher-cat325");
    assert_eq!(s2["backend"], "sim");
    assert_eq!(s2["scenario"], "tree-cutting");
    assert_eq!(s2["trainee"], "tina");
    assert_eq!(s2["control_mode"], "position");
    assert_eq!(s2["coordinates"].as_array().unwrap().len(), 5);
    assert_eq!(s2["load_model"], "static");
    let third = http(addr, "POST", "/api/sessions", &trainer, "").await;
    assert_eq!(third.status, 201);
    assert_eq!(third.json()["machine"], "excavator-cat215");
    assert_eq!(third.json()["load_model"], "dynamic", "the default");
    let list = http(addr, "GET", "/api/sessions", "", "").await.json();
    let ids: Vec<&str> = list["sessions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["id"].as_str().unwrap())
        .collect();
    assert_eq!(ids, ["s1", "s2", "s3"]);

    // Refusals: who, and what is wrong with the request.
    let by_operator = http(addr, "POST", "/api/sessions", &bearer("op-1"), "{}").await;
    assert_eq!(by_operator.status, 403);
    assert!(String::from_utf8_lossy(&by_operator.body).contains("Operator olivia"));
    assert_eq!(
        http(addr, "POST", "/api/sessions", "", "{}").await.status,
        401
    );
    for (body, field) in [
        (json!({"machine": "bulldozer"}), "machine"),
        (json!({"scenario": "moon-landing"}), "scenario"),
        (json!({"control_mode": "fast"}), "control_mode"),
        (json!({"reflection": "loud"}), "reflection"),
        (json!({"load_model": "psychic"}), "load_model"),
        (json!({"backend": "hardware"}), "address"),
        // No key for the machine's link: refused, naming the key and how to make one.
        (
            json!({"backend": "hardware", "address": "127.0.0.1:9"}),
            "address",
        ),
        (json!({"joystick": "127.0.0.1:9"}), "joystick"),
        (json!({"backend": "replay"}), "recording"),
        (
            json!({"backend": "sim", "address": "127.0.0.1:9"}),
            "address",
        ),
    ] {
        let refused = http(addr, "POST", "/api/sessions", &trainer, &body.to_string()).await;
        assert_eq!(refused.status, 400, "{body}");
        let message = refused.json()["error"]["message"]
            .as_str()
            .unwrap()
            .to_owned();
        assert!(message.starts_with(field), "{body}: {message}");
        if body.get("address").is_some() && body["backend"] == "hardware"
            || body.get("joystick").is_some()
        {
            assert!(
                message.contains("link") && message.contains("hydrotwin link-key"),
                "{message}"
            );
        }
    }
    let unknown = http(
        addr,
        "POST",
        "/api/sessions",
        &trainer,
        r#"{"colour": "red"}"#,
    )
    .await;
    assert_eq!(unknown.status, 400);
    assert!(String::from_utf8_lossy(&unknown.body).contains("colour"));
    assert_eq!(
        http(addr, "GET", "/api/sessions/s9", "", "").await.status,
        404
    );

    // The new session streams its five joints; the supervisor e-stops it (logged).
    let mut watcher = connect(addr, "s2").await;
    common::subscribe_channel(&mut watcher, 1).await;
    let joints = loop {
        if let Some((_, v)) = data(&next_message(&mut watcher).await) {
            break v;
        }
    };
    assert_eq!(joints["measured_rad"].as_array().unwrap().len(), 5);
    let mut supervisor = connect_as(addr, "s2", Some("sup-1")).await;
    // Service 1: /session/estop.
    supervisor
        .send(common::service_call(1, 7, &json!({})))
        .await
        .unwrap();
    loop {
        if let Message::Binary(b) = next_message(&mut supervisor).await
            && b[0] == 3
        {
            break;
        }
    }
    supervisor.close(None).await.ok();
    tokio::time::sleep(Duration::from_millis(1500)).await;

    // Ending it ends its clients' streams and closes its recording.
    let deleted = http(addr, "DELETE", "/api/sessions/s2", &trainer, "").await;
    assert_eq!(deleted.status, 200);
    let recorded = deleted.json()["recording"]["messages"].as_u64().unwrap();
    assert!(recorded > 7 * 100, "{recorded} messages in 1.5 s at 100 Hz");
    let closed = loop {
        match timeout(Duration::from_secs(5), watcher.next())
            .await
            .unwrap()
        {
            Some(Ok(Message::Close(frame))) => break frame,
            Some(Ok(_)) => {}
            other => panic!("the stream ended without a close: {other:?}"),
        }
    };
    assert_eq!(u16::from(closed.unwrap().code), 1001);
    assert_eq!(
        http(addr, "GET", "/api/sessions/s2", "", "").await.status,
        404
    );
    assert_eq!(
        http(addr, "DELETE", "/api/sessions/s2", &trainer, "")
            .await
            .status,
        404
    );

    // The recording is catalogued, downloads whole and reads back.
    let recordings = http(addr, "GET", "/api/recordings", "", "").await.json();
    let entry = recordings["recordings"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["session"] == "s2")
        .unwrap()
        .clone();
    assert_eq!(entry["machine"], "feller-buncher-cat325");
    assert_eq!(entry["messages"].as_u64(), Some(recorded));
    assert!(entry["ended_ms"].as_i64().is_some());
    let id = entry["id"].as_i64().unwrap();
    let file = http(addr, "GET", &format!("/api/recordings/{id}/file"), "", "").await;
    assert_eq!(file.status, 200);
    assert!(file.headers.contains("attachment; filename="));
    let copy = dir.join("downloaded.mcap");
    std::fs::write(&copy, &file.body).unwrap();
    let recording = hydrotwin::record::read(&copy).unwrap();
    assert!(!recording.truncated);
    assert_eq!(recording.messages.len() as u64, recorded);
    assert_eq!(
        http(addr, "GET", "/api/recordings/999/file", "", "")
            .await
            .status,
        404
    );
    assert_eq!(
        http(addr, "GET", "/api/recordings/x/file", "", "")
            .await
            .status,
        400
    );

    // A replay streams the recorded frames again, in order, over the same protocol.
    let replay = http(
        addr,
        "POST",
        &format!("/api/recordings/{id}/replay"),
        &trainer,
        r#"{"speed": 2}"#,
    )
    .await;
    assert_eq!(
        replay.status,
        201,
        "{}",
        String::from_utf8_lossy(&replay.body)
    );
    let replay = replay.json();
    assert_eq!(replay["backend"], "replay");
    // Its world is the recording's (issue 22 item 3): the console's twin shows the trees.
    assert_eq!(replay["scenario"], "tree-cutting", "{replay}");
    let replay_id = replay["id"].as_str().unwrap().to_owned();
    let mut viewer = connect(addr, &replay_id).await;
    common::subscribe_channel(&mut viewer, 1).await;
    // The stream is stamped in Unix time: the recording's start plus the time since it.
    let start_unix_ns = recording.info.start_unix_ns;
    assert!(start_unix_ns > 1_700_000_000_000_000_000, "{start_unix_ns}");
    let recorded_joints: Vec<(u64, Value)> = recording
        .topic(hydrotwin::record::Topic::Joints)
        .map(|m| (start_unix_ns + m.log_time_ns, m.message()))
        .collect();
    // Everything to the end; the replay then holds there (the stream stays open).
    let mut received = Vec::new();
    loop {
        match timeout(Duration::from_millis(400), viewer.next()).await {
            Ok(Some(Ok(m))) => received.extend(data(&m)),
            Ok(other) => panic!("the replay stream ended: {other:?}"),
            Err(_) => {
                let s = http(addr, "GET", &format!("/api/sessions/{replay_id}"), "", "").await;
                if s.json()["status"]["replay"] == "ended" {
                    break;
                }
            }
        }
    }
    assert!(
        received.len() * 2 > recorded_joints.len(),
        "{} of {} frames",
        received.len(),
        recorded_joints.len()
    );
    let start = recorded_joints
        .iter()
        .position(|r| *r == received[0])
        .expect("the first replayed frame is a recorded one");
    assert_eq!(
        received[..],
        recorded_joints[start..],
        "the replay is the recording from where the viewer joined, to its end"
    );

    // The trainer scrubs: seek shows the frame there (held), play goes on from it, pause
    // holds; a watcher may not steer it, and a bad request is refused.
    let mut trainer_ws = connect_as(addr, &replay_id, Some("trainer-1")).await;
    let replay_service = 10u32;
    let call = |id: u32, body: Value| common::service_call(replay_service, id, &body);
    let t0 = recorded_joints[0].0;
    trainer_ws
        .send(call(1, json!({"action": "seek", "t_s": 0.5})))
        .await
        .unwrap();
    let (t, v) = loop {
        if let Some(d) = data(&next_message(&mut viewer).await) {
            break d;
        }
    };
    let expected = recorded_joints
        .iter()
        .find(|r| r.0 >= t0 + 500_000_000)
        .unwrap();
    assert_eq!(
        (t, &v),
        (expected.0, &expected.1),
        "seek shows the frame at 0.5 s"
    );
    assert!(
        timeout(Duration::from_millis(300), viewer.next())
            .await
            .is_err(),
        "held after the seek"
    );
    trainer_ws
        .send(call(2, json!({"action": "play"})))
        .await
        .unwrap();
    let mut resumed = Vec::new();
    while resumed.len() < 20 {
        resumed.extend(data(&next_message(&mut viewer).await));
    }
    let at = recorded_joints
        .iter()
        .position(|r| r.0 == resumed[0].0)
        .unwrap();
    assert_eq!(
        resumed[..],
        recorded_joints[at..at + 20],
        "play goes on from the seek"
    );
    assert!(resumed[0].0 > t);
    trainer_ws
        .send(call(3, json!({"action": "pause"})))
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(100)).await;
    while timeout(Duration::from_millis(300), viewer.next())
        .await
        .is_ok()
    {}
    let paused = http(addr, "GET", &format!("/api/sessions/{replay_id}"), "", "")
        .await
        .json();
    assert_eq!(paused["status"]["replay"], "paused", "{paused}");
    let mut failures = 0;
    trainer_ws
        .send(call(4, json!({"action": "rewind"})))
        .await
        .unwrap();
    let mut watcher = connect(addr, &replay_id).await;
    watcher
        .send(call(5, json!({"action": "play"})))
        .await
        .unwrap();
    for socket in [&mut trainer_ws, &mut watcher] {
        loop {
            if let Message::Text(t) = next_message(socket).await {
                let v: Value = serde_json::from_str(t.as_str()).unwrap();
                if v["op"] == "serviceCallFailure" {
                    failures += 1;
                    break;
                }
            }
        }
    }
    assert_eq!(failures, 2, "a bad action and a watcher's call are refused");

    // The event log: who did what, with the outcome; not for anonymous clients.
    let events = http(addr, "GET", "/api/events?session=s2", &bearer("sup-1"), "")
        .await
        .json();
    let events = events["events"].as_array().unwrap();
    let find = |action: &str| {
        events
            .iter()
            .find(|e| e["action"] == action)
            .unwrap_or_else(|| panic!("no {action} in {events:?}"))
    };
    assert_eq!(find("POST /api/sessions")["principal"], "tom");
    let estop = find("service /session/estop");
    assert_eq!(estop["role"], "supervisor");
    assert!(estop["outcome"].as_str().unwrap().starts_with("ok"));
    assert_eq!(find("DELETE /api/sessions")["outcome"], "ok: ended");
    assert_eq!(http(addr, "GET", "/api/events", "", "").await.status, 401);
    let all = http(addr, "GET", "/api/events", &bearer("sup-1"), "")
        .await
        .json();
    assert!(all["events"].as_array().unwrap().iter().any(|e| {
        e["action"] == "POST /api/sessions"
            && e["outcome"]
                .as_str()
                .unwrap()
                .starts_with("refused: machine")
    }));

    // Sign-in sets a cookie that authorises; a wrong token does not.
    let wrong = http(addr, "POST", "/api/sign-in", "", r#"{"token": "nope"}"#).await;
    assert_eq!(wrong.status, 401);
    let signed = http(addr, "POST", "/api/sign-in", "", r#"{"token": "sup-1"}"#).await;
    assert_eq!(signed.status, 200);
    assert_eq!(signed.json()["role"], "supervisor");
    let cookie_line = signed
        .headers
        .lines()
        .find(|l| l.to_ascii_lowercase().starts_with("set-cookie:"))
        .unwrap()
        .to_owned();
    assert!(cookie_line.contains("HttpOnly") && cookie_line.contains("SameSite=Strict"));
    let cookie = cookie_line[11..]
        .split(';')
        .next()
        .unwrap()
        .trim()
        .to_owned();
    let with_cookie = http(
        addr,
        "GET",
        "/api/events",
        &format!("Cookie: {cookie}\r\n"),
        "",
    )
    .await;
    assert_eq!(with_cookie.status, 200);

    // A scenario run keeps its scores under the trainee.
    let run = http(
        addr,
        "POST",
        "/api/scenarios/line-up/run",
        &trainer,
        r#"{"trainee": "tina"}"#,
    )
    .await;
    assert_eq!(run.status, 200, "{}", String::from_utf8_lossy(&run.body));
    let metrics = run.json()["metrics"].as_object().unwrap().len();
    let scores = http(
        addr,
        "GET",
        "/api/trainees/tina/scores",
        &bearer("sup-1"),
        "",
    )
    .await
    .json();
    let scores = scores["scores"].as_array().unwrap();
    assert_eq!(scores.len(), metrics);
    assert!(
        scores
            .iter()
            .all(|s| s["scenario"] == "line-up" && s["passed"] == true)
    );
    assert_eq!(
        http(addr, "POST", "/api/scenarios/nope/run", &trainer, "")
            .await
            .status,
        404
    );

    // The twin's model.
    let model = http(
        addr,
        "GET",
        "/api/machines/feller-buncher-cat325/model.glb",
        "",
        "",
    )
    .await;
    assert_eq!(model.status, 200);
    assert!(
        model
            .headers
            .to_ascii_lowercase()
            .contains("content-type: model/gltf-binary")
    );
    assert!(gltf::Gltf::from_slice(&model.body).is_ok());
    assert_eq!(
        http(addr, "GET", "/api/machines/bulldozer/model.glb", "", "")
            .await
            .status,
        404
    );

    // A snapshot of a live session (a PNG of the requested size), or 503 without a graphics
    // adapter (never in CI: the snapshot tests need one there).
    let snapshot = http(
        addr,
        "GET",
        "/api/sessions/s1/snapshot.png?w=320&h=180&camera=side",
        "",
        "",
    )
    .await;
    if snapshot.status == 503 && std::env::var_os("CI").is_none() {
        eprintln!(
            "no graphics adapter: {}",
            String::from_utf8_lossy(&snapshot.body)
        );
    } else {
        assert_eq!(
            snapshot.status,
            200,
            "{}",
            String::from_utf8_lossy(&snapshot.body)
        );
        assert!(
            snapshot
                .headers
                .to_ascii_lowercase()
                .contains("content-type: image/png")
        );
        let b = &snapshot.body;
        assert_eq!(&b[1..4], b"PNG");
        let (w, h) = (
            u32::from_be_bytes(b[16..20].try_into().unwrap()),
            u32::from_be_bytes(b[20..24].try_into().unwrap()),
        );
        assert_eq!((w, h), (320, 180));
    }
    for bad in ["?camera=fisheye", "?w=huge", "?w=4&h=4"] {
        let refused = http(
            addr,
            "GET",
            &format!("/api/sessions/s1/snapshot.png{bad}"),
            "",
            "",
        )
        .await;
        assert!(
            refused.status == 400 || refused.status == 503,
            "{bad}: {}",
            refused.status
        );
    }
    // Issue 18 item 5: a snapshot larger than 1920×1080 is refused with the numbers before
    // anything is rendered (8 concurrent 4096² requests once took 1.5 GB and jittered the
    // loop by 22 ms); renders run one at a time.
    for huge in [
        "?w=4096&h=4096",
        "?w=1921&h=1080",
        "?w=1920&h=1081",
        "?w=0&h=10",
    ] {
        let refused = http(
            addr,
            "GET",
            &format!("/api/sessions/s1/snapshot.png{huge}"),
            "",
            "",
        )
        .await;
        assert_eq!(refused.status, 400, "{huge}");
        let message = refused.json()["error"]["message"]
            .as_str()
            .unwrap()
            .to_owned();
        assert!(
            message.contains("1920") && message.contains("1080"),
            "{message}"
        );
    }
    assert_eq!(
        http(addr, "GET", "/api/sessions/s99/snapshot.png", "", "")
            .await
            .status,
        404
    );

    // Shutdown closes every recording; the catalog file outlives the server.
    server.shutdown().await;
    let catalog = Catalog::open(&dir.join("hydrotwin.sqlite")).unwrap();
    assert_eq!(
        catalog.schema_version().unwrap(),
        2,
        "both migrations applied (the attempts are the second)"
    );
    let kept = catalog.recordings().unwrap();
    assert_eq!(
        kept.len(),
        3,
        "s1, s2 and s3 were recorded (the replay is not)"
    );
    assert!(
        kept.iter()
            .all(|r| r.ended_ms.is_some() && r.messages.unwrap_or(0) > 0)
    );
    for r in &kept {
        assert!(!hydrotwin::record::read(&r.path).unwrap().truncated);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A trainer starts a session that compensates with an identified set from the server's
/// `<data_dir>/identified` by its file name; no other path on the server is read, a set of
/// another machine is refused.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_loads_an_identified_set_from_the_data_directory() {
    use control_core::dynamics::DescribedDynamics;
    use control_core::machine::Arm;
    let dir = std::env::temp_dir().join(format!("hydrotwin-identified-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let config = ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        tokens: vec![TokenEntry {
            token: "trainer-1".into(),
            role: Role::Trainer,
            name: "tom".into(),
        }],
        data_dir: Some(dir.clone()),
        ..ServeConfig::default()
    };
    let server = start(config).await.unwrap();
    let (addr, trainer) = (server.addr, bearer("trainer-1"));
    // A set as `identify --out` writes it: the machine file's parameters, 5 % heavier.
    let machine = hydrotwin::machines::load("excavator-cat215").unwrap();
    let Arm::Excavator(arm) = machine.arm else {
        panic!("excavator")
    };
    let values: Vec<f64> = DescribedDynamics::<4>::new(&machine, *arm.chain())
        .unwrap()
        .parameters()
        .iter()
        .map(|v| 1.05 * v)
        .collect();
    let set = |machine: &str| {
        json!({"format": "hydrotwin-identified-set/1", "machine": machine, "model": "dynamic",
               "names": vec!["p"; values.len()], "values": values, "std": vec![1.0; values.len()]})
        .to_string()
    };
    std::fs::write(dir.join("identified/cat215.json"), set("excavator-cat215")).unwrap();
    std::fs::write(
        dir.join("identified/other.json"),
        set("feller-buncher-cat325"),
    )
    .unwrap();
    let created = http(
        addr,
        "POST",
        "/api/sessions",
        &trainer,
        r#"{"load_model": "cat215.json"}"#,
    )
    .await;
    assert_eq!(
        created.status,
        201,
        "{}",
        String::from_utf8_lossy(&created.body)
    );
    let model = created.json()["load_model"].as_str().unwrap().to_owned();
    assert!(
        model.starts_with("dynamic (") && model.contains("cat215.json"),
        "{model}"
    );
    for (name, why) in [
        ("../cat215.json", "file name"),
        ("/etc/cat215.json", "file name"),
        ("missing.json", "missing.json"),
        ("other.json", "identified on feller-buncher-cat325"),
    ] {
        let body = json!({"load_model": name}).to_string();
        let refused = http(addr, "POST", "/api/sessions", &trainer, &body).await;
        let text = String::from_utf8_lossy(&refused.body).into_owned();
        assert!(
            refused.status >= 400 && text.contains(why),
            "{name}: {} {text}",
            refused.status
        );
    }
    server.shutdown().await;
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 18 item 9: sixteen parallel creates against `max_sessions = 4` (one boot session)
/// start exactly three more, the rest refused naming the limit (before, parallel creates
/// ran 22 sessions with 16 allowed).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn parallel_creates_do_not_pass_max_sessions() {
    let server = start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        max_sessions: 4,
        ..ServeConfig::default()
    })
    .await
    .unwrap();
    let spec: hydrotwin::serve::spec::SessionSpec = serde_json::from_value(json!({})).unwrap();
    let outcomes: Vec<Result<String, String>> = std::thread::scope(|scope| {
        let threads: Vec<_> = (0..16)
            .map(|_| {
                scope.spawn(|| {
                    server
                        .state
                        .start_session(&spec)
                        .map(|s| s.id().to_owned())
                        .map_err(|e| e.to_string())
                })
            })
            .collect();
        threads.into_iter().map(|t| t.join().unwrap()).collect()
    });
    let started = outcomes.iter().filter(|o| o.is_ok()).count();
    assert_eq!(started, 3, "{outcomes:?}");
    assert!(
        outcomes
            .iter()
            .filter_map(|o| o.as_ref().err())
            .all(|e| e.contains("max_sessions")),
        "{outcomes:?}"
    );
    let listed = http(server.addr, "GET", "/api/sessions", "", "")
        .await
        .json();
    assert_eq!(
        listed["sessions"].as_array().map(Vec::len),
        Some(4),
        "{listed}"
    );
    server.shutdown().await;
}

/// A raw HTTP/1.1 GET with the given `Host` and `Origin`; the status code.
async fn status_with(addr: SocketAddr, path: &str, host: &str, origin: Option<&str>) -> u16 {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut stream = tokio::net::TcpStream::connect(addr).await.unwrap();
    let origin = origin
        .map(|o| format!("Origin: {o}\r\n"))
        .unwrap_or_default();
    let request =
        format!("GET {path} HTTP/1.1\r\nHost: {host}\r\n{origin}Connection: close\r\n\r\n");
    stream.write_all(request.as_bytes()).await.unwrap();
    let mut response = Vec::new();
    timeout(Duration::from_secs(10), stream.read_to_end(&mut response))
        .await
        .unwrap()
        .unwrap();
    String::from_utf8_lossy(&response[9..12]).parse().unwrap()
}

/// Issue 18 item 7: a page on another name that resolves to the server (DNS rebinding: its
/// `Host` and `Origin` agree) is refused on the API, the WebSocket and the console's files
/// (before, it was served); a name in `allowed_hosts` and an origin in `allowed_origins` (a
/// browser-hosted Foxglove, allowed knowingly) are let in; IP addresses and localhost are.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rebound_host_is_refused_and_allowed_names_and_origins_are_not() {
    let server = start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        allowed_hosts: vec!["twin.quarry.local".into()],
        allowed_origins: vec!["https://app.foxglove.dev".into()],
        ..ServeConfig::default()
    })
    .await
    .unwrap();
    let addr = server.addr;
    let port = addr.port();
    let evil = format!("evil.example:{port}");
    let evil_origin = format!("http://{evil}");
    for path in ["/api/sessions", "/ws", "/"] {
        assert_eq!(
            status_with(addr, path, &evil, Some(&evil_origin)).await,
            403,
            "{path}"
        );
        assert_eq!(status_with(addr, path, &evil, None).await, 403, "{path}");
    }
    for host in [
        format!("127.0.0.1:{port}"),
        format!("localhost:{port}"),
        format!("twin.quarry.local:{port}"),
    ] {
        assert_eq!(
            status_with(addr, "/api/sessions", &host, None).await,
            200,
            "{host}"
        );
    }
    let own = format!("127.0.0.1:{port}");
    assert_eq!(
        status_with(
            addr,
            "/api/sessions",
            &own,
            Some("https://app.foxglove.dev")
        )
        .await,
        200
    );
    assert_eq!(
        status_with(
            addr,
            "/api/sessions",
            &own,
            Some("https://elsewhere.example")
        )
        .await,
        403
    );
    server.shutdown().await;
}

/// Issue 24 item 1: `/healthz` answers; `/readyz` says ready while the catalog, the
/// recordings directory, the loops and the site are well, and 503 with the failing check in
/// words when the recordings directory is gone or the site's bus is not there.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn healthz_answers_and_readyz_names_what_is_not_ready() {
    let dir = std::env::temp_dir().join(format!("hydrotwin-readyz-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let server = start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        data_dir: Some(dir.clone()),
        ..ServeConfig::default()
    })
    .await
    .unwrap();
    let addr = server.addr;
    let health = http(addr, "GET", "/healthz", "", "").await;
    assert_eq!(health.status, 200);
    assert_eq!(health.json()["status"], "ok");
    assert_eq!(health.json()["sessions"], 1);
    // Ready once the session's loop has ticked (a probe asks again until then).
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let body = loop {
        let ready = http(addr, "GET", "/readyz", "", "").await;
        if ready.status == 200 {
            break ready.json();
        }
        assert_eq!(ready.status, 503);
        assert!(
            std::time::Instant::now() < deadline,
            "not ready: {}",
            String::from_utf8_lossy(&ready.body)
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    assert_eq!(body["ready"], true);
    for check in ["catalog", "recordings", "sessions", "site"] {
        assert_eq!(body["checks"][check]["ok"], true, "{check}: {body}");
    }
    assert_eq!(
        body["checks"]["sessions"]["detail"],
        "1 live session loops ticking"
    );
    // The probe leaves nothing behind: no file, no row.
    let recordings = dir.join("recordings");
    assert!(std::fs::read_dir(&recordings).unwrap().all(|e| {
        !e.unwrap()
            .file_name()
            .to_string_lossy()
            .starts_with(".readyz")
    }));
    // The recordings directory gone: not ready, and why.
    let moved = dir.join("recordings-moved");
    std::fs::rename(&recordings, &moved).unwrap();
    let ready = http(addr, "GET", "/readyz", "", "").await;
    assert_eq!(ready.status, 503);
    let body = ready.json();
    assert_eq!(body["ready"], false);
    assert_eq!(body["checks"]["recordings"]["ok"], false);
    assert!(
        body["checks"]["recordings"]["error"]
            .as_str()
            .unwrap()
            .contains("recordings"),
        "{body}"
    );
    assert_eq!(body["checks"]["catalog"]["ok"], true);
    std::fs::rename(&moved, &recordings).unwrap();
    assert_eq!(http(addr, "GET", "/readyz", "", "").await.status, 200);
    server.shutdown().await;
    // The catalog's probe row was rolled back: the file holds no trace of it.
    let file = std::fs::read(dir.join("hydrotwin.sqlite")).unwrap();
    let wal = std::fs::read(dir.join("hydrotwin.sqlite-wal")).unwrap_or_default();
    let probe = b"readyz probe";
    assert!(
        !file
            .windows(probe.len())
            .chain(wal.windows(probe.len()))
            .any(|w| w == probe),
        "the probe row was kept"
    );

    // A site whose bus is not there: the server runs, not ready.
    let alone = start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        site: Some(hydrotwin::serve::site::SiteConfig::new(
            "nats://127.0.0.1:1",
            "test",
            "alone",
        )),
        ..ServeConfig::default()
    })
    .await
    .unwrap();
    assert_eq!(
        http(alone.addr, "GET", "/healthz", "", "").await.status,
        200
    );
    let ready = http(alone.addr, "GET", "/readyz", "", "").await;
    assert_eq!(ready.status, 503);
    let body = ready.json();
    assert_eq!(body["checks"]["site"]["ok"], false, "{body}");
    assert_eq!(
        body["checks"]["recordings"]["detail"],
        "no data directory: sessions are not recorded"
    );
    alone.shutdown().await;
    let _ = std::fs::remove_dir_all(&dir);
}

/// One scrape of `/metrics`, read back by an independent parser of the Prometheus text
/// format: its samples.
async fn scrape(addr: SocketAddr) -> Vec<prometheus_parse::Sample> {
    let answer = http(addr, "GET", "/metrics", "", "").await;
    assert_eq!(answer.status, 200);
    assert!(
        answer
            .headers
            .to_ascii_lowercase()
            .contains("content-type: text/plain; version=0.0.4"),
        "{}",
        answer.headers
    );
    let text = String::from_utf8(answer.body).unwrap();
    let lines = text.lines().map(|l| Ok(l.to_owned()));
    prometheus_parse::Scrape::parse(lines).unwrap().samples
}

/// The value of the sample `name` whose labels include `labels`.
fn sample(samples: &[prometheus_parse::Sample], name: &str, labels: &[(&str, &str)]) -> f64 {
    let found = samples
        .iter()
        .find(|s| s.metric == name && labels.iter().all(|(k, v)| s.labels.get(k) == Some(*v)))
        .unwrap_or_else(|| panic!("no {name} {labels:?}"));
    match &found.value {
        prometheus_parse::Value::Counter(v)
        | prometheus_parse::Value::Gauge(v)
        | prometheus_parse::Value::Untyped(v) => *v,
        other => panic!("{name}: {other:?}"),
    }
}

/// Issue 24 item 2: `/metrics` in the Prometheus text format — the loop's period-error
/// histogram, its ticks and overruns, the recording's messages and bytes, the clients by
/// role, sessions, connections and refusals by kind — agrees with the session's own status.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_are_prometheus_text_that_agrees_with_the_session() {
    let dir = std::env::temp_dir().join(format!("hydrotwin-metrics-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let server = start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        data_dir: Some(dir.clone()),
        tokens: vec![TokenEntry {
            token: "t-1".into(),
            role: Role::Trainer,
            name: "tom".into(),
        }],
        anonymous_watch: Some(true),
        ..ServeConfig::default()
    })
    .await
    .unwrap();
    let addr = server.addr;
    let _watcher = connect(addr, "s1").await;
    let _trainer = connect_as(addr, "s1", Some("t-1")).await;
    // Two refusals: a token that is none, and a body that is no session.
    let bad_token = http(addr, "GET", "/api/sessions", &bearer("nope"), "").await;
    assert_eq!(bad_token.status, 401);
    let bad_body = http(
        addr,
        "POST",
        "/api/sessions",
        &bearer("t-1"),
        "{\"machine\": 3}",
    )
    .await;
    assert_eq!(bad_body.status, 400);
    tokio::time::sleep(Duration::from_secs(2)).await;

    let samples = scrape(addr).await;
    let s1 = [("session", "s1")];
    assert_eq!(sample(&samples, "hydrotwin_sessions", &[]), 1.0);
    assert_eq!(
        sample(
            &samples,
            "hydrotwin_session_info",
            &[("session", "s1"), ("backend", "sim")]
        ),
        1.0
    );
    assert_eq!(
        sample(
            &samples,
            "hydrotwin_clients",
            &[("session", "s1"), ("role", "anonymous")]
        ),
        1.0
    );
    assert_eq!(
        sample(
            &samples,
            "hydrotwin_clients",
            &[("session", "s1"), ("role", "trainer")]
        ),
        1.0
    );
    assert_eq!(
        sample(
            &samples,
            "hydrotwin_clients",
            &[("session", "s1"), ("role", "operator")]
        ),
        0.0
    );
    let refused = |kind| {
        sample(
            &samples,
            "hydrotwin_requests_refused_total",
            &[("kind", kind)],
        )
    };
    assert!(refused("unauthorized") >= 1.0);
    assert!(refused("invalid_input") >= 1.0);
    assert!(sample(&samples, "hydrotwin_connections", &[("state", "held")]) >= 3.0);

    // The histogram: cumulative buckets up to +Inf, which is the count, which is the ticks.
    let histogram = samples
        .iter()
        .find(|s| s.metric == "hydrotwin_loop_period_error_seconds")
        .expect("the period-error histogram");
    let prometheus_parse::Value::Histogram(buckets) = &histogram.value else {
        panic!("{histogram:?}");
    };
    assert_eq!(buckets.len(), 11, "{buckets:?}");
    assert!(
        buckets
            .windows(2)
            .all(|w| w[0].count <= w[1].count && w[0].less_than < w[1].less_than)
    );
    assert_eq!(buckets[0].less_than, 1e-5);
    let count = buckets.last().unwrap().count;
    assert!(buckets.last().unwrap().less_than.is_infinite());
    let ticks = sample(&samples, "hydrotwin_loop_ticks_total", &s1);
    assert_eq!(count, ticks);
    assert!(ticks > 1000.0, "2 s at 1 kHz: {ticks}");
    assert!(sample(&samples, "hydrotwin_loop_overruns_total", &s1) <= ticks);
    // As the session's status says it (its latest tick, the periods refreshed every 100).
    let status = http(addr, "GET", "/api/sessions/s1", "", "").await.json();
    let tick = status["status"]["tick"]
        .as_f64()
        .unwrap_or_else(|| panic!("{status}"));
    assert!(
        tick >= ticks && tick <= ticks + 1000.0,
        "tick {tick}, {ticks} periods"
    );
    assert!(sample(&samples, "hydrotwin_recording_messages_total", &s1) > 100.0);
    assert!(sample(&samples, "hydrotwin_recording_payload_bytes_total", &s1) > 10_000.0);
    assert_eq!(sample(&samples, "hydrotwin_recording_failed", &s1), 0.0);
    assert_eq!(
        sample(&samples, "hydrotwin_snapshots_dropped_total", &s1),
        0.0
    );

    // The clients are counted while they are connected.
    drop(_watcher);
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    loop {
        let samples = scrape(addr).await;
        if sample(
            &samples,
            "hydrotwin_clients",
            &[("session", "s1"), ("role", "anonymous")],
        ) == 0.0
        {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "the watcher is still counted"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    server.shutdown().await;
    let _ = std::fs::remove_dir_all(&dir);
}

/// The routes the routers in `files` (under `server/serve/src/`) declare, read from their
/// sources: `(path, method)`.
fn declared_routes(files: &[&str]) -> Vec<(String, String)> {
    let dir = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/serve/src"));
    let mut routes = Vec::new();
    for file in files {
        let text = std::fs::read_to_string(dir.join(file)).unwrap();
        for (at, _) in text.match_indices(".route(\"") {
            let rest = &text[at + 8..];
            let path = &rest[..rest.find('"').unwrap()];
            // The route's arguments, to its closing parenthesis.
            let (mut depth, mut end) = (1, 0);
            for (i, c) in rest.char_indices() {
                depth += match c {
                    '(' => 1,
                    ')' => -1,
                    _ => 0,
                };
                if depth == 0 {
                    end = i;
                    break;
                }
            }
            let handlers = &rest[path.len()..end];
            for method in ["get", "post", "delete", "put", "patch"] {
                let called = format!("{method}(");
                if handlers
                    .match_indices(&called)
                    .any(|(i, _)| i == 0 || !handlers.as_bytes()[i - 1].is_ascii_alphanumeric())
                {
                    routes.push((path.to_owned(), method.to_owned()));
                }
            }
        }
    }
    routes.sort();
    routes
}

/// Every route of `routes` is in `spec` with a tag, its answer and — where a guard may refuse
/// it — 401 and 403; every error it lists is the one `ErrorBody`; and `spec` describes
/// nothing that is not routed.
fn all_routes_described(spec: &Value, routes: &[(String, String)]) {
    // Open to anyone: these have no refusals to list.
    let open = ["/healthz", "/readyz", "/api/openapi.json", "/api/sign-out"];
    for (path, method) in routes {
        let operation = &spec["paths"][path][method];
        assert!(
            operation.is_object(),
            "{method} {path} is not in the description"
        );
        assert!(operation["tags"][0].is_string(), "{method} {path}: a tag");
        let responses = operation["responses"].as_object().unwrap();
        assert!(
            responses.keys().any(|s| s.starts_with('2') || s == "101"),
            "{method} {path}: its answer"
        );
        if open.contains(&path.as_str()) {
            continue;
        }
        for status in ["401", "403"] {
            let schema = &responses
                .get(status)
                .unwrap_or_else(|| panic!("{method} {path}: no {status}"))["content"]["application/json"]
                ["schema"];
            assert_eq!(
                schema["$ref"], "#/components/schemas/ErrorBody",
                "{method} {path} {status}"
            );
        }
        for (status, r) in responses.iter().filter(|(s, _)| s.starts_with(['4', '5'])) {
            if path == "/readyz" {
                continue;
            }
            assert_eq!(
                r["content"]["application/json"]["schema"]["$ref"],
                "#/components/schemas/ErrorBody",
                "{method} {path} {status}: the one error shape"
            );
        }
    }
    // Nothing described that is not served.
    for (path, operations) in spec["paths"].as_object().unwrap() {
        for method in operations.as_object().unwrap().keys() {
            assert!(
                routes.iter().any(|(p, m)| p == path && m == method),
                "{method} {path} is described but not routed"
            );
        }
    }
}

/// Issue 24 item 3: `/api/openapi.json` is OpenAPI 3.1 generated from the handlers: every
/// route the routers declare is in it with its method, nothing else is, every guarded route
/// lists its refusals in the one error shape, and real errors have exactly that shape.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_openapi_description_has_every_route_and_its_errors() {
    use hydrotwin::serve::api::openapi::ErrorBody;
    let server = start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        ..ServeConfig::default()
    })
    .await
    .unwrap();
    let addr = server.addr;
    let answer = http(addr, "GET", "/api/openapi.json", "", "").await;
    assert_eq!(answer.status, 200);
    let spec = answer.json();
    assert!(
        spec["openapi"].as_str().unwrap().starts_with("3.1"),
        "{}",
        spec["openapi"]
    );
    let error_schema = &spec["components"]["schemas"]["ErrorBody"];
    assert_eq!(error_schema["required"], json!(["error"]), "{error_schema}");
    let detail = &spec["components"]["schemas"]["ErrorDetail"];
    assert_eq!(detail["required"], json!(["kind", "message"]), "{detail}");

    let api: Vec<String> = std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/serve/src/api"))
        .unwrap()
        .map(|e| format!("api/{}", e.unwrap().file_name().to_string_lossy()))
        .collect();
    let routes = declared_routes(&api.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(routes.len() >= 26, "{routes:?}");
    all_routes_described(&spec, &routes);

    // Real refusals have exactly the described shape.
    for (method, path, headers, body, status) in [
        ("GET", "/api/sessions/s9", "", "", 404),
        (
            "GET",
            "/api/sessions",
            "Authorization: Bearer nope\r\n",
            "",
            401,
        ),
        ("POST", "/api/sessions", "", "{}", 401),
        ("GET", "/api/recordings/x", "", "", 400),
        ("GET", "/api/events?limit=0", "", "", 401),
    ] {
        let answer = http(addr, method, path, headers, body).await;
        assert_eq!(answer.status, status, "{method} {path}");
        let error: ErrorBody =
            serde_json::from_slice(&answer.body).unwrap_or_else(|e| panic!("{method} {path}: {e}"));
        assert!(!error.error.kind.is_empty() && !error.error.message.is_empty());
        let described = &spec["paths"][path
            .split('?')
            .next()
            .unwrap()
            .replace("s9", "{id}")
            .replace("/x", "/{id}")][method.to_ascii_lowercase()]["responses"][status.to_string()];
        assert!(
            described.is_object(),
            "{method} {path} {status} is described"
        );
    }
    server.shutdown().await;

    // The hub's description: its own routes and those it shares with a server.
    let hub: Value = serde_json::from_str(
        &<hydrotwin::serve::hub::routes::HubApiDoc as utoipa::OpenApi>::openapi()
            .to_json()
            .unwrap(),
    )
    .unwrap();
    assert!(hub["openapi"].as_str().unwrap().starts_with("3.1"));
    let routes = declared_routes(&[
        "hub/routes.rs",
        "api/account.rs",
        "api/machines.rs",
        "api/alarms.rs",
    ]);
    assert!(routes.len() >= 20, "{routes:?}");
    all_routes_described(&hub, &routes);
}
