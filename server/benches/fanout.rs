//! WebSocket fan-out: 500 `foxglove.websocket.v1` clients on loopback, each subscribed to the
//! seven state topics of the simulated excavator's session (channels 1–7, `/loop/timing`
//! last; the console's tip, true-contact and handle topics are left out): 7 messages a frame,
//! a frame every 17th tick of the 1 kHz loop (58.8 Hz), beside a bare tokio-tungstenite
//! server broadcasting frames of the same shape (7 binary messages of the sizes hydrotwin
//! sent, fed and flushed once a frame, 60 Hz) from a thread to
//! 500 clients, in the same run (issue 25 item 4; the budget: p99 ≤ 20 ms, ≤ 1.3× the bare
//! broadcast).
//!
//! Each criterion iteration is one frame; its time is the latency from the loop's tick (its
//! `unix_time_ns` stamp on `/loop/timing`, the frame's last message) to the moment the last
//! of the 500 clients has it. Printed beside: the per-client latency p50/p99/max, and the
//! loop's p99 period error over its recent window (5–10 s, all of it under the load) with no
//! client and with 500 (the ratio should be ~1: the loop never waits on the network).
//!
//! `cargo bench -p hydrotwin --bench fanout`

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "bench code: a panic is the failure report"
)]

use criterion::{Criterion, criterion_group, criterion_main};
use futures_util::{SinkExt, StreamExt};
use hydrotwin::serve::{Running, ServeConfig, start};
use serde_json::{Value, json};
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};
use tokio::sync::{broadcast, mpsc};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

const CLIENTS: usize = 500;
/// The subscription id clients give `/loop/timing` (channel 7).
const TIMING: u32 = 7;

fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

/// Payload bytes and messages the first client received per subscription (index 1–7), so
/// that the bare broadcast sends messages of hydrotwin's sizes.
static PAYLOAD_BYTES: [AtomicU64; 8] = [const { AtomicU64::new(0) }; 8];
static PAYLOADS: [AtomicU64; 8] = [const { AtomicU64::new(0) }; 8];

/// The mean payload size per subscription 1–7 that the first client received, bytes.
fn mean_payload_bytes() -> [usize; 7] {
    std::array::from_fn(|k| {
        let n = PAYLOADS[k + 1].load(Ordering::Relaxed).max(1);
        (PAYLOAD_BYTES[k + 1].load(Ordering::Relaxed) / n) as usize
    })
}

/// One client: subscribes channels 1–7 as subscriptions 1–7 and reports `(stamp, latency)`
/// for every `/loop/timing` message; the first (`measure`) counts its payloads' sizes.
async fn client(addr: SocketAddr, tx: mpsc::UnboundedSender<(u64, u64)>, measure: bool) {
    let mut request = format!("ws://{addr}/ws").into_client_request().unwrap();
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
        if b.len() < 13 || b[0] != 1 {
            continue;
        }
        let subscription = u32::from_le_bytes(b[1..5].try_into().unwrap());
        if measure && (1..=7).contains(&subscription) {
            PAYLOAD_BYTES[subscription as usize].fetch_add(b.len() as u64 - 13, Ordering::Relaxed);
            PAYLOADS[subscription as usize].fetch_add(1, Ordering::Relaxed);
        }
        if subscription != TIMING {
            continue;
        }
        let received = unix_ns();
        let v: Value = serde_json::from_slice(&b[13..]).unwrap();
        let stamp = v["unix_time_ns"].as_u64().unwrap();
        if tx.send((stamp, received.saturating_sub(stamp))).is_err() {
            return;
        }
    }
}

/// Collects per-client latencies into frames (all `CLIENTS` arrivals of one stamp).
struct Frames {
    rx: mpsc::UnboundedReceiver<(u64, u64)>,
    partial: HashMap<u64, (usize, u64)>,
    per_client_ns: Vec<u64>,
}

impl Frames {
    /// Waits for `n` whole frames; returns the sum of their tick-to-last-client latencies.
    async fn take(&mut self, n: u64) -> Duration {
        let mut done = 0;
        let mut total = Duration::ZERO;
        while done < n {
            let (stamp, latency) = self.rx.recv().await.unwrap();
            self.per_client_ns.push(latency);
            let entry = self.partial.entry(stamp).or_insert((0, 0));
            entry.0 += 1;
            entry.1 = entry.1.max(latency);
            if entry.0 == CLIENTS {
                total += Duration::from_nanos(entry.1);
                self.partial.remove(&stamp);
                done += 1;
            }
        }
        // Frames some client skipped (none expected) are not kept for ever.
        if self.partial.len() > 1000 {
            self.partial.clear();
        }
        total
    }

    fn report(&mut self, name: &str) {
        let v = &mut self.per_client_ns;
        v.sort_unstable();
        let at = |q: f64| v[((v.len() - 1) as f64 * q) as usize] as f64 * 1e-6;
        println!(
            "{name}: per-client latency tick → receive over {} messages: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
            v.len(),
            at(0.5),
            at(0.99),
            at(1.0)
        );
        v.clear();
    }
}

async fn clients(addr: SocketAddr) -> Frames {
    let (tx, rx) = mpsc::unbounded_channel();
    for k in 0..CLIENTS {
        tokio::spawn(client(addr, tx.clone(), k == 0));
    }
    let mut frames = Frames {
        rx,
        partial: HashMap::new(),
        per_client_ns: Vec::new(),
    };
    // Everyone connected and receiving.
    frames.take(20).await;
    frames.per_client_ns.clear();
    frames
}

async fn hydrotwin_server() -> Running {
    start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        ..ServeConfig::default()
    })
    .await
    .unwrap()
}

/// The loop's p99 period error over its recent window (the last 5 to 10 s), µs.
fn loop_p99_us(server: &Running) -> f64 {
    let s = server.state.session("s1").unwrap().describe();
    s["status"]["timing_recent"]["period_error_p99_us"]
        .as_f64()
        .unwrap()
}

/// Long enough for the recent timing window to hold only what came after.
const SETTLE: Duration = Duration::from_secs(11);

/// The baseline: accept, then forward every broadcast frame's messages (fed, one flush a
/// frame, as the server writes them); a thread makes 60 frames a second of seven messages
/// with a 13-byte header and a JSON payload of `payload_bytes` (hydrotwin's sizes), the last
/// stamped.
async fn bare_server(payload_bytes: [usize; 7]) -> (SocketAddr, Arc<AtomicBool>) {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (tx, _) = broadcast::channel::<Arc<Vec<Vec<u8>>>>(64);
    let accept_tx = tx.clone();
    tokio::spawn(async move {
        while let Ok((stream, _)) = listener.accept().await {
            let _ = stream.set_nodelay(true);
            let mut rx = accept_tx.subscribe();
            tokio::spawn(async move {
                let callback = |_: &tokio_tungstenite::tungstenite::handshake::server::Request,
                                mut response: tokio_tungstenite::tungstenite::handshake::server::Response| {
                    response.headers_mut().insert(
                        "Sec-WebSocket-Protocol",
                        "foxglove.websocket.v1".parse().unwrap(),
                    );
                    Ok(response)
                };
                let Ok(ws) = tokio_tungstenite::accept_hdr_async(stream, callback).await else {
                    return;
                };
                let (mut sink, mut source) = ws.split();
                tokio::spawn(async move { while let Some(Ok(_)) = source.next().await {} });
                // A frame's messages are fed, then flushed once, as the server writes them.
                while let Ok(frame) = rx.recv().await {
                    for m in frame.iter() {
                        if sink.feed(Message::Binary(m.clone().into())).await.is_err() {
                            return;
                        }
                    }
                    if sink.flush().await.is_err() {
                        return;
                    }
                }
            });
        }
    });
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    std::thread::spawn(move || {
        let period = Duration::from_secs_f64(1.0 / 60.0);
        let start = Instant::now();
        let mut k = 0u32;
        while !flag.load(Ordering::Relaxed) {
            k += 1;
            let deadline = start + period * k;
            if let Some(wait) = deadline.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
            let stamp = unix_ns();
            let frame: Vec<Vec<u8>> = (1..=7u32)
                .map(|sub| {
                    let head = if sub == TIMING {
                        format!("{{\"unix_time_ns\":{stamp},\"pad\":\"")
                    } else {
                        "{\"pad\":\"".to_owned()
                    };
                    let pad = payload_bytes[sub as usize - 1].saturating_sub(head.len() + 2);
                    let payload = format!("{head}{}\"}}", "x".repeat(pad));
                    let mut m = vec![1u8];
                    m.extend_from_slice(&sub.to_le_bytes());
                    m.extend_from_slice(&u64::from(k).to_le_bytes());
                    m.extend_from_slice(payload.as_bytes());
                    m
                })
                .collect();
            let _ = tx.send(Arc::new(frame));
        }
    });
    (addr, stop)
}

fn fanout(c: &mut Criterion) {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();

    // The loop with nobody watching.
    let idle = runtime.block_on(async {
        let server = hydrotwin_server().await;
        tokio::time::sleep(SETTLE).await;
        let p99 = loop_p99_us(&server);
        server.shutdown().await;
        p99
    });

    let mut group = c.benchmark_group(format!("fanout_{CLIENTS}_clients"));
    let (server, mut frames) = runtime.block_on(async {
        let server = hydrotwin_server().await;
        let frames = clients(server.addr).await;
        (server, frames)
    });
    let connected = Instant::now();
    group.bench_function("hydrotwin_serve_tick_to_last_client", |b| {
        b.iter_custom(|n| runtime.block_on(frames.take(n)));
    });
    // The window must not reach back to before the clients connected.
    while connected.elapsed() < SETTLE {
        runtime.block_on(frames.take(10));
    }
    let loaded = loop_p99_us(&server);
    let realtime = server.state.session("s1").unwrap().describe()["status"]["realtime"] == true;
    frames.report("hydrotwin serve");
    drop(frames);
    runtime.block_on(server.shutdown());

    let sizes = mean_payload_bytes();
    println!(
        "hydrotwin's payloads per subscription 1–7 (the bare broadcast's sizes): {sizes:?} bytes"
    );
    let (addr, stop) = runtime.block_on(bare_server(sizes));
    let mut bare = runtime.block_on(clients(addr));
    group.bench_function("bare_tokio_tungstenite_broadcast", |b| {
        b.iter_custom(|n| runtime.block_on(bare.take(n)));
    });
    bare.report("bare tokio-tungstenite");
    stop.store(true, Ordering::Relaxed);
    group.finish();
    println!(
        "loop p99 period error: {idle:.0} µs with no client, {loaded:.0} µs with {CLIENTS} (ratio {:.2}; loop under SCHED_FIFO: {realtime})",
        loaded / idle.max(1.0)
    );
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(6));
    targets = fanout
}
criterion_main!(benches);
