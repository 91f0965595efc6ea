//! What the server's WebSocket tests share: opening a `foxglove.websocket.v1` connection and
//! framing a service call.

#![allow(
    dead_code,
    clippy::unwrap_used,
    reason = "test helpers: each test file uses some; a panic is the failure report"
)]

use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use std::net::SocketAddr;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::time::timeout;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

/// A client connection.
pub type Socket =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// The handshake request for `ws://ADDR/ws{query}` asking for `foxglove.websocket.v1`.
pub fn request(
    addr: SocketAddr,
    query: &str,
) -> tokio_tungstenite::tungstenite::handshake::client::Request {
    let mut request = format!("ws://{addr}/ws{query}")
        .into_client_request()
        .unwrap();
    request.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        "foxglove.websocket.v1".parse().unwrap(),
    );
    request
}

/// Opens `ws://ADDR/ws{query}` asking for `foxglove.websocket.v1`, and checks the server
/// chose it.
pub async fn open(addr: SocketAddr, query: &str) -> Socket {
    let request = request(addr, query);
    let (socket, response) = tokio_tungstenite::connect_async(request).await.unwrap();
    assert_eq!(
        response.headers()["sec-websocket-protocol"],
        "foxglove.websocket.v1"
    );
    socket
}

/// A client meant to stop reading: a 2 KiB receive buffer (so that the server's side fills
/// at once), connected to `ws://ADDR/ws{query}` with `foxglove.websocket.v1`.
pub async fn open_stalling(
    addr: SocketAddr,
    query: &str,
) -> tokio_tungstenite::WebSocketStream<tokio::net::TcpStream> {
    let tcp = tokio::net::TcpSocket::new_v4().unwrap();
    tcp.set_recv_buffer_size(2048).unwrap();
    let stream = tcp.connect(addr).await.unwrap();
    let request = request(addr, query);
    tokio_tungstenite::client_async(request, stream)
        .await
        .unwrap()
        .0
}

/// Reads `socket` until its stream ends, within `limit` (else panics): the close code if one
/// came, and the timestamp of the last message data read (0: none).
pub async fn read_until_closed<S>(socket: &mut S, limit: Duration) -> (Option<u16>, u64)
where
    S: futures_util::Stream<Item = Result<Message, tokio_tungstenite::tungstenite::Error>> + Unpin,
{
    let mut last_stamp = 0u64;
    let code = timeout(limit, async {
        loop {
            match socket.next().await {
                Some(Ok(Message::Binary(b))) if b.len() >= 13 && b[0] == 1 => {
                    last_stamp = u64::from_le_bytes(b[5..13].try_into().unwrap());
                }
                Some(Ok(Message::Close(frame))) => return frame.map(|f| u16::from(f.code)),
                Some(Ok(_)) => {}
                None | Some(Err(_)) => return None,
            }
        }
    })
    .await
    .expect("the stream ends");
    (code, last_stamp)
}

/// A binary `serviceCall` (op 2) with a JSON request.
pub fn service_call(service: u32, call: u32, body: &Value) -> Message {
    let mut m = vec![2u8];
    m.extend_from_slice(&service.to_le_bytes());
    m.extend_from_slice(&call.to_le_bytes());
    m.extend_from_slice(&4u32.to_le_bytes());
    m.extend_from_slice(b"json");
    m.extend_from_slice(body.to_string().as_bytes());
    Message::Binary(m.into())
}

/// An HTTP/1.1 answer.
pub struct Answer {
    /// The status code.
    pub status: u16,
    /// The status line and header lines.
    pub headers: String,
    /// The body.
    pub body: Vec<u8>,
}

impl Answer {
    /// The body as JSON.
    pub fn json(&self) -> Value {
        serde_json::from_slice(&self.body)
            .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&self.body)))
    }
}

/// One request over a fresh connection (`Connection: close`), with extra header lines.
pub async fn http(addr: SocketAddr, method: &str, path: &str, headers: &str, body: &str) -> Answer {
    let mut stream = tokio::net::TcpStream::connect(addr).await.unwrap();
    let request = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n{headers}Content-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    );
    stream.write_all(request.as_bytes()).await.unwrap();
    let mut response = Vec::new();
    timeout(Duration::from_secs(30), stream.read_to_end(&mut response))
        .await
        .expect("an answer within 30 s")
        .unwrap();
    let split = response
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .expect("a header");
    let head = String::from_utf8_lossy(&response[..split]).into_owned();
    let status = head[9..12].parse().unwrap();
    Answer {
        status,
        headers: head,
        body: response[split + 4..].to_vec(),
    }
}

/// Starts `command` (a `hydrotwin serve …`, perhaps through `sh -c`) with `RUST_LOG=info` and
/// its stderr read: the child, where it serves (from its "the console is at" line, within
/// 20 s, else panics), and its log lines until then.
pub fn serving(
    mut command: std::process::Command,
) -> (std::process::Child, SocketAddr, Vec<String>) {
    use std::io::BufRead;
    let mut child = command
        .env("RUST_LOG", "info")
        .stderr(std::process::Stdio::piped())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    let stderr = child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr).lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    let mut log = Vec::new();
    loop {
        let Ok(line) =
            rx.recv_timeout(deadline.saturating_duration_since(std::time::Instant::now()))
        else {
            let _ = child.kill();
            let _ = child.wait();
            panic!("the server did not say where it serves: {log:?}");
        };
        if line.contains("the console is at") {
            let addr = line
                .split("http://")
                .nth(1)
                .and_then(|rest| rest.split_whitespace().next())
                .unwrap()
                .parse()
                .unwrap();
            // Keep draining (a full pipe would block the server's logging).
            std::thread::spawn(move || while rx.recv().is_ok() {});
            return (child, addr, log);
        }
        log.push(line);
    }
}

/// What a run of the `hydrotwin` binary gave.
pub struct Run {
    /// Its exit code (-1 when a signal ended it).
    pub code: i32,
    /// Its stdout as JSON, or as a JSON string when it is not JSON.
    pub stdout: Value,
    /// Its stdout as text.
    pub text: String,
    /// Its stderr.
    pub stderr: String,
}

/// Runs `binary ARGS` (`env!("CARGO_BIN_EXE_hydrotwin")`) to its end.
pub fn run(binary: &str, args: &[&str]) -> Run {
    let output = std::process::Command::new(binary)
        .args(args)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&output.stdout).into_owned();
    Run {
        code: output.status.code().unwrap_or(-1),
        stdout: serde_json::from_str(&text).unwrap_or_else(|_| Value::String(text.clone())),
        text,
        stderr: String::from_utf8_lossy(&output.stderr).into_owned(),
    }
}

/// Whether python3 can import every one of `modules` (`"mcap, jsonschema"`: the
/// independent readers of scripts/python-requirements.txt, which `scripts/test` installs).
/// Under CI their absence fails the test.
pub fn python_with(modules: &str) -> bool {
    let here = std::process::Command::new("python3")
        .args(["-c", &format!("import {modules}")])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        here || std::env::var_os("CI").is_none(),
        "CI: python3 with {modules} is required (scripts/python-requirements.txt)"
    );
    here
}

/// The session tests' machine: the built-in excavator, its arm, its home pose and its
/// controller there (default config, the thesis's static model).
pub fn excavator_at_home() -> (
    control_core::machine::Machine,
    control_core::kinematics::Excavator,
    [f64; 4],
    control_core::controller::Controller<
        4,
        control_core::kinematics::Excavator,
        control_core::kinematics::Excavator,
    >,
) {
    use control_core::controller::{Controller, ControllerConfig};
    use control_core::dynamics::FreeMotion;
    let machine = hydrotwin::machines::load("excavator-cat215").unwrap();
    let control_core::machine::Arm::Excavator(arm) = machine.arm else {
        panic!("excavator-cat215 is an excavator")
    };
    let q0: [f64; 4] = machine.home_rad().try_into().unwrap();
    let model = FreeMotion::Static.excavator(&machine, &arm).unwrap();
    let controller =
        Controller::new(&machine, arm, arm, model, ControllerConfig::default(), q0).unwrap();
    (machine, arm, q0, controller)
}

/// A `foxglove.websocket.v1` connection with `token` (in the query), if any.
pub async fn connect(addr: SocketAddr, token: Option<&str>) -> Socket {
    let query = token.map(|t| format!("?token={t}")).unwrap_or_default();
    open(addr, &query).await
}

/// The next text message, as JSON (within 5 s).
pub async fn next_text(socket: &mut Socket) -> Value {
    loop {
        let m = timeout(Duration::from_secs(5), socket.next())
            .await
            .expect("a message within 5 s")
            .unwrap()
            .unwrap();
        if let Message::Text(t) = m {
            return serde_json::from_str(t.as_str()).unwrap();
        }
    }
}

/// The answer to service call `call`: its JSON response, or the `serviceCallFailure`.
pub async fn service_response(socket: &mut Socket, call: u32) -> Value {
    loop {
        let m = timeout(Duration::from_secs(5), socket.next())
            .await
            .unwrap()
            .unwrap()
            .unwrap();
        match m {
            Message::Binary(b)
                if b[0] == 3 && u32::from_le_bytes(b[5..9].try_into().unwrap()) == call =>
            {
                let length = u32::from_le_bytes(b[9..13].try_into().unwrap()) as usize;
                assert_eq!(&b[13..13 + length], b"json");
                return serde_json::from_slice(&b[13 + length..]).unwrap();
            }
            Message::Text(t) => {
                let v: Value = serde_json::from_str(t.as_str()).unwrap();
                if v["op"] == "serviceCallFailure" && v["callId"] == call {
                    return v;
                }
            }
            _ => {}
        }
    }
}

/// A connection past its hello (serverInfo, advertise), with the services' ids by name.
pub async fn open_services(
    addr: SocketAddr,
    token: Option<&str>,
) -> (Socket, std::collections::BTreeMap<String, u32>) {
    let query = token.map(|t| format!("?token={t}")).unwrap_or_default();
    open_services_at(addr, &query).await
}

/// [`open_services`] with the connection's whole `query` (`?token=…&session=…`).
pub async fn open_services_at(
    addr: SocketAddr,
    query: &str,
) -> (Socket, std::collections::BTreeMap<String, u32>) {
    let mut socket = open(addr, query).await;
    next_text(&mut socket).await;
    next_text(&mut socket).await;
    let services = next_text(&mut socket).await;
    let ids = services["services"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            (
                s["name"].as_str().unwrap().to_owned(),
                s["id"].as_u64().unwrap() as u32,
            )
        })
        .collect();
    (socket, ids)
}

/// Calls `service` (an empty request) as call `call` and returns the answer.
pub async fn call_service(socket: &mut Socket, service: u32, call: u32) -> Value {
    socket
        .send(service_call(service, call, &json!({})))
        .await
        .unwrap();
    service_response(socket, call).await
}

/// One supervisor, `sup` (sam).
pub fn supervisor_sam() -> Vec<hydrotwin::serve::auth::TokenEntry> {
    vec![hydrotwin::serve::auth::TokenEntry {
        token: "sup".into(),
        role: hydrotwin::serve::auth::Role::Supervisor,
        name: "sam".into(),
    }]
}

/// Waits for the `advertise` on `socket` and subscribes to `topic` as subscription 1.
pub async fn subscribe_topic(socket: &mut Socket, topic: &str) {
    let channel = loop {
        let m = next_text(socket).await;
        if m["op"] == "advertise" {
            break m["channels"]
                .as_array()
                .unwrap()
                .iter()
                .find(|c| c["topic"] == topic)
                .unwrap_or_else(|| panic!("{topic} is advertised"))["id"]
                .as_u64()
                .unwrap();
        }
    };
    subscribe_channel(socket, channel as u32).await;
}

/// Subscribes `channel` as subscription 1.
pub async fn subscribe_channel(socket: &mut Socket, channel: u32) {
    socket
        .send(Message::Text(
            json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channel}]})
                .to_string()
                .into(),
        ))
        .await
        .unwrap();
}

/// A `/joystick/input` message on client channel 1: the handle pushed `x` forward (m), the
/// deadman held.
pub fn reach_input(x: f64) -> Message {
    let mut frame = vec![1u8];
    frame.extend_from_slice(&1u32.to_le_bytes());
    frame.extend_from_slice(
        json!({"pose": [x, 0.0, 0.0, 0.0, 0.0, 0.0], "deadman": true})
            .to_string()
            .as_bytes(),
    );
    Message::Binary(frame.into())
}

/// As the lease holder on `operator` (a simulated feller-buncher in the tree-cutting world),
/// fells the tree: enables, drives the head out to the trunk (reach, in rate mode) asking the
/// arms to close every 0.4 s until `kinds` (the machine events logged so far) has `grabbed`,
/// runs the saw, holding the handle still, until `cut`, stops it and opens the arms until
/// `bunched`.
pub async fn fell_a_tree<F, Fut>(
    operator: &mut Socket,
    services: &std::collections::BTreeMap<String, u32>,
    kinds: F,
) where
    F: Fn() -> Fut,
    Fut: Future<Output = Vec<String>>,
{
    let head = services["/session/head"];
    let call = |id: u32, body: Value| service_call(head, id, &body);
    operator
        .send(service_call(services["/session/enable"], 900, &json!({})))
        .await
        .unwrap();
    assert_eq!(service_response(operator, 900).await["ok"], true);
    operator
        .send(Message::Text(
            json!({"op": "advertise", "channels": [{"id": 1, "topic": "/joystick/input", "encoding": "json", "schemaName": "hydrotwin.JoystickInput"}]})
                .to_string()
                .into(),
        ))
        .await
        .unwrap();
    let until = |kind: &'static str, seconds: u64| {
        let deadline = std::time::Instant::now() + Duration::from_secs(seconds);
        move |kinds: &[String]| {
            assert!(
                std::time::Instant::now() < deadline,
                "no {kind} within {seconds} s"
            );
            kinds.iter().any(|k| k == kind)
        }
    };
    let grabbed = until("grabbed", 20);
    let mut id = 901;
    loop {
        for _ in 0..20 {
            operator.send(reach_input(0.003)).await.unwrap();
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        id += 1;
        operator
            .send(call(id, json!({"action": "grab"})))
            .await
            .unwrap();
        assert_eq!(service_response(operator, id).await["ok"], true);
        tokio::time::sleep(Duration::from_millis(50)).await;
        if grabbed(&kinds().await) {
            break;
        }
    }
    id += 1;
    operator
        .send(call(id, json!({"action": "saw_on"})))
        .await
        .unwrap();
    assert_eq!(service_response(operator, id).await["ok"], true);
    // The saw goes through the trunk while the handle is held still (the input keeps the
    // lease).
    let cut = until("cut", 30);
    while !cut(&kinds().await) {
        for _ in 0..10 {
            operator.send(reach_input(0.0)).await.unwrap();
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
    for action in ["saw_off", "release"] {
        id += 1;
        operator
            .send(call(id, json!({"action": action})))
            .await
            .unwrap();
        assert_eq!(service_response(operator, id).await["ok"], true);
    }
    let bunched = until("bunched", 5);
    while !bunched(&kinds().await) {
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}
