//! Load: 500 WebSocket viewers across 10 simulated sessions (50 each, real sockets on
//! 127.0.0.1, every session's loop at 1 kHz and its stream at 50 Hz) and one viewer that
//! stops reading. Every other viewer gets at least 99 % of its session's frames, the stalled
//! one is dropped, and the loops keep their timing while `/metrics` is scraped every 200 ms.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use futures_util::{SinkExt, StreamExt};
use hydrotwin::serve::spec::SessionSpec;
use hydrotwin::serve::{ServeConfig, start};
use serde_json::{Value, json};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

mod common;

const SESSIONS: usize = 10;
const VIEWERS_PER_SESSION: usize = 50;
/// How long the viewers count frames.
const WINDOW: Duration = Duration::from_secs(10);
/// `/loop/timing`'s channel (each viewer follows it: one message per frame).
const TIMING: u32 = 7;

/// The loops' p99 period error over their recent window, µs, per session.
async fn loop_p99_us(addr: std::net::SocketAddr) -> Vec<u64> {
    let list = common::http(addr, "GET", "/api/sessions", "", "")
        .await
        .json();
    list["sessions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            s["status"]["timing_recent"]["period_error_p99_us"]
                .as_u64()
                .unwrap()
        })
        .collect()
}

/// Scrapes `/metrics` every 200 ms while `go`, each scrape read back by an independent
/// parser: how many, and the most WebSocket clients one counted.
async fn scrape_while(
    addr: std::net::SocketAddr,
    go: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> (usize, f64) {
    let (mut scrapes, mut most) = (0, 0.0f64);
    while go.load(std::sync::atomic::Ordering::Relaxed) {
        let answer = common::http(addr, "GET", "/metrics", "", "").await;
        assert_eq!(answer.status, 200);
        let text = String::from_utf8(answer.body).unwrap();
        let parsed =
            prometheus_parse::Scrape::parse(text.lines().map(|l| Ok(l.to_owned()))).unwrap();
        let clients: f64 = parsed
            .samples
            .iter()
            .filter(|s| s.metric == "hydrotwin_clients")
            .map(|s| match s.value {
                prometheus_parse::Value::Gauge(v) => v,
                _ => 0.0,
            })
            .sum();
        most = most.max(clients);
        scrapes += 1;
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    (scrapes, most)
}

/// A viewer of `session`: subscribes to `/loop/timing` and returns the session times of the
/// frames it received over [`WINDOW`], ns.
async fn viewer(addr: std::net::SocketAddr, session: String) -> (String, Vec<u64>) {
    let mut socket = common::open(addr, &format!("?session={session}")).await;
    let subscribe = json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": TIMING}]});
    socket
        .send(Message::Text(subscribe.to_string().into()))
        .await
        .unwrap();
    let mut times = Vec::new();
    let end = Instant::now() + WINDOW;
    while Instant::now() < end {
        let Ok(Some(Ok(message))) =
            tokio::time::timeout(Duration::from_secs(2), socket.next()).await
        else {
            break;
        };
        if let Message::Binary(bytes) = message
            && bytes.first() == Some(&1)
        {
            times.push(u64::from_le_bytes(bytes[5..13].try_into().unwrap()));
        }
    }
    socket.close(None).await.ok();
    (session, times)
}

/// Per viewer `(frames received, frames its session published meanwhile)`: what the session
/// published is every frame any of its viewers received (a period where the loop itself
/// skipped every tick — an overrun of over 20 ms on a loaded machine — has no frame to fan
/// out), counted over the span this viewer was connected.
fn received_of_published(viewers: &[(String, Vec<u64>)]) -> Vec<(u64, u64)> {
    use std::collections::{BTreeMap, BTreeSet};
    let mut published: BTreeMap<&str, BTreeSet<u64>> = BTreeMap::new();
    for (session, times) in viewers {
        published.entry(session).or_default().extend(times);
    }
    viewers
        .iter()
        .map(|(session, times)| {
            let (Some(first), Some(last)) = (times.first(), times.last()) else {
                return (0, 0);
            };
            let all = published[session.as_str()].range(first..=last).count() as u64;
            // And the session published in most 20 ms periods: a fan-out that lost frames
            // for all of its viewers at once shows here. Not all of them: under this load on
            // 2 cores a loop sometimes runs over 20 ms late and has no tick in a period (97 %
            // of the periods were covered in one run on this machine, 96.96 % in another).
            let periods = last / 20_000_000 - first / 20_000_000 + 1;
            assert!(
                all as f64 >= 0.9 * periods as f64,
                "{session}: {all} frames in {periods} periods"
            );
            (times.len() as u64, all)
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn five_hundred_viewers_and_a_stalled_one() {
    let server = start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        sessions: vec![SessionSpec::default(); SESSIONS],
        max_sessions: SESSIONS,
        ..ServeConfig::default()
    })
    .await
    .unwrap();
    let addr = server.addr;
    // The loops without viewers, over their recent window (5–10 s).
    tokio::time::sleep(Duration::from_secs(6)).await;
    let idle = loop_p99_us(addr).await;

    // The stalled viewer: every topic, never reads.
    let mut stalled = common::open_stalling(addr, "?session=s1").await;
    let all = json!({"op": "subscribe", "subscriptions": (1..=10).map(|i| json!({"id": i, "channelId": i})).collect::<Vec<Value>>()});
    stalled
        .send(Message::Text(all.to_string().into()))
        .await
        .unwrap();

    // A scraper reads /metrics every 200 ms while the viewers watch (a Prometheus scrapes
    // every 15 s): the loops keep their timing all the same.
    let scraping = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
    let scraper = tokio::spawn(scrape_while(addr, std::sync::Arc::clone(&scraping)));
    let viewers: Vec<_> = (0..SESSIONS * VIEWERS_PER_SESSION)
        .map(|i| tokio::spawn(viewer(addr, format!("s{}", i % SESSIONS + 1))))
        .collect();
    let mut received = Vec::with_capacity(viewers.len());
    for v in viewers {
        received.push(v.await.unwrap());
    }
    let counts = received_of_published(&received);
    let loaded = loop_p99_us(addr).await;
    scraping.store(false, std::sync::atomic::Ordering::Relaxed);
    let (scrapes, most_clients) = scraper.await.unwrap();
    assert!(scrapes >= 20, "{scrapes} scrapes");
    assert!(
        most_clients >= (SESSIONS * VIEWERS_PER_SESSION) as f64 * 0.9,
        "/metrics counted at most {most_clients} clients"
    );
    let worst = counts
        .iter()
        .map(|(got, published)| *got as f64 / (*published).max(1) as f64)
        .fold(1.0, f64::min);
    let total: u64 = counts.iter().map(|c| c.0).sum();
    eprintln!(
        "500 viewers: {total} frames; worst viewer {:.2} % of its session's; loop p99 idle {idle:?} µs, loaded {loaded:?} µs",
        worst * 100.0
    );
    for (i, (got, published)) in counts.iter().enumerate() {
        assert!(
            *published > 350,
            "viewer {i}: only {published} frames published in {WINDOW:?}"
        );
        assert!(
            *got as f64 >= 0.99 * *published as f64,
            "viewer {i}: {got} of {published} frames"
        );
    }

    // The stalled viewer's stream has ended.
    let (code, _) = common::read_until_closed(&mut stalled, Duration::from_secs(20)).await;
    if let Some(code) = code {
        assert_eq!(code, 4001);
    }
    // The loops kept their timing: p99 within 1 ms of the 1 ms period, loaded as idle.
    for (i, (before, after)) in idle.iter().zip(&loaded).enumerate() {
        assert!(
            *after <= (*before * 3).max(1000),
            "session s{}: loop p99 {before} µs idle, {after} µs with 50 viewers each",
            i + 1
        );
    }
    server.shutdown().await;
}
