//! The server on 127.0.0.1 with a real `tokio-tungstenite` client speaking
//! `foxglove.websocket.v1`: serverInfo, advertise (every streamed topic with its JSON schema)
//! and advertiseServices on connect; a subscription streams binary message data whose JSON
//! is the session's state; client publishing drives the joystick; services reach the safety
//! functions (enable, e-stop) and answer; bad input gets a status, not a dropped connection;
//! the subprotocol is required; unadvertise and unsubscribe take effect; `/api/sessions`
//! lists the session. Roles: a wrong token or
//! a foreign origin is refused; anonymous clients watch but may not e-stop or drive; a
//! supervisor e-stops; only the operator holding the lease drives, and a second operator is
//! refused the lease while it is held; a frozen holder's lease expires, a new holder finds
//! the session disabled, and a supervisor revokes a lease.

#![allow(
    clippy::too_many_lines,
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report; each test reads as one story, end to end"
)]

use futures_util::{SinkExt, StreamExt};
use hydrotwin::serve::auth::{Role, TokenEntry};
use hydrotwin::serve::{ServeConfig, start};
use serde_json::{Value, json};
use std::time::Duration;
use tokio::time::timeout;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

mod common;
use common::{
    Socket, call_service, connect, next_text, open_services as open, service_call,
    service_response, supervisor_sam,
};

/// A `/joystick/input` message on client channel 1: the handle at `pose`, deadman held.
fn joystick_input(pose: [f64; 6]) -> Message {
    let mut input = vec![1u8];
    input.extend_from_slice(&1u32.to_le_bytes());
    input.extend_from_slice(
        json!({"pose": pose, "deadman": true})
            .to_string()
            .as_bytes(),
    );
    Message::Binary(input.into())
}

/// The next binary message data on `subscription`, as JSON.
async fn next_data(socket: &mut Socket, subscription: u32) -> (u64, Value) {
    loop {
        let m = timeout(Duration::from_secs(5), socket.next())
            .await
            .expect("data within 5 s")
            .unwrap()
            .unwrap();
        if let Message::Binary(b) = m
            && b[0] == 1
            && u32::from_le_bytes(b[1..5].try_into().unwrap()) == subscription
        {
            let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
            return (t, serde_json::from_slice(&b[13..]).unwrap());
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_foxglove_client_watches_and_drives_the_simulated_excavator() {
    let token = |t: &str, role, name: &str| TokenEntry {
        token: t.into(),
        role,
        name: name.into(),
    };
    let config = ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        tokens: vec![
            token("op-1", Role::Operator, "olivia"),
            token("op-2", Role::Operator, "oscar"),
            token("sup", Role::Supervisor, "sam"),
        ],
        ..ServeConfig::default()
    };
    let server = start(config).await.unwrap();
    let addr = server.addr;

    let mut socket = connect(addr, Some("op-1")).await;
    let info = next_text(&mut socket).await;
    assert_eq!(info["op"], "serverInfo");
    assert!(
        info["capabilities"]
            .as_array()
            .unwrap()
            .contains(&json!("services"))
    );
    let advertise = next_text(&mut socket).await;
    assert_eq!(advertise["op"], "advertise");
    let channels = advertise["channels"].as_array().unwrap();
    let id_of = |topic: &str| -> u32 {
        let c = channels.iter().find(|c| c["topic"] == topic).unwrap();
        assert_eq!(c["encoding"], "json");
        assert_eq!(c["schemaEncoding"], "jsonschema");
        let schema: Value = serde_json::from_str(c["schema"].as_str().unwrap()).unwrap();
        assert_eq!(schema["type"], "object");
        c["id"].as_u64().unwrap() as u32
    };
    let joints = id_of("/machine/joints");
    let command = id_of("/control/command");
    let mode = id_of("/control/mode");
    let timing = id_of("/loop/timing");
    let services = next_text(&mut socket).await;
    assert_eq!(services["op"], "advertiseServices");
    let service_id = |name: &str| -> u32 {
        services["services"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["name"] == name)
            .unwrap()["id"]
            .as_u64()
            .unwrap() as u32
    };

    // A bad message gets an error status; the connection stays.
    socket
        .send(Message::Text("{\"op\":\"explode\"}".into()))
        .await
        .unwrap();
    let status = next_text(&mut socket).await;
    assert_eq!(
        (status["op"].as_str(), status["level"].as_u64()),
        (Some("status"), Some(2))
    );

    socket
        .send(Message::Text(
            json!({"op": "subscribe", "subscriptions": [
                {"id": 10, "channelId": joints}, {"id": 11, "channelId": command}, {"id": 12, "channelId": mode}, {"id": 13, "channelId": timing}
            ]})
            .to_string()
            .into(),
        ))
        .await
        .unwrap();
    let (t0, first) = next_data(&mut socket, 10).await;
    assert_eq!(first["measured_rad"].as_array().unwrap().len(), 4);
    let (t1, _) = next_data(&mut socket, 10).await;
    assert!(t1 > t0, "times advance: {t0} → {t1}");
    let (_, state) = next_data(&mut socket, 12).await;
    assert_eq!(state["safety"], "disabled");
    // The loop's timing is streamed: ticks advance, the period error is measured.
    let (_, loop_timing) = next_data(&mut socket, 13).await;
    assert!(loop_timing["tick"].as_u64().unwrap() > 0);
    for field in [
        "period_error_p50_us",
        "period_error_p99_us",
        "period_error_max_us",
        "overruns",
    ] {
        assert!(loop_timing[field].is_u64(), "{field}: {loop_timing}");
    }

    // Without the lease the operator may not enable; with it, it may.
    socket
        .send(service_call(service_id("/session/enable"), 1, &json!({})))
        .await
        .unwrap();
    let refused = service_response(&mut socket, 1).await;
    assert_eq!(refused["op"], "serviceCallFailure");
    assert!(refused["message"].as_str().unwrap().contains("lease"));
    socket
        .send(service_call(
            service_id("/session/lease_acquire"),
            20,
            &json!({}),
        ))
        .await
        .unwrap();
    assert_eq!(service_response(&mut socket, 20).await["ok"], true);
    // A second operator is refused the lease while it is held.
    let mut other = connect(addr, Some("op-2")).await;
    for _ in 0..3 {
        next_text(&mut other).await;
    }
    other
        .send(service_call(
            service_id("/session/lease_acquire"),
            1,
            &json!({}),
        ))
        .await
        .unwrap();
    let second = service_response(&mut other, 1).await;
    assert_eq!(second["op"], "serviceCallFailure");
    assert!(
        second["message"]
            .as_str()
            .unwrap()
            .contains("operator olivia holds this session's lease")
    );
    other.close(None).await.ok();
    socket
        .send(service_call(service_id("/session/enable"), 21, &json!({})))
        .await
        .unwrap();
    assert_eq!(service_response(&mut socket, 21).await["ok"], true);
    socket
        .send(Message::Text(
            json!({"op": "advertise", "channels": [{"id": 1, "topic": "/joystick/input", "encoding": "json", "schemaName": "hydrotwin.JoystickInput"}]})
                .to_string()
                .into(),
        ))
        .await
        .unwrap();
    let (_, before) = next_data(&mut socket, 11).await;
    let z0 = before["target"][2].as_f64().unwrap();
    let mut z1 = z0;
    for _ in 0..40 {
        socket
            .send(joystick_input([0.0, 0.0, 0.004, 0.0, 0.0, 0.0]))
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
        let (_, now) = next_data(&mut socket, 11).await;
        z1 = now["target"][2].as_f64().unwrap();
    }
    assert!(
        z1 > z0 + 0.05,
        "the published joystick raised the target: {z0} → {z1}"
    );

    // Curling the bucket to its limit: the machine's own entry in the event log says that its
    // cylinder came to the stop, and the session drives on; a watcher of `/events` is told.
    let events_channel = id_of("/events");
    let mut events_watcher = connect(addr, None).await;
    for _ in 0..3 {
        next_text(&mut events_watcher).await;
    }
    common::subscribe_channel(&mut events_watcher, events_channel).await;
    let mut logged = None;
    for k in 0..400 {
        socket
            .send(joystick_input([0.0, 0.0, 0.0, 0.0, 0.1, 0.0]))
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
        next_data(&mut socket, 11).await;
        if k % 10 == 9 {
            let events = common::http(
                addr,
                "GET",
                "/api/events?session=s1",
                "Authorization: Bearer sup\r\n",
                "",
            )
            .await
            .json();
            logged = events["events"]
                .as_array()
                .unwrap()
                .iter()
                .find(|e| e["action"] == "end_stop")
                .cloned();
            if logged.is_some() {
                break;
            }
        }
    }
    let logged = logged.expect("the stop in the event log within 8 s");
    let (_, streamed) = next_data(&mut events_watcher, 1).await;
    // A `foxglove.Log`: its name the kind, its message the detail.
    assert_eq!(streamed["name"], "end_stop", "{streamed}");
    assert_eq!(streamed["message"], logged["detail"], "{streamed}");
    assert_eq!(streamed["level"], 2, "{streamed}");
    assert_eq!(logged["role"], "machine");
    assert_eq!(logged["principal"], "excavator-cat215");
    assert!(
        logged["detail"]
            .as_str()
            .unwrap()
            .starts_with("bucket cylinder fully extended"),
        "{logged}"
    );
    let (_, state) = next_data(&mut socket, 12).await;
    assert_eq!(state["safety"], "running");

    // An anonymous watcher sees the data but may not e-stop or publish.
    let mut watcher = connect(addr, None).await;
    for _ in 0..3 {
        next_text(&mut watcher).await;
    }
    watcher
        .send(service_call(service_id("/session/estop"), 1, &json!({})))
        .await
        .unwrap();
    let denied = service_response(&mut watcher, 1).await;
    assert_eq!(denied["op"], "serviceCallFailure");
    watcher
        .send(Message::Text(
            json!({"op": "advertise", "channels": [{"id": 1, "topic": "/joystick/input", "encoding": "json", "schemaName": "x"}]})
                .to_string()
                .into(),
        ))
        .await
        .unwrap();
    assert_eq!(next_text(&mut watcher).await["level"], 2);
    watcher.close(None).await.ok();

    // The supervisor e-stops; the session reports it.
    let mut supervisor = connect(addr, Some("sup")).await;
    for _ in 0..3 {
        next_text(&mut supervisor).await;
    }
    supervisor
        .send(service_call(service_id("/session/estop"), 2, &json!({})))
        .await
        .unwrap();
    assert_eq!(service_response(&mut supervisor, 2).await["ok"], true);
    let mut stopped = false;
    for _ in 0..50 {
        let (_, state) = next_data(&mut socket, 12).await;
        if state["safety"] == "e_stopped" {
            stopped = true;
            break;
        }
    }
    assert!(stopped);
    // A bad request is a failure with the reason.
    socket
        .send(service_call(
            service_id("/session/set_mode"),
            3,
            &json!({"mode": "warp"}),
        ))
        .await
        .unwrap();
    let failure = service_response(&mut socket, 3).await;
    assert_eq!(failure["op"], "serviceCallFailure");
    assert!(failure["message"].as_str().unwrap().contains("warp"));

    // Unadvertised, the joystick channel is refused; unsubscribed, a topic stops while the
    // others go on.
    socket
        .send(Message::Text(
            json!({"op": "unadvertise", "channelIds": [1]})
                .to_string()
                .into(),
        ))
        .await
        .unwrap();
    socket
        .send(joystick_input([0.0, 0.0, 0.004, 0.0, 0.0, 0.0]))
        .await
        .unwrap();
    let refused = loop {
        let v = next_text(&mut socket).await;
        if v["op"] == "status" {
            break v;
        }
    };
    assert!(
        refused["message"]
            .as_str()
            .unwrap()
            .contains("was not advertised"),
        "{refused}"
    );
    socket
        .send(Message::Text(
            json!({"op": "unsubscribe", "subscriptionIds": [12]})
                .to_string()
                .into(),
        ))
        .await
        .unwrap();
    // Frames already on their way may still carry it; after two more, none does.
    for _ in 0..2 {
        next_data(&mut socket, 11).await;
    }
    let mut others = 0;
    while others < 20 {
        let m = timeout(Duration::from_secs(5), socket.next())
            .await
            .unwrap()
            .unwrap()
            .unwrap();
        if let Message::Binary(b) = m
            && b[0] == 1
        {
            let subscription = u32::from_le_bytes(b[1..5].try_into().unwrap());
            assert_ne!(subscription, 12, "an unsubscribed topic kept coming");
            others += usize::from(subscription == 11);
        }
    }

    // Without the subprotocol, with a wrong token or from a foreign page, the upgrade is
    // refused.
    let plain = tokio_tungstenite::connect_async(format!("ws://{addr}/ws")).await;
    assert!(plain.is_err());
    let mut wrong = format!("ws://{addr}/ws?token=nope")
        .into_client_request()
        .unwrap();
    wrong.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        "foxglove.websocket.v1".parse().unwrap(),
    );
    match tokio_tungstenite::connect_async(wrong).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => assert_eq!(r.status(), 401),
        other => panic!("a wrong token was let in: {other:?}"),
    }
    let mut foreign = format!("ws://{addr}/ws?token=sup")
        .into_client_request()
        .unwrap();
    foreign.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        "foxglove.websocket.v1".parse().unwrap(),
    );
    foreign
        .headers_mut()
        .insert("Origin", "http://evil.example".parse().unwrap());
    match tokio_tungstenite::connect_async(foreign).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => assert_eq!(r.status(), 403),
        other => panic!("a foreign origin was let in: {other:?}"),
    }

    // REST.
    let answer = common::http(addr, "GET", "/api/sessions", "", "").await;
    assert_eq!(answer.status, 200);
    let list = answer.json();
    assert_eq!(list["sessions"][0]["machine"], "excavator-cat215");
    assert_eq!(list["sessions"][0]["backend"], "sim");

    socket.close(None).await.ok();
    server.shutdown().await;
}

/// A client that stops reading is dropped (it lags, or its socket stays full past the send
/// timeout); a client beside it receives every frame, on time.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_stops_reading_is_dropped_and_the_others_are_not() {
    let server = start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        ..ServeConfig::default()
    })
    .await
    .unwrap();
    let addr = server.addr;
    let subscribe_all = Message::Text(
        json!({"op": "subscribe", "subscriptions": (1..=7).map(|i| json!({"id": i, "channelId": i})).collect::<Vec<_>>()})
            .to_string()
            .into(),
    );
    // The stalled client: a small receive buffer, and it never reads.
    let mut stalled = common::open_stalling(addr, "").await;
    stalled.send(subscribe_all.clone()).await.unwrap();

    let mut healthy = connect(addr, None).await;
    healthy.send(subscribe_all).await.unwrap();
    let mut times = Vec::new();
    let start = std::time::Instant::now();
    while start.elapsed() < Duration::from_secs(5) {
        times.push(next_data(&mut healthy, 7).await.0);
    }
    assert!(times.len() > 200, "{} frames in 5 s", times.len());
    // One frame in every 20 ms of session time (a late loop tick stands in for a skipped one).
    for w in times.windows(2) {
        assert_eq!(
            w[1] / 20_000_000 - w[0] / 20_000_000,
            1,
            "the healthy client missed no frame: {} → {} ns",
            w[0],
            w[1]
        );
    }

    // The stalled one finds its stream ended, far behind.
    let (ended, last_seen) = common::read_until_closed(&mut stalled, Duration::from_secs(20)).await;
    if let Some(code) = ended {
        assert_eq!(code, 4001);
    }
    assert!(
        *times.last().unwrap() > last_seen + 2_000_000_000,
        "the stalled client got frames up to {last_seen} ns, the healthy one to {}",
        times.last().unwrap()
    );
    let events = server
        .state
        .catalog
        .events(&server.state.server_id, Some("s1"), 100)
        .unwrap();
    assert!(
        events
            .iter()
            .any(|e| e.action == "disconnect" && e.outcome.starts_with("refused")),
        "{events:?}"
    );
    healthy.close(None).await.ok();
    server.shutdown().await;
}

/// The session's safety state from its REST description.
async fn safety_of(addr: std::net::SocketAddr) -> (String, Value) {
    let described = common::http(addr, "GET", "/api/sessions/s1", "", "")
        .await
        .json();
    (
        described["status"]["safety"]
            .as_str()
            .unwrap_or("?")
            .to_owned(),
        described["operator"].clone(),
    )
}

/// Issue 18 item 4: a frozen operator client loses its lease after the lease timeout (0.5 s
/// here) without input or a heartbeat, and another operator may take it — finding the
/// session disabled, so that it drives only after its own enable (before, a frozen client
/// kept the lease for good, and an operator who took a released lease drove at once); a
/// heartbeat keeps a lease; a supervisor revokes one (the holder may drive no more, the
/// session disabled), an operator may not.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_frozen_operator_loses_the_lease_and_a_supervisor_revokes_one() {
    let token = |t: &str, role, name: &str| TokenEntry {
        token: t.into(),
        role,
        name: name.into(),
    };
    let server = start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        tokens: vec![
            token("op-1", Role::Operator, "olivia"),
            token("op-2", Role::Operator, "oscar"),
            token("sup", Role::Supervisor, "sam"),
        ],
        lease_timeout_s: 0.5,
        ..ServeConfig::default()
    })
    .await
    .unwrap();
    let addr = server.addr;
    let (mut olivia, ids) = open(addr, Some("op-1")).await;
    let (mut oscar, _) = open(addr, Some("op-2")).await;
    let (mut sam, _) = open(addr, Some("sup")).await;
    for socket in [&mut olivia, &mut oscar] {
        socket
            .send(Message::Text(
                json!({"op": "advertise", "channels": [{"id": 1, "topic": "/joystick/input", "encoding": "json", "schemaName": "hydrotwin.JoystickInput"}]})
                    .to_string()
                    .into(),
            ))
            .await
            .unwrap();
    }
    assert_eq!(
        call_service(&mut olivia, ids["/session/lease_acquire"], 1).await["ok"],
        true
    );
    assert_eq!(
        call_service(&mut olivia, ids["/session/enable"], 2).await["ok"],
        true
    );
    for _ in 0..10 {
        olivia
            .send(joystick_input([0.0, 0.0, 0.004, 0.0, 0.0, 0.0]))
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(safety_of(addr).await, ("running".into(), json!("olivia")));
    // Heartbeats alone keep it past the timeout.
    for k in 0..4 {
        tokio::time::sleep(Duration::from_millis(200)).await;
        let renewed = call_service(&mut olivia, ids["/session/lease_acquire"], 10 + k).await;
        assert_eq!(renewed["ok"], true, "{renewed}");
    }
    let refused = call_service(&mut oscar, ids["/session/lease_acquire"], 3).await;
    assert_eq!(refused["op"], "serviceCallFailure", "{refused}");

    // Olivia freezes: no input, no heartbeat. After 0.5 s the lease is free.
    tokio::time::sleep(Duration::from_millis(700)).await;
    assert_eq!(
        safety_of(addr).await.1,
        Value::Null,
        "the expired lease names nobody"
    );
    let taken = call_service(&mut oscar, ids["/session/lease_acquire"], 4).await;
    assert_eq!(taken["ok"], true, "{taken}");
    assert!(
        taken["message"].as_str().unwrap().contains("disabled"),
        "{taken}"
    );
    // Oscar's input does not drive until he enables.
    for _ in 0..10 {
        oscar
            .send(joystick_input([0.0, 0.0, 0.004, 0.0, 0.0, 0.0]))
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(safety_of(addr).await, ("disabled".into(), json!("oscar")));
    let stale = call_service(&mut olivia, ids["/session/enable"], 5).await;
    assert_eq!(
        stale["op"], "serviceCallFailure",
        "olivia holds no lease: {stale}"
    );
    assert_eq!(
        call_service(&mut oscar, ids["/session/enable"], 6).await["ok"],
        true
    );
    for _ in 0..10 {
        oscar
            .send(joystick_input([0.0, 0.0, 0.004, 0.0, 0.0, 0.0]))
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(safety_of(addr).await.0, "running");

    // An operator may not revoke; a supervisor may: disabled, and Oscar drives no more.
    let by_operator = call_service(&mut olivia, ids["/session/lease_revoke"], 7).await;
    assert_eq!(by_operator["op"], "serviceCallFailure", "{by_operator}");
    let revoked = call_service(&mut sam, ids["/session/lease_revoke"], 8).await;
    assert_eq!(revoked["ok"], true, "{revoked}");
    assert!(
        revoked["message"].as_str().unwrap().contains("oscar"),
        "{revoked}"
    );
    tokio::time::sleep(Duration::from_millis(50)).await;
    assert_eq!(safety_of(addr).await, ("disabled".into(), Value::Null));
    let after = call_service(&mut oscar, ids["/session/enable"], 9).await;
    assert_eq!(after["op"], "serviceCallFailure", "{after}");
    // The revocation is in the event log, by whom.
    let events = common::http(
        addr,
        "GET",
        "/api/events?session=s1",
        "Authorization: Bearer sup\r\n",
        "",
    )
    .await
    .json();
    assert!(
        events["events"].as_array().unwrap().iter().any(|e| {
            let e = e.to_string();
            e.contains("lease_revoke") && e.contains("sam") && e.contains("oscar")
        }),
        "{events}"
    );
    server.shutdown().await;
}

/// Issue 18 item 5: parameter names that are not the session's are not kept (an anonymous
/// client once took the server from 15 MB to 1–2 GB in seconds with
/// `subscribeParameterUpdates`, every name kept): 200 messages of 2 000 made-up names each
/// (each message under the 64 KiB limit) are each answered by one status and followed by
/// nothing; the connection is still served.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn made_up_parameter_names_are_not_kept() {
    let server = start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        ..ServeConfig::default()
    })
    .await
    .unwrap();
    let mut socket = connect(server.addr, None).await;
    for _ in 0..3 {
        next_text(&mut socket).await;
    }
    for round in 0..200 {
        let mut names: Vec<String> = (0..2_000).map(|i| format!("j{round}.{i}")).collect();
        names.push("joystick.x.kd".into());
        socket
            .send(Message::Text(
                json!({"op": "subscribeParameterUpdates", "parameterNames": names})
                    .to_string()
                    .into(),
            ))
            .await
            .unwrap();
        let status = next_text(&mut socket).await;
        assert_eq!(status["op"], "status", "{status}");
        assert!(
            status["message"]
                .as_str()
                .unwrap()
                .starts_with("2000 parameter names"),
            "{status}"
        );
    }
    // The connection is still served.
    let values = get_kd(&mut socket).await;
    assert_eq!(values["op"], "parameterValues", "{values}");
    assert_eq!(
        values["parameters"].as_array().map(Vec::len),
        Some(1),
        "{values}"
    );
    server.shutdown().await;
}

/// Asks `socket` for `joystick.x.kd` and returns the answer (a served connection answers
/// `parameterValues`).
async fn get_kd(socket: &mut Socket) -> Value {
    socket
        .send(Message::Text(
            json!({"op": "getParameters", "parameterNames": ["joystick.x.kd"], "id": "q"})
                .to_string()
                .into(),
        ))
        .await
        .unwrap();
    next_text(socket).await
}

/// One token: supervisor sam's, `sup`.
/// Issue 18 item 5: 1 000 refused service calls from one connection, each with a 40 KB body,
/// leave one event of them with its detail cut to a few hundred bytes, and one event that
/// counts the rest (before, each was logged whole: 60 MB in SQLite and the log in 1.8 s).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn refused_calls_are_counted_not_logged_one_by_one() {
    let server = start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        tokens: supervisor_sam(),
        ..ServeConfig::default()
    })
    .await
    .unwrap();
    let addr = server.addr;
    let (mut socket, ids) = open(addr, None).await;
    let estop = ids["/session/estop"];
    let padding = "x".repeat(40_000);
    for call in 0..1000 {
        socket
            .send(service_call(estop, call, &json!({"padding": padding})))
            .await
            .unwrap();
        let answer = service_response(&mut socket, call).await;
        assert_eq!(answer["op"], "serviceCallFailure", "{answer}");
    }
    socket.close(None).await.ok();
    drop(socket);
    let events = loop {
        tokio::time::sleep(Duration::from_millis(100)).await;
        let events = common::http(
            addr,
            "GET",
            "/api/events?session=s1&limit=1000",
            "Authorization: Bearer sup\r\n",
            "",
        )
        .await
        .json();
        let list = events["events"].as_array().cloned().unwrap_or_default();
        if list.iter().any(|e| e["action"] == "refusals_counted") {
            break list;
        }
    };
    let refused: Vec<&Value> = events
        .iter()
        .filter(|e| e["action"] == "service /session/estop")
        .collect();
    assert_eq!(refused.len(), 1, "{refused:?}");
    assert!(refused[0].to_string().len() < 2_000, "{}", refused[0]);
    let counted = events
        .iter()
        .find(|e| e["action"] == "refusals_counted")
        .unwrap();
    assert!(counted.to_string().contains("999 more"), "{counted}");
    server.shutdown().await;
}

/// Issue 18 item 5: the server pings every client every 2 s; one that answers nothing, not
/// even a pong, for 8 s is closed (4002) and logged, while one that keeps reading (its
/// library answers the pings) stays (before, a silent connection was held indefinitely).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_silent_client_is_closed_and_a_listening_one_is_not() {
    let server = start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        ..ServeConfig::default()
    })
    .await
    .unwrap();
    let addr = server.addr;
    let (mut quiet, _) = open(addr, None).await;
    let (mut listening, _) = open(addr, None).await;
    // The listening client reads (and so answers pings) for 11 s; the quiet one does not.
    let until = tokio::time::Instant::now() + Duration::from_secs(11);
    let mut pings = 0;
    while tokio::time::Instant::now() < until {
        if let Ok(Some(Ok(m))) = timeout(Duration::from_millis(200), listening.next()).await
            && matches!(m, Message::Ping(_))
        {
            pings += 1;
        }
    }
    assert!(pings >= 4, "{pings} pings in 11 s");
    // The quiet one has been closed: its close frame waits behind the pings it never read
    // (and the pongs its library sends on reading them meet a closed socket), and the event
    // log says why.
    let mut ended = false;
    while let Ok(Some(m)) = timeout(Duration::from_secs(2), quiet.next()).await {
        match m {
            Ok(Message::Close(frame)) => {
                assert_eq!(frame.map(|f| u16::from(f.code)), Some(4002));
                ended = true;
                break;
            }
            Ok(_) => {}
            Err(_) => {
                ended = true;
                break;
            }
        }
    }
    assert!(ended, "the quiet client is still connected");
    let events = server
        .state
        .catalog
        .events(&server.state.server_id, Some("s1"), 100)
        .unwrap();
    assert_eq!(
        events
            .iter()
            .filter(|e| e.action == "disconnect" && e.outcome.contains("silent"))
            .count(),
        1,
        "{events:?}"
    );
    // The listening one is still served.
    assert_eq!(get_kd(&mut listening).await["op"], "parameterValues");
    server.shutdown().await;
}
