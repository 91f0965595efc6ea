//! The site on NATS (issue 21 item 6): 50 sessions (five servers of ten simulated excavators,
//! their loops at 100 Hz, streaming at 10 Hz) through a real `nats-server` on loopback to the
//! hub, watched by 200 supervisors' WebSockets there (four per session, each subscribed to
//! the seven state topics, channels 1–7, as the fan-out bench's clients), beside the same 200
//! clients connected straight to the servers with no bus, in the same run.
//!
//! Each criterion iteration is one `/loop/timing` message at one client; its time is the
//! latency from the loop's tick (the message's `unix_time_ns`) to the client's receipt.
//! Printed beside: p50/p99/max of those latencies, and the loops' p99 period error (the
//! worst of the 50 sessions, over their recent window, all of it under the load) without the
//! bus and with it (the ratio should be ~1: the loops never touch the bus).
//!
//! `cargo bench -p hydrotwin --bench site` (needs `nats-server`).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "bench code: a panic is the failure report"
)]

#[path = "../tests/nats/mod.rs"]
mod nats;

use criterion::{Criterion, criterion_group, criterion_main};
use futures_util::{SinkExt, StreamExt};
use hydrotwin::serve::hub::{HubConfig, RunningHub};
use hydrotwin::serve::site::SiteConfig;
use hydrotwin::serve::spec::SessionSpec;
use hydrotwin::serve::{Running, ServeConfig, start};
use serde_json::{Value, json};
use std::net::SocketAddr;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

const SERVERS: usize = 5;
const SESSIONS_PER_SERVER: usize = 10;
const WATCHERS_PER_SESSION: usize = 4;
/// The subscription id clients give `/loop/timing` (channel 7).
const TIMING: u32 = 7;
/// Long enough for the loops' recent timing window to hold only what came after.
const SETTLE: Duration = Duration::from_secs(11);

fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

/// One client of `ws://ADDR/ws?session=ID`: subscribes channels 1–7 and reports the latency
/// of every `/loop/timing` message, ns.
async fn client(addr: SocketAddr, session: String, tx: mpsc::UnboundedSender<u64>) {
    let mut request = format!("ws://{addr}/ws?session={session}")
        .into_client_request()
        .unwrap();
    request.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        "foxglove.websocket.v1".parse().unwrap(),
    );
    let (mut socket, _) = tokio_tungstenite::connect_async(request).await.unwrap();
    let subscriptions: Vec<Value> = (1..=7).map(|i| json!({"id": i, "channelId": i})).collect();
    socket
        .send(Message::Text(
            json!({"op": "subscribe", "subscriptions": subscriptions})
                .to_string()
                .into(),
        ))
        .await
        .unwrap();
    while let Some(Ok(message)) = socket.next().await {
        let Message::Binary(b) = message else {
            continue;
        };
        if b.len() < 13 || b[0] != 1 || u32::from_le_bytes(b[1..5].try_into().unwrap()) != TIMING {
            continue;
        }
        let received = unix_ns();
        let v: Value = serde_json::from_slice(&b[13..]).unwrap();
        let stamp = v["unix_time_ns"].as_u64().unwrap();
        if tx.send(received.saturating_sub(stamp)).is_err() {
            return;
        }
    }
}

/// The clients' latencies as they come.
struct Latencies {
    rx: mpsc::UnboundedReceiver<u64>,
    seen_ns: Vec<u64>,
}

impl Latencies {
    /// Waits for `n` messages; the sum of their latencies.
    async fn take(&mut self, n: u64) -> Duration {
        let mut total = Duration::ZERO;
        for _ in 0..n {
            let latency = self.rx.recv().await.unwrap();
            self.seen_ns.push(latency);
            total += Duration::from_nanos(latency);
        }
        total
    }

    fn report(&mut self, name: &str) -> (f64, f64) {
        let v = &mut self.seen_ns;
        v.sort_unstable();
        let at = |q: f64| v[((v.len() - 1) as f64 * q) as usize] as f64 * 1e-6;
        let (p50, p99) = (at(0.5), at(0.99));
        println!(
            "{name}: tick → client latency over {} messages: p50 {p50:.2} ms, p99 {p99:.2} ms, max {:.2} ms",
            v.len(),
            at(1.0)
        );
        v.clear();
        (p50, p99)
    }
}

/// Four clients per session, each of `(addr, session id)`.
async fn watchers(sessions: &[(SocketAddr, String)]) -> Latencies {
    let (tx, rx) = mpsc::unbounded_channel();
    for (addr, id) in sessions {
        for _ in 0..WATCHERS_PER_SESSION {
            tokio::spawn(client(*addr, id.clone(), tx.clone()));
        }
    }
    let mut latencies = Latencies {
        rx,
        seen_ns: Vec::new(),
    };
    // Everyone connected and receiving.
    latencies.take(2000).await;
    latencies.seen_ns.clear();
    latencies
}

/// A server of ten simulated excavators at 100 Hz, streaming at 10 Hz, joined to `site` if
/// given.
async fn server(site: Option<SiteConfig>) -> Running {
    start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        sessions: vec![SessionSpec::default(); SESSIONS_PER_SERVER],
        max_sessions: SESSIONS_PER_SERVER,
        control_rate_hz: 100.0,
        stream_rate_hz: 10.0,
        site,
        ..ServeConfig::default()
    })
    .await
    .unwrap()
}

/// The worst loop p99 period error of the servers' sessions over their recent window, µs.
fn loops_p99_us(servers: &[Running]) -> f64 {
    servers
        .iter()
        .flat_map(|s| s.state.sessions.read().unwrap().clone())
        .map(|s| {
            s.describe()["status"]["timing_recent"]["period_error_p99_us"]
                .as_f64()
                .unwrap()
        })
        .fold(0.0, f64::max)
}

/// Every session of `servers`, as `(server's address, session id)`.
fn direct(servers: &[Running]) -> Vec<(SocketAddr, String)> {
    servers
        .iter()
        .flat_map(|s| {
            let addr = s.addr;
            s.state
                .sessions
                .read()
                .unwrap()
                .iter()
                .map(move |session| (addr, session.id().to_owned()))
                .collect::<Vec<_>>()
        })
        .collect()
}

/// Waits until the hub lists every session live; each as `(hub's address, hub id)`.
async fn at_hub(hub: &RunningHub) -> Vec<(SocketAddr, String)> {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let listed: Vec<String> = hub.state.with_roster(|r, now| {
            r.sessions(now)
                .into_iter()
                .filter(|s| s["state"] == "live")
                .map(|s| s["id"].as_str().unwrap().to_owned())
                .collect()
        });
        if listed.len() == SERVERS * SESSIONS_PER_SERVER {
            return listed.into_iter().map(|id| (hub.addr, id)).collect();
        }
        assert!(
            Instant::now() < deadline,
            "{} sessions at the hub",
            listed.len()
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

fn site(c: &mut Criterion) {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let mut bus = nats::Bus::new("bench").expect("nats-server is installed");
    bus.start();
    let mut group = c.benchmark_group("site_50_sessions_200_watchers");

    // No bus: 200 clients straight to the servers.
    let (servers, mut straight) = runtime.block_on(async {
        let mut servers = Vec::new();
        for _ in 0..SERVERS {
            servers.push(server(None).await);
        }
        let straight = watchers(&direct(&servers)).await;
        (servers, straight)
    });
    let connected = Instant::now();
    group.bench_function("direct_tick_to_client", |b| {
        b.iter_custom(|n| runtime.block_on(straight.take(n)));
    });
    while connected.elapsed() < SETTLE {
        runtime.block_on(straight.take(500));
    }
    let alone = loops_p99_us(&servers);
    let (direct_p50, direct_p99) = straight.report("direct to the servers (no bus)");
    drop(straight);
    runtime.block_on(async {
        for s in servers {
            s.shutdown().await;
        }
    });

    // The bus: the servers joined, 200 supervisors at the hub.
    let (servers, hub, mut relayed) = runtime.block_on(async {
        let mut servers = Vec::new();
        for i in 0..SERVERS {
            servers
                .push(server(Some(SiteConfig::new(&bus.url(), "bench", &format!("m{i}")))).await);
        }
        let hub = hydrotwin::serve::hub::start(HubConfig {
            bind: "127.0.0.1:0".parse().unwrap(),
            site: SiteConfig::new(&bus.url(), "bench", "hub"),
            ..HubConfig::default()
        })
        .await
        .unwrap();
        let relayed = watchers(&at_hub(&hub).await).await;
        (servers, hub, relayed)
    });
    let connected = Instant::now();
    group.bench_function("hub_relay_tick_to_supervisor", |b| {
        b.iter_custom(|n| runtime.block_on(relayed.take(n)));
    });
    while connected.elapsed() < SETTLE {
        runtime.block_on(relayed.take(500));
    }
    let joined = loops_p99_us(&servers);
    let (hub_p50, hub_p99) = relayed.report("through NATS and the hub");
    group.finish();
    drop(relayed);
    runtime.block_on(async {
        hub.shutdown().await;
        for s in servers {
            s.shutdown().await;
        }
    });
    bus.kill();
    println!(
        "tick → supervisor: hub p50 {hub_p50:.2} ms / p99 {hub_p99:.2} ms, direct p50 {direct_p50:.2} ms / p99 {direct_p99:.2} ms (p99 ratio {:.2})",
        hub_p99 / direct_p99.max(1e-3)
    );
    println!(
        "loops' p99 period error (worst of 50): {alone:.0} µs without the bus, {joined:.0} µs with it and the hub (ratio {:.2})",
        joined / alone.max(1.0)
    );
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(6));
    targets = site
}
criterion_main!(benches);
