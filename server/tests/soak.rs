//! Soak: a server with two simulated sessions under churn — viewers connecting, reading and
//! leaving, an operator driving, a trainer starting and ending sessions, REST reads — for
//! `HYDROTWIN_SOAK_S` seconds (default 600; `scripts/test` runs 60, CI 600). Its resident
//! memory after the warm-up and at the end are printed and kept in
//! `target/tmp/soak-memory.txt` (which `scripts/test` prints, as a passing test's output is
//! not shown); the end may not exceed the start by more than 20 % + 16 MiB.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use futures_util::{SinkExt, StreamExt};
use hydrotwin::serve::auth::{Role, TokenEntry};
use hydrotwin::serve::spec::SessionSpec;
use hydrotwin::serve::{ServeConfig, start};
use serde_json::json;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

mod common;

/// Resident memory of this process (the server runs in it), KiB.
fn rss_kib() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .expect("VmRSS in /proc/self/status")
}

/// A viewer that reads every topic of `session` for `for_how_long`, then leaves.
async fn visit(addr: std::net::SocketAddr, session: &str, for_how_long: Duration) {
    let mut socket = common::open(addr, &format!("?session={session}")).await;
    let all = json!({"op": "subscribe", "subscriptions": (1..=10).map(|i| json!({"id": i, "channelId": i})).collect::<Vec<_>>()});
    socket
        .send(Message::Text(all.to_string().into()))
        .await
        .unwrap();
    let end = Instant::now() + for_how_long;
    while Instant::now() < end {
        if tokio::time::timeout(Duration::from_secs(2), socket.next())
            .await
            .is_err()
        {
            break;
        }
    }
    socket.close(None).await.ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn memory_stays_bounded_under_churn() {
    let soak = Duration::from_secs(
        std::env::var("HYDROTWIN_SOAK_S")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(600),
    );
    let data = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("soak");
    let _ = std::fs::remove_dir_all(&data);
    let server = start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        sessions: vec![SessionSpec::default(); 2],
        tokens: vec![TokenEntry {
            token: "trainer".into(),
            role: Role::Trainer,
            name: "tom".into(),
        }],
        data_dir: Some(data.clone()),
        ..ServeConfig::default()
    })
    .await
    .unwrap();
    let addr = server.addr;
    let started = Instant::now();
    let warm_up = Duration::from_secs(60).min(soak / 4);
    let mut rss_start = None;
    let mut round = 0u64;
    while started.elapsed() < soak {
        round += 1;
        // Ten viewers for a second or two each, on both sessions.
        let visits: Vec<_> = (0..10)
            .map(|i| {
                let session = if i % 2 == 0 { "s1" } else { "s2" };
                tokio::spawn(visit(addr, session, Duration::from_millis(500 + 150 * i)))
            })
            .collect();
        // A trainer starts a session, reads the lists, ends it.
        let trainer = "Authorization: Bearer trainer\r\n";
        let created = common::http(addr, "POST", "/api/sessions", trainer, "{}").await;
        assert_eq!(created.status, 201, "round {round}");
        let id = created.json()["id"].as_str().unwrap().to_owned();
        for path in ["/api/sessions", "/api/recordings", "/api/events?limit=50"] {
            assert_eq!(
                common::http(addr, "GET", path, trainer, "").await.status,
                200,
                "{path}"
            );
        }
        for v in visits {
            v.await.unwrap();
        }
        assert_eq!(
            common::http(addr, "DELETE", &format!("/api/sessions/{id}"), trainer, "")
                .await
                .status,
            200
        );
        if rss_start.is_none() && started.elapsed() >= warm_up {
            rss_start = Some(rss_kib());
        }
        if round.is_multiple_of(30) {
            eprintln!("{:?}: RSS {} KiB", started.elapsed(), rss_kib());
        }
    }
    let (start_kib, end_kib) = (rss_start.unwrap(), rss_kib());
    let summary = format!(
        "soak {soak:?}, {round} rounds: RSS {} MiB after {warm_up:?}, {} MiB at the end",
        start_kib / 1024,
        end_kib / 1024
    );
    eprintln!("{summary}");
    std::fs::write(
        std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("soak-memory.txt"),
        format!("{summary}\n"),
    )
    .unwrap();
    assert!(
        end_kib <= start_kib + start_kib / 5 + 16 * 1024,
        "RSS grew from {start_kib} KiB to {end_kib} KiB"
    );
    server.shutdown().await;
    let _ = std::fs::remove_dir_all(&data);
}
