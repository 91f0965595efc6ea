//! The server's connection limits against clients that hold its sockets: a silent socket, a
//! trickle of headers (slowloris) and a body that never comes are closed after the read
//! timeout; the last places are kept for a token that may e-stop; and under a descriptor
//! limit of 256, idle sockets cannot crowd out a supervisor's e-stop (issue 18 item 5).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use hydrotwin::serve::{ServeConfig, start};
use serde_json::Value;
use std::time::Duration;
use tokio::time::timeout;

mod common;
use common::{call_service, open_services as open, supervisor_sam};

/// Reads `stream` until the server closes it, within `limit`: whatever it sent.
async fn read_to_close(stream: &mut tokio::net::TcpStream, limit: Duration) -> Option<Vec<u8>> {
    use tokio::io::AsyncReadExt;
    let mut got = Vec::new();
    match timeout(limit, stream.read_to_end(&mut got)).await {
        Ok(_) => Some(got),
        Err(_) => None,
    }
}

/// Issue 18 item 5: a socket that never speaks, one that trickles its headers (slowloris) and
/// one whose body never comes are closed after `read_timeout_s` (1 s here; the body one
/// answered 408); with every place open to anyone taken by anonymous watchers, another
/// anonymous client is answered 503 while a supervisor still connects and e-stops, and once
/// the watchers leave anyone connects again (before, every such socket was held
/// indefinitely and nothing was kept for an e-stop).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slow_and_idle_clients_are_closed_and_the_last_places_are_kept_for_an_e_stop() {
    use tokio::io::AsyncWriteExt;
    let server = start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        tokens: supervisor_sam(),
        max_connections: 12,
        reserved_connections: 4,
        read_timeout_s: 1.0,
        ..ServeConfig::default()
    })
    .await
    .unwrap();
    let addr = server.addr;
    let started = tokio::time::Instant::now();
    let mut silent = tokio::net::TcpStream::connect(addr).await.unwrap();
    let mut slowloris = tokio::net::TcpStream::connect(addr).await.unwrap();
    let mut slow_body = tokio::net::TcpStream::connect(addr).await.unwrap();
    slow_body
        .write_all(
            format!("POST /api/sessions HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\nContent-Length: 100\r\n\r\n{{\"machine\"")
                .as_bytes(),
        )
        .await
        .unwrap();
    let trickle = tokio::spawn(async move {
        let request = format!("GET /api/sessions HTTP/1.1\r\nHost: {addr}\r\nX-Slow: ");
        slowloris.write_all(request.as_bytes()).await.unwrap();
        // A byte every 200 ms: the headers never end.
        for _ in 0..25 {
            tokio::time::sleep(Duration::from_millis(200)).await;
            if slowloris.write_all(b"a").await.is_err() {
                break;
            }
        }
        read_to_close(&mut slowloris, Duration::from_secs(1)).await
    });
    let silent_got = read_to_close(&mut silent, Duration::from_secs(3))
        .await
        .expect("the silent socket closed within 3 s");
    assert!(silent_got.is_empty());
    let answer = read_to_close(&mut slow_body, Duration::from_secs(3))
        .await
        .expect("the slow body's connection closed within 3 s");
    let answer = String::from_utf8_lossy(&answer);
    assert!(answer.starts_with("HTTP/1.1 408"), "{answer}");
    assert!(started.elapsed() < Duration::from_secs(3));
    assert!(
        trickle.await.unwrap().is_some(),
        "the trickled headers' connection closed within 6 s"
    );

    // Eight anonymous watchers take every place open to anyone (12, 4 kept).
    let mut watchers = Vec::new();
    for _ in 0..8 {
        watchers.push(open(addr, None).await.0);
    }
    let refused = common::http(addr, "GET", "/api/sessions", "", "").await;
    assert_eq!(
        refused.status,
        503,
        "{}",
        String::from_utf8_lossy(&refused.body)
    );
    assert_eq!(refused.json()["error"]["kind"], "busy");
    let handshake = tokio_tungstenite::connect_async(common::request(addr, "")).await;
    assert!(
        matches!(
            &handshake,
            Err(tokio_tungstenite::tungstenite::Error::Http(r)) if r.status() == 503
        ),
        "{handshake:?}"
    );
    // The supervisor gets a kept place, and the e-stop takes.
    let (mut supervisor, ids) = open(addr, Some("sup")).await;
    assert_eq!(
        call_service(&mut supervisor, ids["/session/estop"], 1).await["ok"],
        true
    );
    let mut safety = Value::Null;
    for _ in 0..20 {
        let described = common::http(
            addr,
            "GET",
            "/api/sessions/s1",
            "Authorization: Bearer sup\r\n",
            "",
        )
        .await
        .json();
        safety = described["status"]["safety"].clone();
        if safety == "e_stopped" {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert_eq!(safety, "e_stopped");
    let counts = server.state.connections.counts();
    // Eight watchers and the supervisor (and perhaps the last request's, closing).
    assert!((9..=10).contains(&counts.held), "{counts:?}");
    assert!(counts.refused >= 2, "{counts:?}");
    // The watchers leave: anyone is served again.
    for mut w in watchers {
        w.close(None).await.ok();
    }
    let mut served = false;
    for _ in 0..50 {
        if common::http(addr, "GET", "/api/sessions", "", "")
            .await
            .status
            == 200
        {
            served = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(served, "{:?}", server.state.connections.counts());
    server.shutdown().await;
}

/// Issue 18 item 5: a server that may open 256 files, with 250 sockets open to it that never
/// speak, still accepts a supervisor and its e-stop takes (before, the idle sockets used up
/// the descriptors and nothing more was accepted, e-stop included).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_sockets_cannot_crowd_out_an_e_stop_with_256_descriptors() {
    let dir = std::env::temp_dir().join(format!("hydrotwin-fds-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("serve.toml");
    std::fs::write(
        &config,
        "bind = \"127.0.0.1:0\"\n[[tokens]]\ntoken = \"sup\"\nrole = \"supervisor\"\nname = \"sam\"\n",
    )
    .unwrap();
    let mut command = std::process::Command::new("sh");
    command
        .arg("-c")
        .arg("ulimit -n 256 && exec \"$0\" \"$@\"")
        .arg(env!("CARGO_BIN_EXE_hydrotwin"))
        .arg("serve")
        .arg("--config")
        .arg(&config)
        .arg("--data-dir")
        .arg(&dir);
    let (mut child, addr, log) = common::serving(command);
    assert!(
        log.iter()
            .any(|l| l.contains("connection limits") && l.contains("descriptors=256")),
        "{log:?}"
    );
    let mut idle = Vec::new();
    for _ in 0..250 {
        idle.push(tokio::net::TcpStream::connect(addr).await.unwrap());
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let reached = timeout(Duration::from_secs(5), async {
        let (mut supervisor, ids) = open(addr, Some("sup")).await;
        call_service(&mut supervisor, ids["/session/estop"], 1).await
    })
    .await;
    child.kill().unwrap();
    child.wait().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let answer = reached.expect("the supervisor was served within 5 s beside 250 idle sockets");
    assert_eq!(answer["ok"], true, "{answer}");
    drop(idle);
}
