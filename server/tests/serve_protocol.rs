//! The WebSocket protocol as current Foxglove clients speak it (issue 20 item 4): the
//! `foxglove.sdk.v1` subprotocol is accepted beside `foxglove.websocket.v1`, a client's Close
//! frame is answered (so it sees its own code, not 1006), an unknown op is refused in words,
//! messages are stamped in Unix time with the session's time 0 in `serverInfo`, and `/events`
//! is advertised.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use futures_util::{SinkExt, StreamExt};
use hydrotwin::serve::{ServeConfig, start};
use serde_json::{Value, json};
use std::time::Duration;
use tokio::time::timeout;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::protocol::CloseFrame;
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;

mod common;
use common::{Socket, next_text};

/// A connection offering only `protocol`, and the protocol the server chose.
async fn connect_with(addr: std::net::SocketAddr, protocol: &str) -> (Socket, String) {
    let mut request = format!("ws://{addr}/ws").into_client_request().unwrap();
    request
        .headers_mut()
        .insert("Sec-WebSocket-Protocol", protocol.parse().unwrap());
    let (socket, response) = tokio_tungstenite::connect_async(request).await.unwrap();
    let chosen = response
        .headers()
        .get("Sec-WebSocket-Protocol")
        .map(|v| v.to_str().unwrap().to_owned())
        .unwrap_or_default();
    (socket, chosen)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_current_foxglove_client_is_served_in_unix_time_and_its_close_is_answered() {
    let server = start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        ..ServeConfig::default()
    })
    .await
    .unwrap();
    let addr = server.addr;
    let before_ns = hydrotwin::record::unix_now_ns();

    // Either name of the protocol is taken; another is refused.
    for protocol in ["foxglove.sdk.v1", "foxglove.websocket.v1"] {
        let (mut socket, chosen) = connect_with(addr, protocol).await;
        assert_eq!(chosen, protocol);
        let info = next_text(&mut socket).await;
        assert_eq!(info["op"], "serverInfo");
        socket.close(None).await.ok();
    }
    let mut request = format!("ws://{addr}/ws").into_client_request().unwrap();
    request
        .headers_mut()
        .insert("Sec-WebSocket-Protocol", "mqtt".parse().unwrap());
    assert!(tokio_tungstenite::connect_async(request).await.is_err());

    let (mut socket, _) = connect_with(addr, "foxglove.sdk.v1").await;
    let info = next_text(&mut socket).await;
    let start_ns: u64 = info["metadata"]["start_unix_ns"]
        .as_str()
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        start_ns > 1_700_000_000_000_000_000 && start_ns <= hydrotwin::record::unix_now_ns(),
        "{info}"
    );
    let advertise = next_text(&mut socket).await;
    let channels = advertise["channels"].as_array().unwrap();
    let events = channels
        .iter()
        .find(|c| c["topic"] == "/events")
        .expect("/events is advertised");
    assert_eq!(events["schemaName"], "foxglove.Log");
    let joints = channels
        .iter()
        .find(|c| c["topic"] == "/machine/joints")
        .unwrap();
    let schema: Value = serde_json::from_str(joints["schema"].as_str().unwrap()).unwrap();
    assert_eq!(schema["required"], json!(["measured_rad"]), "{schema}");
    next_text(&mut socket).await; // advertiseServices

    // An op it does not know is answered in words.
    socket
        .send(Message::Text(json!({"op": "dance"}).to_string().into()))
        .await
        .unwrap();
    let refused = next_text(&mut socket).await;
    assert_eq!(refused["op"], "status", "{refused}");
    let message = refused["message"].as_str().unwrap();
    assert!(
        message.contains("unknown op \"dance\"") && message.contains("subscribe"),
        "{message}"
    );

    // Data stamped in Unix time, from the session's time 0.
    socket
        .send(Message::Text(
            json!({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": joints["id"]}]})
                .to_string()
                .into(),
        ))
        .await
        .unwrap();
    let (stamp, joints_now) = loop {
        let m = timeout(Duration::from_secs(5), socket.next())
            .await
            .expect("data within 5 s")
            .unwrap()
            .unwrap();
        if let Message::Binary(b) = m
            && b[0] == 1
        {
            let payload: Value = serde_json::from_slice(&b[13..]).unwrap();
            break (u64::from_le_bytes(b[5..13].try_into().unwrap()), payload);
        }
    };
    // Every field the schema advertises is sent where it is known: a simulated machine's
    // truth beside what its resolvers measure.
    for field in ["measured_rad", "true_rad", "rate_rad_per_s"] {
        assert_eq!(
            joints_now[field].as_array().map(Vec::len),
            Some(4),
            "{field}: {joints_now}"
        );
    }
    let now_ns = hydrotwin::record::unix_now_ns();
    assert!(
        stamp >= start_ns && stamp <= now_ns + 1_000_000_000 && stamp + 10_000_000_000 > before_ns,
        "stamped {stamp}, session from {start_ns}, now {now_ns}"
    );

    // A Close is answered with one (RFC 6455 §5.5.1): the client sees its own code.
    socket
        .send(Message::Close(Some(CloseFrame {
            code: CloseCode::Normal,
            reason: "done".into(),
        })))
        .await
        .unwrap();
    let answered = loop {
        match timeout(Duration::from_secs(5), socket.next()).await {
            Ok(Some(Ok(Message::Close(frame)))) => break frame,
            Ok(Some(Ok(_))) => {}
            other => panic!("no Close in answer: {other:?}"),
        }
    };
    assert_eq!(answered.map(|f| f.code), Some(CloseCode::Normal));
    server.shutdown().await;
}
