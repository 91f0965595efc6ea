//! The console's cost in the browser (issue 22 item 7): the session page's frame rates on
//! SwiftShader (the CPU WebGL2 of headless Chromium, as in the browser tests), with one
//! session open, then with four (four windows of one browser at 1400×900, each the page of its
//! own simulated excavator), in the same run beside each other.
//!
//! Per window over `WINDOW`: the twin's renders per second — the page draws only when
//! something changed, at most at the stream's rate (50 a second), so each window's camera is turned a little every
//! 16 ms (a supervisor orbiting a moving machine): 30 is the goal — and the stream's
//! `/machine/joints` messages per second it plotted. Also one window at rest (nothing to
//! draw). The windows are not throttled as hidden (a control room shows them side by side).
//!
//! `cargo bench -p hydrotwin-tests --bench console` (needs chromium and chromedriver).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "bench code: a panic is the failure report"
)]

#[path = "../../server/tests/common/mod.rs"]
mod common;
#[path = "../tests/browser/harness.rs"]
mod harness;

use harness::Browser;
use hydrotwin::serve::auth::{Role, TokenEntry};
use hydrotwin::serve::{ServeConfig, start};
use serde_json::Value;
use std::net::SocketAddr;
use std::time::Duration;

/// How long each measurement counts.
const WINDOW: Duration = Duration::from_secs(10);
/// Starts the page's counters: the twin's renders and the joints messages plotted.
const START: &str = "(() => { const b = window.__bench = { joints: 0, frames: window.__hydrotwin.twin.frames, at: performance.now() }; \
    const seen = window.__hydrotwin.charts.joints; if (!seen.counted) { const push = seen.push.bind(seen); seen.push = (t, v) => { window.__bench.joints += 1; push(t, v); }; seen.counted = true; } return true; })()";
/// Turns the camera about the machine every 16 ms (something to draw).
const ORBIT: &str = "(() => { const t = window.__hydrotwin.twin; window.__orbit = setInterval(() => { \
    t.camera.position.sub(t.controls.target).applyAxisAngle(t.camera.up, 0.01).add(t.controls.target); t.camera.lookAt(t.controls.target); t.dirty = true; }, 16); return true; })()";
/// Reads them: `[renders/s, joints/s]`.
const READ: &str = "(() => { const b = window.__bench; const s = (performance.now() - b.at) / 1000; \
    return [(window.__hydrotwin.twin.frames - b.frames) / s, b.joints / s]; })()";

fn main() {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
        .block_on(run());
}

async fn open_session(b: &Browser, addr: SocketAddr, session: &str) {
    b.open(addr, &format!("/sessions/{session}")).await;
    b.connected().await;
    b.wait_for(
        "the twin",
        "window.__hydrotwin.twin.loaded && window.__hydrotwin.live.joints.length > 0",
        Duration::from_secs(30),
    )
    .await;
}

/// Measures every window in `handles` over the same [`WINDOW`]: `[renders, joints]/s`.
async fn measure(b: &Browser, handles: &[fantoccini::wd::WindowHandle]) -> Vec<[f64; 2]> {
    for h in handles {
        b.client.switch_to_window(h.clone()).await.unwrap();
        b.eval(START).await;
    }
    tokio::time::sleep(WINDOW).await;
    let mut rates = Vec::new();
    for h in handles {
        b.client.switch_to_window(h.clone()).await.unwrap();
        let v: Value = b.eval(READ).await;
        let n = |k: usize| v[k].as_f64().unwrap_or(f64::NAN);
        rates.push([n(0), n(1)]);
    }
    rates
}

fn row(quality: &str, what: &str, rates: &[[f64; 2]]) {
    let each: Vec<String> = rates.iter().map(|r| format!("{:.1}", r[0])).collect();
    let mean = |k: usize| rates.iter().map(|r| r[k]).sum::<f64>() / rates.len() as f64;
    println!(
        "| {quality} | {what} | {} | {:.1} | {:.1} |",
        each.join(", "),
        mean(0),
        mean(1)
    );
}

/// Starts turning the camera in every window of `handles`.
async fn orbit(b: &Browser, handles: &[fantoccini::wd::WindowHandle]) {
    for h in handles {
        b.client.switch_to_window(h.clone()).await.unwrap();
        b.eval(ORBIT).await;
    }
}

async fn run() {
    let Some(b) = Browser::start_with(&[
        "--disable-renderer-backgrounding",
        "--disable-backgrounding-occluded-windows",
        "--disable-background-timer-throttling",
    ])
    .await
    else {
        eprintln!("skipped: no chromium or chromedriver");
        return;
    };
    let server = start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        tokens: vec![TokenEntry {
            token: "trainer-token".into(),
            role: Role::Trainer,
            name: "tom".into(),
        }],
        ..ServeConfig::default()
    })
    .await
    .unwrap();
    let addr = server.addr;
    for _ in 0..3 {
        let created = common::http(
            addr,
            "POST",
            "/api/sessions",
            "Authorization: Bearer trainer-token\r\n",
            "{}",
        )
        .await;
        assert_eq!(created.status, 201);
    }
    b.viewport(1400, 900).await;
    let first = b.client.window().await.unwrap();
    let mut handles = vec![first];
    for _ in 2..=4 {
        let made = b.client.new_window(true).await.unwrap();
        b.client
            .switch_to_window(made.handle.clone())
            .await
            .unwrap();
        b.viewport(1400, 900).await;
        handles.push(made.handle);
    }
    println!(
        "console on SwiftShader, 1400×900 windows, {} s each:",
        WINDOW.as_secs()
    );
    println!(
        "| twin quality | open | twin renders/s, each window (the last focused) | mean | joints msgs/s plotted |"
    );
    println!("|---|---|---|---|---|");
    for quality in ["high", "low"] {
        // Each window the page of its own session, drawn at `quality`.
        for (k, h) in handles.iter().enumerate() {
            b.client.switch_to_window(h.clone()).await.unwrap();
            b.open(addr, "/").await;
            b.eval(&format!("(() => {{ localStorage.setItem('hydrotwin.twin-quality', '{quality}'); return true; }})()")).await;
            open_session(&b, addr, &format!("s{}", k + 1)).await;
        }
        tokio::time::sleep(Duration::from_secs(2)).await;
        let at_rest = measure(&b, &handles[..1]).await;
        orbit(&b, &handles[..1]).await;
        let one = measure(&b, &handles[..1]).await;
        orbit(&b, &handles[1..]).await;
        tokio::time::sleep(Duration::from_secs(1)).await;
        let four = measure(&b, &handles).await;
        row(quality, "1 session at rest", &at_rest);
        row(quality, "1 session, camera turning", &one);
        row(quality, "4 sessions, cameras turning", &four);
    }
    b.close().await;
    server.shutdown().await;
}
