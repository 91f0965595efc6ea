//! Every live session is recorded: `hydrotwin serve` killed with SIGKILL leaves a file that
//! `hydrotwin mcap recover` rebuilds with every message but the last second's, in order and
//! without gaps; stopped with SIGTERM it closes the file cleanly (summary and index).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use hydrotwin::record::{Topic, read};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

mod common;

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hydrotwin-serve-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Starts the server and waits for it to say it is serving.
fn serve(data_dir: &Path) -> Child {
    let mut command = Command::new(env!("CARGO_BIN_EXE_hydrotwin"));
    command
        .args(["serve", "--bind", "127.0.0.1:0", "--data-dir"])
        .arg(data_dir);
    common::serving(command).0
}

fn recording(data_dir: &Path) -> PathBuf {
    let mut files: Vec<PathBuf> = std::fs::read_dir(data_dir.join("recordings"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    files.remove(0)
}

fn joint_times(path: &Path) -> Vec<u64> {
    read(path)
        .unwrap()
        .topic(Topic::Joints)
        .map(|m| m.log_time_ns)
        .collect()
}

#[test]
fn a_killed_server_leaves_a_recording_that_recovers_to_the_last_second() {
    let dir = temp_dir("kill");
    let mut child = serve(&dir);
    let running = Duration::from_millis(3000);
    std::thread::sleep(running);
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let cut = recording(&dir);
    let raw = read(&cut).unwrap();
    assert!(raw.truncated, "a killed writer leaves no footer");
    let out = dir.join("recovered.mcap");
    let status = Command::new(env!("CARGO_BIN_EXE_hydrotwin"))
        .args(["mcap", "recover"])
        .arg(&cut)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(status.status.success(), "{status:?}");
    let printed: Value = serde_json::from_slice(&status.stdout).unwrap();
    assert_eq!(printed["truncated"], true);
    let recovered = read(&out).unwrap();
    assert!(!recovered.truncated);
    assert_eq!(printed["messages"], recovered.messages.len() as u64);
    // At 100 Hz from session time 0, everything but (at most) the last second: the session
    // started before the server said it was serving, so it ran at least 3 s.
    let times = joint_times(&out);
    assert_eq!(times.first(), Some(&0));
    let last = *times.last().unwrap();
    assert!(
        last >= 2_000_000_000,
        "recovered up to {last} ns of at least 3 s"
    );
    // One message in every 10 ms period, in order (where the loop was late and skipped
    // tick numbers, the next tick stands in): none lost.
    let period = |t: u64| t / 10_000_000;
    assert!(
        times.windows(2).all(|w| period(w[1]) == period(w[0]) + 1),
        "one message per 10 ms period, none lost"
    );
    for topic in [Topic::Pressures, Topic::ControlCommand] {
        assert!(
            recovered.topic(topic).count() + 1 >= times.len(),
            "{}",
            topic.name()
        );
    }
    // `/control/mode` when it changes, as a scenario run records it: from the first tick,
    // and here (a session nobody drives) never again.
    let modes: Vec<u64> = recovered
        .topic(Topic::ControlMode)
        .map(|m| m.log_time_ns)
        .collect();
    assert_eq!(modes, [0], "{modes:?}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_terminated_server_closes_its_recording() {
    let dir = temp_dir("term");
    let mut child = serve(&dir);
    std::thread::sleep(Duration::from_millis(1000));
    let pid = child.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .unwrap()
            .success()
    );
    let exit = child.wait().unwrap();
    assert!(exit.success(), "{exit:?}");
    let file = recording(&dir);
    let r = read(&file).unwrap();
    assert!(!r.truncated, "a clean stop writes the footer");
    assert!(joint_times(&file).len() >= 50);
    // The summary and index are there: the file opens as an indexed MCAP.
    let bytes = std::fs::read(&file).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap();
    assert!(summary.is_some_and(|s| !s.chunk_indexes.is_empty()));
    std::fs::remove_dir_all(&dir).ok();
}

/// Issue 18 item 8: a recording that fails is raised, and the session goes on safely. Its
/// file on a full disk (`/dev/full`, every write ENOSPC) cannot start: the header and the
/// schemas already pass the write buffer, and the error names the disk's "No space left"; a
/// recordings directory gone makes the next recording fail to start. (A writer that fails
/// later, in mid-recording, takes the same path through `Recorder::failure`; no test makes
/// a disk fill up after the start.) Either way the session
/// keeps ticking, its status says `recording: failed` with why, and the event log has
/// `recording_failed` (before, a full disk stopped the recording silently and a read-only
/// directory refused the session).
#[test]
fn a_failed_recording_is_raised_and_the_session_goes_on() {
    let dir = temp_dir("full-disk");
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
        let full = dir
            .join("recordings")
            .join(format!("{}-s1.mcap", server.state.server_id));
        std::os::unix::fs::symlink("/dev/full", &full).unwrap();
        let spec: hydrotwin::serve::spec::SessionSpec =
            serde_json::from_value(serde_json::json!({})).unwrap();
        let status_of = |session: &hydrotwin::serve::session::LiveSession| -> Value {
            session.describe()["status"].clone()
        };
        let first = server.state.start_session(&spec).unwrap();
        let deadline = Instant::now() + Duration::from_secs(10);
        let failed = loop {
            tokio::time::sleep(Duration::from_millis(100)).await;
            let status = status_of(&first);
            if status["recording"]["state"] == "failed" {
                break status;
            }
            assert!(Instant::now() < deadline, "never failed: {status}");
        };
        let error = failed["recording"]["error"].as_str().unwrap();
        assert!(
            error.contains("s1.mcap") && error.contains("I/O error"),
            "{error}"
        );
        let tick = failed["tick"].as_u64().unwrap();
        tokio::time::sleep(Duration::from_millis(300)).await;
        let later = status_of(&first);
        assert!(
            later["tick"].as_u64().unwrap() > tick + 100,
            "the loop goes on: {later}"
        );
        assert_eq!(later["faulted"], false, "{later}");
        assert_eq!(later["safety"], "disabled", "{later}");

        // The directory gone: the next session starts, not recording.
        std::fs::remove_dir_all(dir.join("recordings")).unwrap();
        let second = server.state.start_session(&spec).unwrap();
        tokio::time::sleep(Duration::from_millis(300)).await;
        let status = status_of(&second);
        assert_eq!(status["recording"]["state"], "failed", "{status}");
        assert!(second.describe()["recording"].is_null());

        let events: Vec<_> = server
            .state
            .catalog
            .events(&server.state.server_id, None, 100)
            .unwrap()
            .into_iter()
            .filter(|e| e.action == "recording_failed")
            .collect();
        assert_eq!(events.len(), 2, "{events:?}");
        server.shutdown().await;
    });
    let _ = std::fs::remove_dir_all(&dir);
}

/// Whether Python's `mcap` reader and `jsonschema` validator are here (the independent
/// readers; `scripts/test` installs them). Under CI their absence fails the test.
fn python_readers() -> bool {
    common::python_with("mcap, jsonschema")
}

/// Issue 19 item 1: every message a live session streams, every message of its recording
/// and of a scenario run's recording validates against the JSON Schema advertised or
/// recorded for its topic (generated from the topic's struct), checked by Python's `mcap`
/// reader and `jsonschema` validator; each topic's schema has one name on the wire and in
/// recordings.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_message_streamed_and_recorded_matches_its_schema() {
    use hydrotwin::serve::ServeConfig;
    use hydrotwin::serve::spec::SessionSpec;
    use serde_json::json;
    if !python_readers() {
        eprintln!("skipped: python3 with mcap and jsonschema is not here");
        return;
    }
    let dir = temp_dir("schemas");
    let server = hydrotwin::serve::start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        data_dir: Some(dir.clone()),
        sessions: vec![SessionSpec::sim(
            Some("feller-buncher-cat325"),
            Some("tree-cutting"),
        )],
        ..ServeConfig::default()
    })
    .await
    .unwrap();
    let connected_unix_ns = hydrotwin::record::unix_now_ns();
    let (channels, messages, stamps) =
        everything_streamed(server.addr, Duration::from_millis(1500)).await;
    server.shutdown().await;
    let live = dir.join("live.json");
    std::fs::write(
        &live,
        json!({"channels": channels, "messages": messages}).to_string(),
    )
    .unwrap();
    let scenario = dir.join("tree-cutting.mcap");
    let ran = Command::new(env!("CARGO_BIN_EXE_hydrotwin"))
        .args([
            "sim",
            "run",
            "--scenario",
            "tree-cutting",
            "--seed",
            "3",
            "--out",
        ])
        .arg(&scenario)
        .output()
        .unwrap();
    assert!(
        ran.status.success(),
        "{}",
        String::from_utf8_lossy(&ran.stderr)
    );
    let official = foxglove_schemas(&dir);
    let checked = Command::new("python3")
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/validate_topics.py"
        ))
        .arg("--foxglove")
        .arg(&official)
        .arg("--live")
        .arg(&live)
        .arg(recording(&dir))
        .arg(&scenario)
        .output()
        .unwrap();
    let report: Value = serde_json::from_slice(&checked.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&checked.stderr)));
    assert!(checked.status.success(), "{report}");
    assert_eq!(report["errors"], json!([]), "{report}");
    let sources = report["checked"].as_object().unwrap();
    assert_eq!(sources.len(), 3, "{report}");
    // Every streamed topic was checked in each source (the scenario writes /control/mode
    // once, at its start, and /events only when something happens).
    for (source, topics) in sources {
        let topics = topics.as_object().unwrap();
        assert!(topics.len() >= 11, "{source}: {topics:?}");
        assert!(
            topics["/machine/joints"].as_u64() > Some(20),
            "{source}: {topics:?}"
        );
    }
    // One schema name per topic, the same everywhere.
    let mut names = std::collections::BTreeMap::new();
    for (source, seen) in report["schema_names"].as_object().unwrap() {
        for (topic, name) in seen.as_object().unwrap() {
            let first = names.entry(topic.clone()).or_insert_with(|| name.clone());
            assert_eq!(first, name, "{source}: {topic}");
            // Ours, or Foxglove's for a topic in its well-known shape.
            let name = name.as_str().unwrap();
            assert!(
                name.starts_with("hydrotwin.")
                    || (topic == "/tf" && name == "foxglove.FrameTransforms")
                    || (topic == "/scene" && name == "foxglove.SceneUpdate")
                    || (topic == "/events" && name == "foxglove.Log"),
                "{topic}: {name}"
            );
        }
    }
    // The run's events (its grab, the cut, the bunching) are `foxglove.Log`s by Foxglove's
    // own schema too.
    let logs = format!("{} foxglove.Log", scenario.display());
    assert!(
        report["foxglove_checked"][&logs].as_u64() >= Some(3),
        "{logs}: {}",
        report["foxglove_checked"]
    );
    assert_what_the_3d_panel_needs(
        &report,
        (&channels, &messages),
        &official,
        (&recording(&dir), &scenario),
    );
    let finished_unix_ns = hydrotwin::record::unix_now_ns();
    assert_stamped_and_described(
        &report,
        &stamps,
        (connected_unix_ns, finished_unix_ns),
        (&recording(&dir), &scenario),
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 20 item 3: the live stream's messages (`stamps`) are stamped in Unix time, within
/// `during`; the recordings (`live`, a session's, and `run`, a scenario's) describe
/// themselves — library, metadata, attachments — and count their log times from their start.
fn assert_stamped_and_described(
    report: &Value,
    stamps: &[u64],
    during: (u64, u64),
    recordings: (&Path, &Path),
) {
    let (connected_unix_ns, finished_unix_ns) = during;
    let (live, run) = recordings;
    assert!(!stamps.is_empty());
    for t in stamps {
        assert!(
            (connected_unix_ns - 5_000_000_000..=finished_unix_ns).contains(t),
            "a live message stamped {t}, not between {connected_unix_ns} − 5 s and {finished_unix_ns}"
        );
    }
    for (path, recorded) in report["recordings"].as_object().unwrap() {
        let library = recorded["library"].as_str().unwrap();
        assert!(
            library.starts_with("hydrotwin "),
            "{path}: library {library:?}"
        );
        let meta = &recorded["metadata"]["hydrotwin"];
        for key in [
            "machine",
            "software",
            "start_unix_ns",
            "control_mode",
            "reflection",
            "load_model",
            "seed",
        ] {
            assert!(
                meta[key].is_string(),
                "{path}: metadata has no {key}: {meta}"
            );
        }
        let start: u64 = meta["start_unix_ns"].as_str().unwrap().parse().unwrap();
        assert!(start > 1_700_000_000_000_000_000, "{path}: start {start}");
        let [first, last] = [0, 1].map(|i| recorded["log_time"][i].as_u64().unwrap());
        // Since its start; a scenario's in simulated time, faster than the clock.
        assert!(
            first >= start && first <= last && last - start < 3_600_000_000_000,
            "{path}: {recorded}"
        );
        assert_eq!(recorded["publish_equals_log"], true, "{path}");
        let attached: Vec<&str> = recorded["attachments"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| a["name"].as_str().unwrap())
            .collect();
        assert_eq!(
            attached,
            ["machine.toml", "robot.urdf", "model.glb"],
            "{path}"
        );
    }
    let live_meta = &report["recordings"][live.display().to_string()]["metadata"]["hydrotwin"];
    assert_eq!(live_meta["machine"], "feller-buncher-cat325", "{live_meta}");
    assert_eq!(live_meta["scenario"], "tree-cutting", "{live_meta}");
    assert_eq!(live_meta["session"], "s1", "{live_meta}");
    let run_meta = &report["recordings"][run.display().to_string()]["metadata"]["hydrotwin"];
    assert_eq!(run_meta["scenario"], "tree-cutting", "{run_meta}");
    assert_eq!(run_meta["seed"], "3", "{run_meta}");
}

/// Everything a client that subscribes to every channel receives for `watched`: the
/// advertised channels, each message's channel and payload, and each message's timestamp.
async fn everything_streamed(
    addr: std::net::SocketAddr,
    watched: Duration,
) -> (Value, Vec<Value>, Vec<u64>) {
    use futures_util::{SinkExt, StreamExt};
    use serde_json::json;
    use tokio_tungstenite::tungstenite::Message;
    let mut socket = common::open(addr, "").await;
    let mut channels = Value::Null;
    let mut messages = Vec::new();
    let mut stamps = Vec::new();
    let until = tokio::time::Instant::now() + watched;
    while tokio::time::Instant::now() < until {
        let Ok(Some(Ok(m))) = tokio::time::timeout(Duration::from_millis(200), socket.next()).await
        else {
            continue;
        };
        match m {
            Message::Text(t) => {
                let v: Value = serde_json::from_str(t.as_str()).unwrap();
                if v["op"] == "advertise" {
                    channels = v["channels"].clone();
                    let all: Vec<Value> = channels
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|c| json!({"id": c["id"], "channelId": c["id"]}))
                        .collect();
                    socket
                        .send(Message::Text(
                            json!({"op": "subscribe", "subscriptions": all})
                                .to_string()
                                .into(),
                        ))
                        .await
                        .unwrap();
                }
            }
            Message::Binary(b) if b.len() > 13 && b[0] == 1 => {
                let channel = u32::from_le_bytes(b[1..5].try_into().unwrap());
                stamps.push(u64::from_le_bytes(b[5..13].try_into().unwrap()));
                let payload: Value = serde_json::from_slice(&b[13..]).unwrap();
                messages.push(json!({"channel": channel, "payload": payload}));
            }
            _ => {}
        }
    }
    socket.close(None).await.ok();
    (channels, messages, stamps)
}

/// Foxglove's published JSON Schemas of the well-known topics hydrotwin sends, from the
/// `@foxglove/schemas` package (web/node_modules), written to a file under `dir`.
fn foxglove_schemas(dir: &Path) -> PathBuf {
    let package = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../web/node_modules/@foxglove/schemas/dist/jsonschema/index.js"
    );
    let out = dir.join("foxglove-schemas.json");
    let dumped = Command::new("node")
        .arg("-e")
        .arg(
            "const s = require(process.argv[1]); \
             process.stdout.write(JSON.stringify({'foxglove.FrameTransforms': s.FrameTransforms, \
             'foxglove.Log': s.Log, 'foxglove.SceneUpdate': s.SceneUpdate}));",
        )
        .arg(package)
        .output()
        .expect("node (the console's npm modules need it) runs");
    assert!(
        dumped.status.success(),
        "@foxglove/schemas (web/package.json, npm ci): {}",
        String::from_utf8_lossy(&dumped.stderr)
    );
    std::fs::write(&out, &dumped.stdout).unwrap();
    out
}

/// Issue 20's Done-when: the live stream (`live`: its channels and messages) and both
/// recordings (`recordings`: a session's and a scenario run's) have what Foxglove's 3D panel
/// needs: `/tf` one tree rooted at the ground, Foxglove's own schemas, the scene's entities.
fn assert_what_the_3d_panel_needs(
    report: &Value,
    live: (&Value, &[Value]),
    official: &Path,
    recordings: (&Path, &Path),
) {
    let (channels, messages) = live;
    assert_one_tree(channels, messages);
    assert_every_advertised_field_sent(channels, messages);
    assert_foxglove_s_own_schemas(channels, official);
    let scenario = recordings.1.display().to_string();
    for source in [
        "live".to_owned(),
        recordings.0.display().to_string(),
        scenario.clone(),
    ] {
        // `/tf` in Foxglove's own shape.
        let key = format!("{source} foxglove.FrameTransforms");
        assert!(
            report["foxglove_checked"][&key].as_u64() > Some(20),
            "{key}: {}",
            report["foxglove_checked"]
        );
        assert_scene(report, &source, source == scenario);
    }
}

/// Issue 20 item 4: every field a live simulated session's channels advertise (each
/// top-level property of its schema) is sent in some message.
fn assert_every_advertised_field_sent(channels: &Value, messages: &[Value]) {
    for channel in channels.as_array().unwrap() {
        let schema: Value = serde_json::from_str(channel["schema"].as_str().unwrap()).unwrap();
        let on_it: Vec<&Value> = messages
            .iter()
            .filter(|m| m["channel"] == channel["id"])
            .map(|m| &m["payload"])
            .collect();
        if channel["topic"] == "/events" && on_it.is_empty() {
            continue; // nothing happened
        }
        assert!(!on_it.is_empty(), "nothing on {}", channel["topic"]);
        for field in schema["properties"].as_object().unwrap().keys() {
            assert!(
                on_it.iter().any(|p| p.get(field).is_some()),
                "{}: {field} is advertised, never sent",
                channel["topic"]
            );
        }
    }
}

/// Issue 20 item 2: the topics in Foxglove's well-known shapes carry its schemas exactly as
/// `@foxglove/schemas` publishes them (`official`, dumped from the package), on the wire and
/// as the topics say.
fn assert_foxglove_s_own_schemas(channels: &Value, official: &Path) {
    let official: Value = serde_json::from_slice(&std::fs::read(official).unwrap()).unwrap();
    let mut seen = 0;
    for topic in Topic::ALL {
        let Some((name, _)) = topic.foxglove() else {
            continue;
        };
        let theirs = &official[format!("foxglove.{name}")];
        assert!(theirs.is_object(), "@foxglove/schemas has no {name}");
        assert_eq!(&topic.schema(), theirs, "{topic:?}: not Foxglove's {name}");
        let advertised = channels
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["topic"] == topic.name())
            .unwrap_or_else(|| panic!("{} is not advertised", topic.name()));
        let schema: Value = serde_json::from_str(advertised["schema"].as_str().unwrap()).unwrap();
        assert_eq!(&schema, theirs, "{} advertised", topic.name());
        seen += 1;
    }
    assert_eq!(seen, 3, "/tf, /scene and /events");
}

/// Issue 20 item 2 and its Done-when: `source`'s `/scene` (validate_topics.py's summary) has
/// everything Foxglove's 3D panel needs to show the feller-buncher in the tree-cutting world:
/// every URDF link with a visual as a GLB model frame-locked to that link, each a frame of
/// `/tf`; the world's ground and its tree; the linkage's cylinders; the target's ghost; and
/// (`pushed`: a run that grabs and cuts) the contact force's arrow with its label.
fn assert_scene(report: &Value, source: &str, pushed: bool) {
    use serde_json::json;
    let scene = &report["scenes"][source];
    let frames: Vec<&str> = report["tf_frames"][source]
        .as_array()
        .unwrap_or_else(|| panic!("{source}: no /tf"))
        .iter()
        .filter_map(Value::as_str)
        .collect();
    let machine = hydrotwin::machines::load("feller-buncher-cat325").unwrap();
    let model = hydrotwin::scene::Model::build(&machine);
    let links: Vec<String> = hydrotwin::scene::urdf::urdf(&machine, &model, "")
        .link_meshes()
        .map(|(link, _)| link.to_owned())
        .collect();
    assert!(links.len() >= 6, "{links:?}");
    for link in &links {
        let entity = &scene[format!("link/{link}")];
        assert_eq!(
            entity["frame_ids"],
            json!([link]),
            "{source} {link}: {scene}"
        );
        assert_eq!(entity["models"], 1, "{source} {link}");
        assert_eq!(entity["glb"], true, "{source} {link}");
        assert!(
            frames.contains(&link.as_str()),
            "{source}: {link} not on /tf {frames:?}"
        );
    }
    let count = |id: &str, kind: &str| scene[id][kind].as_u64().unwrap_or(0);
    assert_eq!(scene["world"]["frame_ids"], json!(["ground"]), "{source}");
    assert_eq!(count("world", "cubes"), 1, "{source}: the ground");
    assert!(
        count("world", "cylinders") >= 2,
        "{source}: a tree's trunk and crown"
    );
    for (id, kind) in [("linkage", "cylinders"), ("target", "spheres")] {
        assert_eq!(
            scene[id]["frame_ids"],
            json!(["undercarriage"]),
            "{source} {id}"
        );
        assert!(count(id, kind) >= 1, "{source}: {id} {kind}: {scene}");
        assert!(
            count(id, "updates") > 20,
            "{source}: {id} moves with every frame"
        );
    }
    if pushed {
        assert_eq!(count("force", "arrows"), 1, "{source}: {scene}");
        assert_eq!(count("force", "texts"), 1, "{source}");
    }
}

/// The live `/tf` messages' frames form one tree: every child has one parent, and every
/// frame reaches `ground`, the root.
fn assert_one_tree(channels: &Value, messages: &[Value]) {
    let tf = channels
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["topic"] == "/tf")
        .expect("/tf is advertised");
    assert_eq!(tf["schemaName"], "foxglove.FrameTransforms");
    let mut seen = 0;
    for m in messages.iter().filter(|m| m["channel"] == tf["id"]) {
        let mut parent_of = std::collections::BTreeMap::new();
        for t in m["payload"]["transforms"].as_array().unwrap() {
            let (parent, child) = (
                t["parent_frame_id"].as_str().unwrap(),
                t["child_frame_id"].as_str().unwrap(),
            );
            assert!(
                parent_of.insert(child, parent).is_none(),
                "{child} has two parents"
            );
        }
        assert!(!parent_of.contains_key("ground"), "the ground is the root");
        for child in parent_of.keys() {
            let mut at = *child;
            for _ in 0..=parent_of.len() {
                match parent_of.get(at) {
                    Some(parent) => at = parent,
                    None => break,
                }
            }
            assert_eq!(at, "ground", "{child} does not reach the ground");
        }
        assert!(parent_of.contains_key("tool"), "{parent_of:?}");
        seen += 1;
    }
    assert!(seen > 20, "{seen} /tf messages");
}

/// Issue 20 item 5: Foxglove's own WebSocket client (`@foxglove/ws-protocol`, driven by
/// `foxglove_client.js` under Node) subscribes to every channel a live session advertises,
/// and every message it receives validates against the schema its channel was advertised
/// with, and a well-known topic's against Foxglove's published schema too.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn foxglove_s_own_client_receives_every_channel_valid() {
    use hydrotwin::serve::ServeConfig;
    if !python_readers() {
        eprintln!("skipped: python3 with mcap and jsonschema is not here");
        return;
    }
    let dir = temp_dir("official-client");
    let server = hydrotwin::serve::start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        ..ServeConfig::default()
    })
    .await
    .unwrap();
    let modules = concat!(env!("CARGO_MANIFEST_DIR"), "/../web/node_modules");
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/foxglove_client.js");
    let url = format!("ws://{}/ws", server.addr);
    let watched = tokio::task::spawn_blocking(move || {
        Command::new("node")
            .args([script, modules, &url, "1.5"])
            .output()
            .expect("node (the console's npm modules need it) runs")
    })
    .await
    .unwrap();
    server.shutdown().await;
    let report: Value = serde_json::from_slice(&watched.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&watched.stderr)));
    assert!(watched.status.success(), "{report}");
    assert_eq!(
        report["serverInfo"]["supportedEncodings"],
        serde_json::json!(["json"])
    );
    let live = dir.join("official.json");
    std::fs::write(&live, report.to_string()).unwrap();
    let checked = Command::new("python3")
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/validate_topics.py"
        ))
        .arg("--foxglove")
        .arg(foxglove_schemas(&dir))
        .arg("--live")
        .arg(&live)
        .output()
        .unwrap();
    let validated: Value = serde_json::from_slice(&checked.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&checked.stderr)));
    assert!(checked.status.success(), "{validated}");
    assert_eq!(validated["errors"], serde_json::json!([]), "{validated}");
    let topics = validated["checked"]["live"].as_object().unwrap();
    // Every streamed topic but those a flat-soil excavator nobody drives has nothing on
    // (its events).
    assert!(topics.len() >= 11, "{topics:?}");
    assert!(topics["/machine/joints"].as_u64() > Some(20), "{topics:?}");
    assert!(
        validated["foxglove_checked"]["live foxglove.FrameTransforms"].as_u64() > Some(20),
        "{validated}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
