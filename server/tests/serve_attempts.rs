//! A trainee's attempt at a scenario, driven live (issue 23 item 1): a trainer starts a
//! `line-up` session for a trainee; an operator takes the lease, enables and pushes the
//! handle up over a real WebSocket; the session says how the attempt stands while it runs;
//! at the scenario's end it is scored by the scenario's own metrics and kept in the catalog
//! with its recording and incidents, its metrics among the trainee's scores; and its input
//! log replayed through the same loop gives the same score.

#![allow(
    clippy::too_many_lines,
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report; the test reads as one story, end to end"
)]

use futures_util::SinkExt;
use hydrotwin::serve::auth::{Role, TokenEntry};
use hydrotwin::serve::{ServeConfig, start};
use serde_json::{Value, json};
use std::net::SocketAddr;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

mod common;
use common::{service_call, service_response};

/// A `/joystick/input` message on client channel 1: the handle pushed `z` up (m), the
/// deadman held.
fn up_input(z: f64) -> Message {
    let mut frame = vec![1u8];
    frame.extend_from_slice(&1u32.to_le_bytes());
    frame.extend_from_slice(
        json!({"pose": [0.0, 0.0, z, 0.0, 0.0, 0.0], "deadman": true})
            .to_string()
            .as_bytes(),
    );
    Message::Binary(frame.into())
}

async fn get(addr: SocketAddr, path: &str) -> common::Answer {
    common::http(addr, "GET", path, "Authorization: Bearer trainer-1\r\n", "").await
}

/// What the trainer does to session `session`'s attempt: `{"action": …}`.
async fn instruct(addr: SocketAddr, session: &str, body: &str) -> common::Answer {
    common::http(
        addr,
        "POST",
        &format!("/api/sessions/{session}/attempt"),
        "Authorization: Bearer trainer-1\r\n",
        body,
    )
    .await
}

/// An operator's connection to `session` with the lease taken, input advertised and the
/// machine enabled.
async fn drive(
    addr: SocketAddr,
    session: &str,
) -> (common::Socket, std::collections::BTreeMap<String, u32>) {
    let (mut operator, services) =
        common::open_services_at(addr, &format!("?token=op-1&session={session}")).await;
    operator
        .send(service_call(
            services["/session/lease_acquire"],
            1,
            &json!({}),
        ))
        .await
        .unwrap();
    assert_eq!(service_response(&mut operator, 1).await["ok"], true);
    operator
        .send(Message::Text(
            json!({"op": "advertise", "channels": [{"id": 1, "topic": "/joystick/input", "encoding": "json", "schemaName": "hydrotwin.JoystickInput"}]})
                .to_string()
                .into(),
        ))
        .await
        .unwrap();
    // Held at the centre, then enabled: the attempt begins with the first driven tick.
    push(&mut operator, 0.0, 100).await;
    enable(&mut operator, &services, 2).await;
    (operator, services)
}

async fn enable(
    operator: &mut common::Socket,
    services: &std::collections::BTreeMap<String, u32>,
    call: u32,
) {
    operator
        .send(service_call(services["/session/enable"], call, &json!({})))
        .await
        .unwrap();
    assert_eq!(service_response(operator, call).await["ok"], true);
}

/// Pushes the handle up (`z` m) for `ms`, input every 20 ms.
async fn push(operator: &mut common::Socket, z: f64, ms: u64) {
    for _ in 0..ms / 20 {
        operator.send(up_input(z)).await.unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// The session's attempt once scored (within 20 s).
async fn scored_attempt(addr: SocketAddr, session: &str) -> Value {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        assert!(
            Instant::now() < deadline,
            "{session}'s attempt was not scored"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
        let progress = attempt_of(addr, session).await;
        if progress["stage"] == "scored" {
            return progress;
        }
    }
}

async fn attempt_of(addr: SocketAddr, session: &str) -> Value {
    let answer = get(addr, &format!("/api/sessions/{session}")).await;
    assert_eq!(
        answer.status,
        200,
        "{}",
        String::from_utf8_lossy(&answer.body)
    );
    answer.json()["attempt"].clone()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_trainee_s_live_attempt_is_scored_kept_and_scored_again_the_same_from_its_inputs() {
    let dir = std::env::temp_dir().join(format!("hydrotwin-attempts-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let token = |t: &str, role, name: &str| TokenEntry {
        token: t.into(),
        role,
        name: name.into(),
    };
    let server = start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        tokens: vec![
            token("trainer-1", Role::Trainer, "tom"),
            token("op-1", Role::Operator, "olga"),
        ],
        data_dir: Some(dir.clone()),
        ..ServeConfig::default()
    })
    .await
    .unwrap();
    let addr = server.addr;

    // A session on flat soil is no attempt at anything.
    let plain = common::http(
        addr,
        "POST",
        "/api/sessions",
        "Authorization: Bearer trainer-1\r\n",
        "{}",
    )
    .await;
    assert_eq!(
        plain.status,
        201,
        "{}",
        String::from_utf8_lossy(&plain.body)
    );
    let plain = plain.json()["id"].as_str().unwrap().to_owned();
    assert!(attempt_of(addr, &plain).await.is_null());

    // A curriculum for the trainee: line-up first (passed at half its metrics), then
    // line-down, locked until then.
    let put = |path: &'static str, body: &'static str| async move {
        common::http(
            addr,
            "PUT",
            path,
            "Authorization: Bearer trainer-1\r\n",
            body,
        )
        .await
    };
    let bad = put(
        "/api/curricula/lines",
        r#"{"title": "Lines", "steps": [{"scenario": "line-sideways"}]}"#,
    )
    .await;
    assert_eq!(bad.status, 400, "{}", String::from_utf8_lossy(&bad.body));
    let kept = put("/api/curricula/lines", r#"{"title": "Straight lines", "steps": [{"scenario": "line-up", "pass_score": 0.5}, {"scenario": "line-down"}]}"#).await;
    assert_eq!(kept.status, 200, "{}", String::from_utf8_lossy(&kept.body));
    assert_eq!(
        put(
            "/api/trainees/tina/curriculum",
            r#"{"curriculum": "nothing"}"#
        )
        .await
        .status,
        404
    );
    let assigned = put(
        "/api/trainees/tina/curriculum",
        r#"{"curriculum": "lines"}"#,
    )
    .await
    .json();
    assert_eq!(assigned["progress"]["next"], "line-up", "{assigned}");
    let locked = common::http(
        addr,
        "POST",
        "/api/sessions",
        "Authorization: Bearer trainer-1\r\n",
        r#"{"scenario": "line-down", "trainee": "tina"}"#,
    )
    .await;
    assert_eq!(
        locked.status,
        409,
        "{}",
        String::from_utf8_lossy(&locked.body)
    );
    assert!(String::from_utf8_lossy(&locked.body).contains("pass line-up first"));
    let curricula = get(addr, "/api/curricula").await.json();
    assert_eq!(
        curricula["curricula"][0]["steps"][1]["pass_score"], 1.0,
        "{curricula}"
    );
    let created = common::http(
        addr,
        "POST",
        "/api/sessions",
        "Authorization: Bearer trainer-1\r\n",
        r#"{"scenario": "line-up", "trainee": "tina"}"#,
    )
    .await;
    assert_eq!(
        created.status,
        201,
        "{}",
        String::from_utf8_lossy(&created.body)
    );
    let session = created.json()["id"].as_str().unwrap().to_owned();
    let waiting = attempt_of(addr, &session).await;
    assert_eq!(waiting["stage"], "waiting", "{waiting}");
    assert_eq!(waiting["scenario"], "line-up");
    assert_eq!(waiting["duration_s"], 5.0);

    let (mut operator, _) = drive(addr, &session).await;

    // Up for 3 s, then the handle back at the centre until the scenario's time is up.
    let began = Instant::now();
    let mut running = Vec::new();
    let scored = loop {
        assert!(
            began.elapsed() < Duration::from_secs(30),
            "no score within 30 s: {:?}",
            running.last()
        );
        let z = if began.elapsed() < Duration::from_secs(3) {
            0.012
        } else {
            0.0
        };
        for _ in 0..10 {
            operator.send(up_input(z)).await.unwrap();
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        let progress = attempt_of(addr, &session).await;
        if progress["stage"] == "scored" {
            break progress;
        }
        running.push(progress);
    };
    // While it ran, the session said how far it was and how each metric stood.
    let during = running
        .iter()
        .find(|p| p["stage"] == "running" && p["elapsed_s"].as_f64().unwrap() > 1.0)
        .expect("a running attempt past its first second");
    assert!(during["elapsed_s"].as_f64().unwrap() < 5.0, "{during}");
    assert!(
        during["metrics"]["travel_m"]["value"].as_f64().is_some(),
        "{during}"
    );
    // Its clock: session time less attempt time (the attempt began at the enable).
    let offset = during["clock_offset_s"].as_f64().expect("running: a clock");
    assert!(offset > 0.0 && offset < 10.0, "{during}");
    assert_eq!(during["targets"], json!([]), "line-up tracks no profile");
    assert_eq!(scored["elapsed_s"], 5.0, "{scored}");
    let id = scored["attempt"].as_i64().expect("kept in the catalog");
    assert_eq!(scored["dropped_ticks"], 0, "{scored}");

    let kept = get(addr, &format!("/api/attempts/{id}")).await;
    assert_eq!(kept.status, 200, "{}", String::from_utf8_lossy(&kept.body));
    let kept = kept.json();
    assert_eq!(kept["trainee"], "tina");
    assert_eq!(kept["scenario"], "line-up");
    assert_eq!(kept["session"], session.as_str());
    assert_eq!(kept["completed"], true);
    assert!(kept["input_bytes"].as_i64().unwrap() > 1000, "{kept}");
    let recording =
        get(addr, &format!("/api/sessions/{session}")).await.json()["recording"].clone();
    assert!(recording.is_i64());
    assert_eq!(kept["recording"], recording);
    // Every metric of the scenario file, scored by its own bounds, as the session said.
    let scenario = hydrotwin::scenario::load("line-up").unwrap();
    let metrics = kept["metrics"].as_object().unwrap();
    assert_eq!(metrics.len(), scenario.file.metrics.len());
    for m in &scenario.file.metrics {
        let v = &metrics[&m.name];
        assert_eq!(v["min"], json!(m.min), "{}", m.name);
        assert_eq!(v["max"], json!(m.max), "{}", m.name);
    }
    assert_eq!(kept["metrics"], scored["metrics"]);
    // Driven up for 3 s: the tool travelled up the line.
    let travel = metrics["travel_m"]["value"].as_f64().unwrap();
    assert!(travel > 0.2, "travel {travel} m");
    let all_passed = metrics.values().all(|v| v["passed"] == true);
    assert_eq!(kept["passed"], all_passed);
    assert_eq!(kept["incidents"], json!([]), "{kept}");

    // The trainee's scores hold the attempt's metrics.
    let scores = get(addr, "/api/trainees/tina/scores").await.json();
    let names: Vec<&str> = scores["scores"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["scenario"] == "line-up")
        .map(|s| s["metric"].as_str().unwrap())
        .collect();
    assert_eq!(names.len(), scenario.file.metrics.len(), "{scores}");

    // The same inputs through the same loop: the same score, bit for bit.
    let again = get(addr, &format!("/api/attempts/{id}/rescore")).await;
    assert_eq!(
        again.status,
        200,
        "{}",
        String::from_utf8_lossy(&again.body)
    );
    let again = again.json();
    assert_eq!(again["same"], true, "{again}");
    assert_eq!(again["metrics"], kept["metrics"]);
    assert_eq!(again["completed"], true);

    // The attempt beside the scenario's reference run (its scripted operator), on one grid:
    // the attempt's metrics as kept, the reference's as `sim run` gives them.
    let compared = get(addr, &format!("/api/attempts/{id}/comparison")).await;
    assert_eq!(
        compared.status,
        200,
        "{}",
        String::from_utf8_lossy(&compared.body)
    );
    let compared = compared.json();
    assert_eq!(compared["scenario"], "line-up");
    let reference = hydrotwin::scenario::run(
        &scenario,
        &hydrotwin::scenario::RunOptions {
            seed: kept["setup"]["seed"].as_u64(),
            ..Default::default()
        },
    )
    .unwrap();
    let side_by_side = compared["metrics"].as_array().unwrap();
    assert_eq!(side_by_side.len(), reference.metrics.len());
    for (pair, m) in side_by_side.iter().zip(&reference.metrics) {
        assert_eq!(pair["name"], m.name.as_str());
        assert_eq!(pair["reference"]["value"], m.to_json()["value"], "{pair}");
        assert_eq!(pair["reference"]["passed"], m.passed, "{pair}");
        assert_eq!(
            pair["attempt"]["value"], metrics[&m.name]["value"],
            "{pair}"
        );
    }
    let c = &compared["comparison"];
    assert!(
        (c["attempt_s"].as_f64().unwrap() - 5.0).abs() < 2e-3,
        "{}",
        c["attempt_s"]
    );
    assert!((c["reference_s"].as_f64().unwrap() - 5.0).abs() < 2e-3);
    let plot = |signal: &str| -> &Value {
        c["plots"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["signal"] == signal)
            .unwrap_or_else(|| panic!("no plot of {signal}: {c}"))
    };
    let rise = |series: &Value| {
        let values: Vec<f64> = series
            .as_array()
            .unwrap()
            .iter()
            .filter_map(Value::as_f64)
            .collect();
        values.last().unwrap() - values.first().unwrap()
    };
    // The progress plot climbs as far as each run's travel metric says, the attempt's from
    // the trainee's driving, the reference's from the script's.
    let progress = plot("coordinate:z");
    assert!(
        (rise(&progress["attempt"]) - travel).abs() < 0.02,
        "{}",
        rise(&progress["attempt"])
    );
    let reference_travel = reference
        .metrics
        .iter()
        .find(|m| m.name == "travel_m")
        .unwrap()
        .value;
    assert!((rise(&progress["reference"]) - reference_travel).abs() < 0.02);
    assert!(
        (travel - reference_travel).abs() > 0.05,
        "the trainee drove otherwise than the script"
    );
    let distance = plot("tool");
    assert_eq!(distance["limit"], 0.04);
    let farthest = |series: &Value| {
        series
            .as_array()
            .unwrap()
            .iter()
            .filter_map(Value::as_f64)
            .fold(0.0, f64::max)
    };
    let deviation = metrics["deviation_from_line_m"]["value"].as_f64().unwrap();
    assert!(farthest(&distance["attempt"]) <= deviation + 1e-12);
    assert!(farthest(&distance["attempt"]) > 0.5 * deviation);
    assert!(
        plot("stiffness:x")["attempt"]
            .as_array()
            .unwrap()
            .iter()
            .any(Value::is_f64)
    );
    assert!(c["path"]["attempt"].as_array().unwrap().len() > 200);
    assert!(c["path"]["attempt_line"].is_array() && c["path"]["reference_line"].is_array());
    assert_eq!(
        get(addr, "/api/attempts/987654/comparison").await.status,
        404
    );

    // Not a replay of a kept score: other inputs through the same loop score otherwise.
    let setup = hydrotwin::serve::attempt::AttemptSetup::from_description(&kept["setup"]).unwrap();
    let inputs = server.state.catalog.attempt_inputs(id).unwrap().unwrap();
    let mut log = hydrotwin::serve::attempt::InputLog::decode(&inputs).unwrap();
    for c in &mut log.commands {
        if let hydrotwin::session::live::SessionCommand::Joystick { pose, .. } = &mut c.command {
            pose[2] *= 0.1;
        }
    }
    let halved = hydrotwin::serve::attempt::rescore(&setup, &log).unwrap();
    let halved_travel = halved
        .metrics
        .iter()
        .find(|m| m.name == "travel_m")
        .unwrap()
        .value;
    assert!(
        halved_travel < 0.8 * travel,
        "a tenth of the push: travel {halved_travel} m against {travel} m"
    );

    // A second attempt with incidents: the trainer injects a sensor fault, the operator
    // hits the e-stop; both are kept with the attempt, at their times.
    let created = common::http(
        addr,
        "POST",
        "/api/sessions",
        "Authorization: Bearer trainer-1\r\n",
        r#"{"scenario": "line-up", "trainee": "tina"}"#,
    )
    .await;
    assert_eq!(created.status, 201);
    let second = created.json()["id"].as_str().unwrap().to_owned();
    let (mut trainer, trainer_services) =
        common::open_services_at(addr, &format!("?token=trainer-1&session={second}")).await;
    let (mut operator, services) = drive(addr, &second).await;
    for _ in 0..50 {
        operator.send(up_input(0.012)).await.unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    trainer
        .send(service_call(
            trainer_services["/session/inject_fault"],
            3,
            &json!({"channel": "pressure:1:head", "kind": "stuck", "duration_s": 0.5}),
        ))
        .await
        .unwrap();
    assert_eq!(service_response(&mut trainer, 3).await["ok"], true);
    for _ in 0..25 {
        operator.send(up_input(0.012)).await.unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    operator
        .send(service_call(services["/session/estop"], 4, &json!({})))
        .await
        .unwrap();
    assert_eq!(service_response(&mut operator, 4).await["ok"], true);
    let deadline = Instant::now() + Duration::from_secs(20);
    let scored = loop {
        assert!(
            Instant::now() < deadline,
            "the second attempt was not scored"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
        let progress = attempt_of(addr, &second).await;
        if progress["stage"] == "scored" {
            break progress;
        }
    };
    let incidents = scored["incidents"].as_array().unwrap();
    let at = |kind: &str| {
        incidents
            .iter()
            .find(|i| i["kind"] == kind)
            .unwrap_or_else(|| panic!("no {kind} in {incidents:?}"))["t_s"]
            .as_f64()
            .unwrap()
    };
    let (fault, estop) = (at("fault_injected"), at("e_stop"));
    assert!(0.5 < fault && fault < estop && estop < 5.0, "{incidents:?}");
    let second_id = scored["attempt"].as_i64().unwrap();
    let kept = get(addr, &format!("/api/attempts/{second_id}"))
        .await
        .json();
    assert_eq!(kept["incidents"], scored["incidents"]);
    assert_eq!(kept["completed"], true);
    let again = get(addr, &format!("/api/attempts/{second_id}/rescore"))
        .await
        .json();
    assert_eq!(again["same"], true, "{again}");

    // The trainee's record: both attempts, oldest first, and the scenario's summary.
    let record = get(addr, "/api/trainees/tina").await;
    assert_eq!(
        record.status,
        200,
        "{}",
        String::from_utf8_lossy(&record.body)
    );
    let record = record.json();
    let attempts = record["attempts"].as_array().unwrap();
    assert_eq!(attempts.len(), 2, "{record}");
    assert_eq!(attempts[0]["id"], id);
    assert_eq!(attempts[1]["id"], second_id);
    assert_eq!(attempts[1]["incidents"], scored["incidents"]);
    assert_eq!(attempts[0]["recording"], recording);
    let line_up = &record["scenarios"]["line-up"];
    assert_eq!(line_up["attempts"], 2);
    let scores: Vec<f64> = attempts
        .iter()
        .map(|a| a["score"].as_f64().unwrap())
        .collect();
    assert!(scores.iter().all(|s| (0.0..=1.0).contains(s)), "{scores:?}");
    let best = scores.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(line_up["best"]["score"], best);
    assert_eq!(line_up["latest"]["attempt"], second_id);
    assert_eq!(line_up["scores"].as_array().unwrap().len(), 2);
    assert!(line_up["trend"].is_string());
    assert_eq!(get(addr, "/api/trainees/nobody").await.status, 404);
    // Line-up passed at half its metrics or more: line-down is unlocked.
    let first_score = scores[0];
    let progress = &record["curriculum"]["progress"];
    assert_eq!(record["curriculum"]["name"], "lines");
    if first_score >= 0.5 {
        assert_eq!(progress["next"], "line-down", "{progress}");
        assert_eq!(progress["steps"][0]["state"], "passed");
        let unlocked = common::http(
            addr,
            "POST",
            "/api/sessions",
            "Authorization: Bearer trainer-1\r\n",
            r#"{"scenario": "line-down", "trainee": "tina"}"#,
        )
        .await;
        assert_eq!(
            unlocked.status,
            201,
            "{}",
            String::from_utf8_lossy(&unlocked.body)
        );
    } else {
        assert_eq!(progress["next"], "line-up", "{progress}");
    }
    let class = get(addr, "/api/class").await.json();
    let tina = class["trainees"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["trainee"] == "tina")
        .unwrap();
    assert_eq!(tina["curriculum"], "lines");
    assert_eq!(tina["next"], progress["next"]);
    assert_eq!(tina["attempts"], 2);
    assert_eq!(tina["stuck"], false);

    // The instructor's controls: a pause stops the attempt's clock (and halts the machine)
    // until resumed; a note is kept with its time; an end scores it as it stands.
    let created = common::http(
        addr,
        "POST",
        "/api/sessions",
        "Authorization: Bearer trainer-1\r\n",
        r#"{"scenario": "line-up", "trainee": "tina"}"#,
    )
    .await;
    let third = created.json()["id"].as_str().unwrap().to_owned();
    assert_eq!(
        instruct(addr, &plain, r#"{"action": "pause"}"#)
            .await
            .status,
        409
    );
    assert_eq!(
        instruct(addr, &third, r#"{"action": "jump"}"#).await.status,
        400
    );
    assert_eq!(
        instruct(addr, &third, r#"{"action": "note"}"#).await.status,
        400
    );
    let (mut operator, services) = drive(addr, &third).await;
    push(&mut operator, 0.012, 1000).await;
    assert_eq!(
        instruct(addr, &third, r#"{"action": "pause"}"#)
            .await
            .status,
        200
    );
    push(&mut operator, 0.0, 200).await;
    let paused = attempt_of(addr, &third).await;
    assert_eq!(paused["paused"], true, "{paused}");
    let at_pause = paused["elapsed_s"].as_f64().unwrap();
    push(&mut operator, 0.0, 1000).await;
    let still = attempt_of(addr, &third).await["elapsed_s"]
        .as_f64()
        .unwrap();
    assert_eq!(still, at_pause, "the clock stands while paused");
    let status = get(addr, &format!("/api/sessions/{third}")).await.json();
    assert_eq!(
        status["status"]["safety"], "disabled",
        "a pause halts the machine"
    );
    assert_eq!(
        instruct(
            addr,
            &third,
            r#"{"action": "note", "text": "watch the bucket angle"}"#
        )
        .await
        .status,
        200
    );
    assert_eq!(
        instruct(addr, &third, r#"{"action": "resume"}"#)
            .await
            .status,
        200
    );
    enable(&mut operator, &services, 3).await;
    push(&mut operator, 0.012, 1000).await;
    assert_eq!(
        instruct(addr, &third, r#"{"action": "end"}"#).await.status,
        200
    );
    let ended = scored_attempt(addr, &third).await;
    let elapsed = ended["elapsed_s"].as_f64().unwrap();
    assert!(elapsed > at_pause && elapsed < 5.0, "{ended}");
    let third_id = ended["attempt"].as_i64().unwrap();
    let kept = get(addr, &format!("/api/attempts/{third_id}")).await.json();
    assert_eq!(kept["completed"], false);
    assert_eq!(kept["passed"], false);
    assert_eq!(kept["ended"], "ended_by_instructor");
    let notes: Vec<&str> = kept["notes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n["text"].as_str().unwrap())
        .collect();
    assert_eq!(
        notes,
        ["pause", "watch the bucket angle", "resume", "end"],
        "{kept}"
    );
    assert!(
        kept["notes"]
            .as_array()
            .unwrap()
            .iter()
            .all(|n| n["by"] == "tom")
    );
    let noted = kept["notes"][1]["t_s"].as_f64().unwrap();
    assert!(
        (noted - at_pause).abs() < 0.05,
        "the note at {noted} s, the pause at {at_pause} s"
    );
    let again = get(addr, &format!("/api/attempts/{third_id}/rescore"))
        .await
        .json();
    assert_eq!(
        again["same"], true,
        "a pause and an end replay as given: {again}"
    );
    assert_eq!(again["elapsed_s"], kept["elapsed_s"]);
    // A note after the attempt.
    let added = common::http(
        addr,
        "POST",
        &format!("/api/attempts/{third_id}/notes"),
        "Authorization: Bearer trainer-1\r\n",
        r#"{"text": "good recovery after the pause"}"#,
    )
    .await;
    assert_eq!(
        added.status,
        200,
        "{}",
        String::from_utf8_lossy(&added.body)
    );
    let kept = get(addr, &format!("/api/attempts/{third_id}")).await.json();
    assert_eq!(kept["notes"].as_array().unwrap().len(), 5);
    assert_eq!(kept["notes"][4]["text"], "good recovery after the pause");
    assert!(kept["notes"][4]["t_s"].is_null());
    let refused = common::http(
        addr,
        "POST",
        "/api/attempts/999999/notes",
        "Authorization: Bearer trainer-1\r\n",
        r#"{"text": "x"}"#,
    )
    .await;
    assert_eq!(refused.status, 404);

    // A restart: the scenario from its start (the machine back, disabled), a new attempt
    // waiting; driven to its end, it is kept and replays the same through the whole session
    // (the restart in its log).
    assert_eq!(
        instruct(addr, &third, r#"{"action": "restart"}"#)
            .await
            .status,
        200
    );
    push(&mut operator, 0.0, 300).await;
    let again_waiting = attempt_of(addr, &third).await;
    assert_eq!(again_waiting["stage"], "waiting", "{again_waiting}");
    assert_eq!(again_waiting["notes"], json!([]));
    let status = get(addr, &format!("/api/sessions/{third}")).await.json();
    assert_eq!(
        status["status"]["safety"], "disabled",
        "a restarted machine waits to be enabled"
    );
    enable(&mut operator, &services, 4).await;
    push(&mut operator, 0.012, 2000).await;
    let fourth = loop {
        push(&mut operator, 0.0, 200).await;
        let p = attempt_of(addr, &third).await;
        if p["stage"] == "scored" {
            break p;
        }
        assert_eq!(p["stage"], "running", "{p}");
    };
    assert_eq!(fourth["elapsed_s"], 5.0, "{fourth}");
    let fourth_id = fourth["attempt"].as_i64().unwrap();
    assert!(fourth_id > third_id);
    let replayed = get(addr, &format!("/api/attempts/{fourth_id}/rescore"))
        .await
        .json();
    assert_eq!(
        replayed["same"], true,
        "an attempt after a restart replays the same: {replayed}"
    );
    let travel = fourth["metrics"]["travel_m"]["value"].as_f64().unwrap();
    assert!(travel > 0.2, "driven up again from the start: {travel} m");
    assert_eq!(fourth["incidents"], json!([]), "a restart is no incident");
    // From the scenario's start pose, as the reference run: the restart put the loop
    // there too (its set-points and target), so the disabled machine waited where it was.
    let compared = get(addr, &format!("/api/attempts/{fourth_id}/comparison"))
        .await
        .json();
    let progress = compared["comparison"]["plots"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["signal"] == "coordinate:z")
        .unwrap();
    let first = |series: &Value| {
        series
            .as_array()
            .unwrap()
            .iter()
            .find_map(Value::as_f64)
            .unwrap()
    };
    let (from, reference_from) = (first(&progress["attempt"]), first(&progress["reference"]));
    assert!(
        (from - reference_from).abs() < 0.005,
        "the attempt after the restart began at z {from} m, the reference at {reference_from} m"
    );

    assert_eq!(get(addr, "/api/attempts/999999").await.status, 404);
    let watcher = common::http(addr, "GET", &format!("/api/attempts/{id}"), "", "").await;
    assert_eq!(
        watcher.status,
        401,
        "{}",
        String::from_utf8_lossy(&watcher.body)
    );
    // The report: a PDF with a page per section — the history, then line-up's latest
    // attempt (line-down unlocked but never driven) — read back by pypdf; the same from
    // `hydrotwin report` on the catalog once the server is down.
    let report = get(addr, "/api/trainees/tina/report").await;
    assert_eq!(
        report.status,
        200,
        "{}",
        String::from_utf8_lossy(&report.body)
    );
    assert!(report.body.starts_with(b"%PDF-"));
    assert_eq!(get(addr, "/api/trainees/nobody/report").await.status, 404);

    // A scenario session's controller is the scenario's, as its scripted run has it: here
    // the static model of ground-force-direct (the default is dynamic), unless asked.
    // A force-tracking scenario shows its desired force: the profile its metric scores.
    let tracking = common::http(
        addr,
        "POST",
        "/api/sessions",
        "Authorization: Bearer trainer-1\r\n",
        r#"{"scenario": "rock-tracking-reflection"}"#,
    )
    .await;
    assert_eq!(tracking.status, 201);
    let rock = hydrotwin::scenario::load("rock-tracking-reflection").unwrap();
    let tracked = rock
        .file
        .metrics
        .iter()
        .find(|m| m.name == "force_error_rms_n")
        .unwrap();
    assert_eq!(
        tracking.json()["attempt"]["targets"],
        json!([{"metric": "force_error_rms_n", "signal": "true_force:z", "coordinate": "z", "profile": tracked.profile}])
    );
    for (body, model) in [
        (r#"{"scenario": "ground-force-direct"}"#, "static"),
        (
            r#"{"scenario": "ground-force-direct", "load_model": "dynamic"}"#,
            "dynamic",
        ),
    ] {
        let created = common::http(
            addr,
            "POST",
            "/api/sessions",
            "Authorization: Bearer trainer-1\r\n",
            body,
        )
        .await;
        assert_eq!(
            created.status,
            201,
            "{}",
            String::from_utf8_lossy(&created.body)
        );
        assert_eq!(created.json()["load_model"], model, "{body}");
    }
    server.shutdown().await;
    let served = dir.join("served.pdf");
    std::fs::write(&served, &report.body).unwrap();
    let written = dir.join("written.pdf");
    let data = dir.to_string_lossy().into_owned();
    let run = common::run(
        env!("CARGO_BIN_EXE_hydrotwin"),
        &[
            "report",
            "--trainee",
            "tina",
            "--out",
            written.to_str().unwrap(),
            "--data-dir",
            &data,
        ],
    );
    assert_eq!(run.code, 0, "{} {}", run.text, run.stderr);
    let missing = common::run(
        env!("CARGO_BIN_EXE_hydrotwin"),
        &[
            "report",
            "--trainee",
            "nobody",
            "--out",
            "/dev/null",
            "--data-dir",
            &data,
        ],
    );
    assert_eq!(missing.code, 1, "{}", missing.text);
    assert_eq!(missing.stdout["error"]["kind"], "not_found");
    if common::python_with("pypdf") {
        for pdf in [&served, &written] {
            // Each page: one image of the page's bitmap, drawn on (not blank).
            let script = format!(
                "import pypdf, sys\nr = pypdf.PdfReader({:?})\nout = []\nfor p in r.pages:\n    xs = p['/Resources']['/XObject']\n    (name, ref), = xs.items()\n    im = ref.get_object()\n    data = im.get_data()\n    inked = sum(1 for b in data[::97] if b < 128) / len(data[::97])\n    out.append((int(im['/Width']), int(im['/Height']), round(inked, 4)))\nprint(len(r.pages), r.metadata.title, out)",
                pdf.to_str().unwrap()
            );
            let read = std::process::Command::new("python3")
                .args(["-c", &script])
                .output()
                .unwrap();
            let text = String::from_utf8_lossy(&read.stdout);
            assert!(
                read.status.success(),
                "{text} {}",
                String::from_utf8_lossy(&read.stderr)
            );
            assert!(
                text.starts_with("2 hydrotwin: tina's training report [(1684, 1190, "),
                "{text}"
            );
            let inked: Vec<f64> = text
                .split("1190, ")
                .skip(1)
                .map(|s| s.split(')').next().unwrap().parse().unwrap())
                .collect();
            assert_eq!(inked.len(), 2);
            assert!(
                inked.iter().all(|k| *k > 0.002),
                "every page has its plots and text: {inked:?}"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
