//! The browser console in a real headless Chromium (Debian's `chromium` and
//! `chromium-driver`), driven through chromedriver with fantoccini, against a real server on
//! 127.0.0.1: the page loads without console errors, the twin renders (screenshot against a
//! golden, with tolerance), live values change, the keyboard drives the simulated machine
//! (checked on the server's stream), the e-stop button halts it, a bad token is refused, a
//! supervisor cannot drive, a fake gamepad (`navigator.getGamepads` replaced) drives it, a
//! trainer starts a session from the overview.
//!
//! Without Chromium or chromedriver the tests fail when `CI` is set and are skipped
//! otherwise. One browser at a time (they share 2 cores with the server's 1 kHz loops).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

#[path = "../../server/tests/common/mod.rs"]
mod common;
#[path = "browser/harness.rs"]
mod harness;
#[path = "../../server/tests/nats/mod.rs"]
mod nats;

use harness::Browser;

use fantoccini::Locator;
use fantoccini::actions::{
    Actions, InputSource, KeyAction, KeyActions, PointerAction, TouchActions,
};
use futures_util::{SinkExt, StreamExt};
use hydrotwin::serve::auth::{Role, TokenEntry};
use hydrotwin::serve::{Running, ServeConfig, start};
use hydrotwin_tests::golden::{self, Tolerance};
use serde_json::{Value, json};
use std::future::Future;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

/// Each test ends by itself within this.
const TEST_LIMIT: Duration = Duration::from_secs(150);
/// Screenshots: SwiftShader renders the same frame run to run; the live pose carries sensor
/// noise, and anti-aliased edges may move by a pixel.
const TWIN_TOLERANCE: Tolerance = Tolerance {
    channel: 32,
    differing_share: 0.01,
};

/// One browser at a time.
static ONE_BROWSER: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

fn token(token: &str, role: Role, name: &str) -> TokenEntry {
    TokenEntry {
        token: token.into(),
        role,
        name: name.into(),
    }
}

/// A server on 127.0.0.1 with one simulated excavator (s1) and a token per role.
async fn server(data: &Path) -> Running {
    start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        tokens: vec![
            token("trainer-token", Role::Trainer, "tom"),
            token("operator-token", Role::Operator, "olivia"),
            token("supervisor-token", Role::Supervisor, "sam"),
        ],
        data_dir: Some(data.to_path_buf()),
        ..ServeConfig::default()
    })
    .await
    .unwrap()
}

fn data_dir(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("browser-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The first message on `topic` of session `session` that `wanted` accepts, from the
/// server's own stream, within `limit`.
async fn until(
    addr: SocketAddr,
    session: &str,
    topic: &str,
    limit: Duration,
    wanted: impl Fn(&Value) -> bool,
) -> Value {
    let mut socket = common::open(addr, &format!("?session={session}")).await;
    let mut channel = None;
    let deadline = Instant::now() + limit;
    while Instant::now() < deadline {
        let Ok(Some(Ok(message))) =
            tokio::time::timeout(Duration::from_secs(5), socket.next()).await
        else {
            break;
        };
        match message {
            Message::Text(text) => {
                let v: Value = serde_json::from_str(&text).unwrap();
                if v["op"] == "advertise" {
                    let id = v["channels"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .find(|c| c["topic"] == topic)
                        .map(|c| c["id"].as_u64().unwrap())
                        .unwrap_or_else(|| panic!("{topic} is not advertised"));
                    channel = Some(id);
                    let subscribe =
                        json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": id}]});
                    socket
                        .send(Message::Text(subscribe.to_string().into()))
                        .await
                        .unwrap();
                }
            }
            Message::Binary(bytes) if channel.is_some() && bytes.first() == Some(&1) => {
                let value: Value = serde_json::from_slice(&bytes[13..]).unwrap();
                if wanted(&value) {
                    return value;
                }
            }
            _ => {}
        }
    }
    panic!("no wanted {topic} message from session {session} within {limit:?}");
}

/// The newest message on `topic` of session `session`, from the server's own stream.
async fn latest(addr: SocketAddr, session: &str, topic: &str) -> Value {
    until(addr, session, topic, Duration::from_secs(10), |_| true).await
}

/// `GET path` on the server as JSON (anonymous: loopback may watch).
async fn get_json(addr: SocketAddr, path: &str) -> Value {
    let answer = common::http(addr, "GET", path, "", "").await;
    assert_eq!(answer.status, 200, "{path}: {}", answer.headers);
    answer.json()
}

fn numbers(v: &Value) -> Vec<f64> {
    v.as_array()
        .map(|a| a.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect())
        .unwrap_or_default()
}

/// The largest joint change between two `/machine/joints` messages, rad.
fn moved(before: &Value, after: &Value) -> f64 {
    numbers(&before["measured_rad"])
        .iter()
        .zip(numbers(&after["measured_rad"]))
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max)
}

/// Runs `body` with one browser and a fresh server, within [`TEST_LIMIT`].
async fn with_browser<F, Fut>(name: &str, body: F)
where
    F: FnOnce(Browser, SocketAddr) -> Fut,
    Fut: Future<Output = Browser>,
{
    let _one = ONE_BROWSER.lock().await;
    let Some(browser) = Browser::start().await else {
        return;
    };
    let data = data_dir(name);
    let server = server(&data).await;
    let addr = server.addr;
    let browser = tokio::time::timeout(TEST_LIMIT, body(browser, addr))
        .await
        .unwrap_or_else(|_| panic!("{name}: not done within {TEST_LIMIT:?}"));
    browser.close().await;
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_console_loads_without_errors_renders_the_twin_and_updates_live() {
    with_browser("loads", |b, addr| async move {
        b.open(addr, "/").await;
        // The overview: a card for the boot session, its state and time updating.
        b.wait_for("the card", "document.querySelector('[data-testid=card-s1]')", Duration::from_secs(10)).await;
        let first = b.text("time-s1").await;
        b.wait_for(
            "the card updates",
            &format!("document.querySelector('[data-testid=time-s1]').textContent !== {first:?}"),
            Duration::from_secs(10),
        )
        .await;
        assert_eq!(b.text("state-s1").await, "disabled");
        assert!(b.text("tip-s1").await.ends_with(" m"), "tip-over margin in m");
        // The session view by its link.
        b.click("card-s1").await;
        b.wait_for("the twin", "window.__hydrotwin.twin && window.__hydrotwin.twin.loaded && window.__hydrotwin.twin.frames > 2", Duration::from_secs(30)).await;
        assert_eq!(b.client.current_url().await.unwrap().path(), "/sessions/s1");
        // Live values change: session time and the joint-angle plot.
        let t0 = b.wait_for("a frame", "window.__hydrotwin.live.timeS", Duration::from_secs(10)).await.as_f64().unwrap();
        b.wait_for("time advances", &format!("window.__hydrotwin.live.timeS > {t0} + 0.5"), Duration::from_secs(10)).await;
        let joints = b.wait_for("joint plot", "window.__hydrotwin.charts.joints.latest().every(Number.isFinite) && window.__hydrotwin.charts.joints.latest()", Duration::from_secs(10)).await;
        assert_eq!(joints.as_array().unwrap().len(), 4, "four joints plotted");
        assert!(b.text("connection").await.starts_with("connected"));
        assert!(b.text("age").await.contains(" ms old"), "{}", b.text("age").await);
        let tip = b.text("gauge-tip").await;
        assert!(tip.ends_with(" m") && !tip.starts_with('—'), "tip-over gauge: {tip}");
        // Posed in the page as the server's scene poses it: every cylinder and four-bar piece
        // where `Model::pose` puts it (scene Z-up → three.js Y-up: (x, y, z) → (x, z, −y)),
        // with the base levelled (the live twin rocks it on its tracks, /machine/tip).
        let machine = hydrotwin::machines::load("excavator-cat215").unwrap();
        let model = hydrotwin::scene::Model::build(&machine);
        let q = [0.4, 0.6, -1.4, -1.1];
        let posed = model.pose(&q);
        let page = b
            .eval(&format!(
                "(() => {{ const t = window.__hydrotwin.twin; t.setBase({{roll_rad: 0, pitch_rad: 0, heave_m: 0}}); t.pose({q:?}); const out = {{}};
                   for (const p of t.pieces) {{ const v = p.node.getWorldPosition(new p.node.position.constructor()); out[p.node.name] = [v.x, v.y, v.z]; }}
                   return out; }})()"
            ))
            .await;
        assert_eq!(page.as_object().unwrap().len(), model.pieces.len(), "every piece is posed: {page}");
        for (piece, pose) in model.pieces.iter().zip(&posed.pieces) {
            let t = pose.translation.vector;
            let seen = numbers(&page[&piece.name]);
            let expected = [t.x, t.z, -t.y];
            let off = seen.iter().zip(expected).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(off < 1e-3, "{}: the page has {seen:?}, the scene {expected:?}", piece.name);
        }
        // The base rocks as /machine/tip says: a roll of 0.05 rad turns the undercarriage
        // about the ground point below C0 (its C0 rises by h_b·(1 − cos) and moves sideways).
        let tilted = b
            .eval("(() => { const t = window.__hydrotwin.twin; t.setBase({roll_rad: 0.05, pitch_rad: 0, heave_m: 0}); const q = t.base.quaternion; const p = t.base.position; const out = [q.x, q.w, p.y, p.z]; t.setBase({roll_rad: 0, pitch_rad: 0, heave_m: 0}); return out; })()")
            .await;
        let [qx, qw, py, pz] = [0, 1, 2, 3].map(|k| tilted[k].as_f64().unwrap());
        let h = machine.undercarriage.base_height_m;
        assert!((qx - 0.025f64.sin()).abs() < 1e-9 && (qw - 0.025f64.cos()).abs() < 1e-9);
        assert!((py + h * 0.05f64.sin()).abs() < 1e-9 && (pz - h * 0.05f64.cos()).abs() < 1e-9, "{tilted}");
        // Issue 22 item 4 (in part): a ground grid of 1 m on the ground's top, axes and the
        // scale's legend.
        let grid = b.eval("(() => { const t = window.__hydrotwin.twin; return [t.grid.cellM, t.grid.top, t.scene.getObjectByName('grid') !== undefined, t.scene.getObjectByName('axes') !== undefined]; })()").await;
        assert_eq!(grid[0], json!(1));
        assert!(grid[1].as_f64().unwrap().abs() < 0.05, "the grid on the ground: {grid}");
        assert_eq!((grid[2].clone(), grid[3].clone()), (json!(true), json!(true)));
        assert!(b.text("twin-scale").await.contains("grid 1 m"));
        // The twin, framed by the iso preset, against the golden.
        b.click("camera-iso").await;
        b.eval("(() => { document.querySelector('.presets').style.visibility = 'hidden'; return true; })()").await;
        tokio::time::sleep(Duration::from_millis(500)).await;
        let twin = b.client.find(Locator::Css("[data-testid=twin]")).await.unwrap();
        let png = twin.screenshot().await.unwrap();
        let (w, h, rgba) = golden::decode(&png).unwrap();
        let machine_yellow = rgba
            .chunks(4)
            .filter(|p| p[0] > 150 && p[1] > 120 && p[2] < 90)
            .count();
        assert!(
            machine_yellow > (w * h / 100) as usize,
            "the machine's paint covers {machine_yellow} of {} pixels",
            w * h
        );
        // The comparison is not blind: the top view does not pass for the iso golden.
        b.eval("(() => { window.__hydrotwin.twin.frame('top'); return true; })()").await;
        tokio::time::sleep(Duration::from_millis(500)).await;
        let top = golden::decode(&twin.screenshot().await.unwrap()).unwrap().2;
        let golden_iso = golden::decode(&std::fs::read(golden::golden_dir().join("browser-twin-iso.png")).unwrap_or_default());
        if let Ok((_, _, iso)) = golden_iso {
            assert!(golden::compare(&top, &iso, TWIN_TOLERANCE).is_err(), "the top view matched the iso golden");
        }
        b.eval("(() => { window.__hydrotwin.twin.frame('iso'); return true; })()").await;
        tokio::time::sleep(Duration::from_millis(500)).await;
        let (w, h, rgba) = golden::decode(&twin.screenshot().await.unwrap()).unwrap();
        golden::check(
            "browser-twin-iso",
            w,
            h,
            &rgba,
            TWIN_TOLERANCE,
            &PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("snapshots"),
        );
        // Issue 22 item 7: on a CPU renderer (SwiftShader here) the twin draws at low quality by
        // default (a quarter of the pixels, no multisampling); the button switches, kept.
        assert_eq!(b.eval("[window.__hydrotwin.twin.quality, window.__hydrotwin.twin.renderer.getPixelRatio()]").await, json!(["low", 0.5]));
        assert_eq!(b.text("twin-quality").await, "low quality");
        b.eval("(() => { document.querySelector('.presets').style.visibility = ''; return true; })()").await;
        b.click("twin-quality").await;
        b.wait_for("high quality", "window.__hydrotwin?.twin?.quality === 'high' && window.__hydrotwin.twin.loaded", Duration::from_secs(20)).await;
        assert_eq!(b.eval("window.__hydrotwin.twin.renderer.getPixelRatio()").await, json!(1));
        assert_eq!(b.text("twin-quality").await, "high quality");
        // Nothing went wrong in the page.
        let errors: Vec<_> = b.log().await.into_iter().filter(|(level, _)| level == "SEVERE").collect();
        assert!(errors.is_empty(), "console errors: {errors:?}");
        b
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_keyboard_drives_the_machine_and_the_e_stop_halts_it() {
    with_browser("keyboard", |b, addr| async move {
        b.open(addr, "/sessions/s1").await;
        b.sign_in("operator-token", "operator").await;
        b.take_the_lease_and_enable().await;
        let lease = b.text("lease").await;
        assert!(lease.contains("held by you"), "{lease}");
        let before = latest(addr, "s1", "/machine/joints").await;
        // Hold the deadman (Space) and reach out (W).
        let keys = KeyActions::new("keyboard".into())
            .then(KeyAction::Down { value: ' ' })
            .then(KeyAction::Down { value: 'w' });
        b.client.perform_actions(keys).await.unwrap();
        b.wait_for(
            "running",
            "window.__hydrotwin.live.safety === 'running'",
            Duration::from_secs(5),
        )
        .await;
        tokio::time::sleep(Duration::from_millis(1500)).await;
        let handle = latest(addr, "s1", "/joystick/state").await;
        let x = numbers(&handle["pose"])[0];
        assert!(
            x > 0.003,
            "the server has the handle reaching out: x = {x} m"
        );
        let after = latest(addr, "s1", "/machine/joints").await;
        assert!(
            moved(&before, &after) > 0.01,
            "the machine moved: {before} → {after}"
        );
        let command = latest(addr, "s1", "/control/command").await;
        assert!(
            numbers(&command["target"])[0].is_finite(),
            "a target while driving"
        );
        // Lower the bucket (F) into the soil: the operator feels (sees) the stiffness rise.
        let free = latest(addr, "s1", "/joystick/stiffness").await;
        let free_z = numbers(&free["stiffness"])[2];
        let keys = KeyActions::new("keyboard".into())
            .then(KeyAction::Up { value: 'w' })
            .then(KeyAction::Down { value: 'f' });
        b.client.perform_actions(keys).await.unwrap();
        // On the server's stream first, then on the page.
        until(
            addr,
            "s1",
            "/joystick/stiffness",
            Duration::from_secs(20),
            |v| numbers(&v["stiffness"])[2] > 2.0 * free_z,
        )
        .await;
        b.wait_for(
            "the page shows the stiffness risen",
            &format!("window.__hydrotwin.charts.stiffness.data[3].some((k) => k > 2 * {free_z})"),
            Duration::from_secs(5),
        )
        .await;
        let gauge = b.text("gauge-stiffness").await;
        assert!(gauge.contains("N/m"), "{gauge}");
        // The e-stop button, with the keys still held.
        b.click("estop").await;
        b.wait_for(
            "e-stopped",
            "window.__hydrotwin.live.safety === 'e_stopped'",
            Duration::from_secs(5),
        )
        .await;
        let status = get_json(addr, "/api/sessions/s1").await;
        assert_eq!(status["status"]["safety"], "e_stopped");
        // The valves are shut: what still moves is the trapped oil giving under the soil's
        // push as it settles (a few mrad), and then nothing.
        let stopped = latest(addr, "s1", "/machine/joints").await;
        tokio::time::sleep(Duration::from_millis(700)).await;
        let settled = latest(addr, "s1", "/machine/joints").await;
        tokio::time::sleep(Duration::from_millis(700)).await;
        let later = latest(addr, "s1", "/machine/joints").await;
        assert!(
            moved(&stopped, &settled) < 0.02,
            "settles: {stopped} → {settled}"
        );
        assert!(
            moved(&settled, &later) < 0.005,
            "halted: {settled} → {later}"
        );
        assert_eq!(b.text("state").await, "e-stopped");
        b.client.release_actions().await.unwrap();
        b
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_bad_token_is_refused_and_a_supervisor_cannot_drive() {
    with_browser("roles", |b, addr| async move {
        b.open(addr, "/sessions/s1").await;
        let field = b.client.find(Locator::Css("[data-testid=token]")).await.unwrap();
        field.send_keys("not-a-token").await.unwrap();
        b.click("sign-in").await;
        let refused = b.wait_for("refused", "document.querySelector('[data-testid=sign-in-error]').textContent", Duration::from_secs(10)).await;
        assert!(refused.as_str().unwrap().starts_with("refused"), "{refused}");
        assert_eq!(b.text("identity").await, "watching (anonymous)");
        // Issue 22 item 6: where the tokens are and what each role may do, by the sign-in.
        b.eval("(() => { document.querySelector('[data-testid=roles-help]').open = true; return true; })()").await;
        let help = b.text("roles-help").await;
        for said in ["tokens.toml", "supervisor", "operator", "trainer", "e-stop", "drive", "acknowledge alarms"] {
            assert!(help.contains(said), "{said}: {help}");
        }
        // A supervisor: the e-stop, but no lease or stick.
        field.clear().await.unwrap();
        b.sign_in("supervisor-token", "supervisor").await;
        b.connected().await;
        assert_eq!(b.eval("document.querySelector('[data-testid=lease-acquire]') === null").await, json!(true));
        assert_eq!(b.eval("document.querySelector('[data-testid=estop]').disabled").await, json!(false));
        // Asking the server anyway is refused there.
        let refusal = b
            .client
            .execute_async(
                "const done = arguments[arguments.length - 1];
                 window.__hydrotwin.stream.call('/session/lease_acquire').then(() => done('granted'), (e) => done(e.message));",
                vec![],
            )
            .await
            .unwrap();
        assert!(refusal.as_str().unwrap().contains("may not"), "{refusal}");
        b.eval("window.__hydrotwin.stream.publishJoystick({pose: [0.004, 0, 0, 0, 0, 0], velocity: [0, 0, 0, 0, 0, 0], deadman: true})").await;
        let said = b.wait_for("the refusal", "document.querySelector('[data-testid=messages]').textContent.includes('may not publish')", Duration::from_secs(5)).await;
        assert_eq!(said, json!(true));
        let handle = latest(addr, "s1", "/joystick/state").await;
        assert_eq!(numbers(&handle["pose"])[0], 0.0, "the supervisor's input did not reach the loop");
        b
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_gamepad_drives_the_machine_and_rumbles() {
    with_browser("gamepad", |b, addr| async move {
        b.open(addr, "/sessions/s1").await;
        b.sign_in("operator-token", "operator").await;
        b.take_the_lease_and_enable().await;
        let before = latest(addr, "s1", "/machine/joints").await;
        // A pad with the left stick pushed forward (reach out) and LB held (deadman).
        b.eval(
            "(() => {
               window.__rumbles = [];
               const pad = { id: 'test pad', index: 0, connected: true, mapping: 'standard', timestamp: 0,
                 axes: [0, -1, 0, 0],
                 buttons: Array.from({ length: 17 }, (_, i) => ({ pressed: i === 4, touched: i === 4, value: i === 4 ? 1 : 0 })),
                 vibrationActuator: { type: 'dual-rumble', playEffect: (kind, p) => { window.__rumbles.push(p); return Promise.resolve('complete'); } } };
               navigator.getGamepads = () => [pad, null, null, null];
               window.dispatchEvent(new Event('gamepadconnected'));
               return true;
             })()",
        )
        .await;
        b.wait_for("running", "window.__hydrotwin.live.safety === 'running'", Duration::from_secs(5)).await;
        let source = b.text("input-source").await;
        assert!(source.contains("gamepad") && source.contains("deadman held"), "{source}");
        tokio::time::sleep(Duration::from_millis(1500)).await;
        let handle = latest(addr, "s1", "/joystick/state").await;
        let x = numbers(&handle["pose"])[0];
        assert!(x > 0.004, "the server has the handle reaching out: x = {x} m");
        let after = latest(addr, "s1", "/machine/joints").await;
        assert!(moved(&before, &after) > 0.01, "the machine moved: {before} → {after}");
        let rumbles = b.eval("window.__rumbles.length").await.as_u64().unwrap();
        assert!(rumbles > 3, "rumble effects played: {rumbles}");
        // Letting go of the deadman halts it.
        b.eval("(() => { const p = navigator.getGamepads()[0]; p.buttons[4] = { pressed: false, touched: false, value: 0 }; return true; })()").await;
        b.wait_for("halted", "window.__hydrotwin.live.safety === 'timed_out'", Duration::from_secs(5)).await;
        b
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_trainer_starts_a_scenario_session_and_injects_a_fault() {
    with_browser("trainer", |b, addr| async move {
        b.open(addr, "/").await;
        b.sign_in("trainer-token", "trainer").await;
        b.wait_for("the form", "document.querySelector('[data-testid=new-start]')", Duration::from_secs(10)).await;
        let chosen = b
            .eval(
                "(() => {
                   const m = document.querySelector('[data-testid=new-machine]');
                   m.value = 'feller-buncher-cat325';
                   m.dispatchEvent(new Event('change'));
                   const s = document.querySelector('[data-testid=new-scenario]');
                   s.value = 'rock-tracking-reflection';
                   return s.value;
                 })()",
            )
            .await;
        assert_eq!(chosen, "rock-tracking-reflection", "the scenario is offered for the feller-buncher");
        let trainee = b.client.find(Locator::Css("[data-testid=new-trainee]")).await.unwrap();
        trainee.send_keys("tina").await.unwrap();
        b.click("new-start").await;
        b.wait_for("the new session", "location.pathname === '/sessions/s2'", Duration::from_secs(15)).await;
        let session = get_json(addr, "/api/sessions/s2").await;
        assert_eq!(session["scenario"], "rock-tracking-reflection");
        assert_eq!(session["machine"], "feller-buncher-cat325");
        assert_eq!(session["trainee"], "tina");
        b.connected().await;
        // The scenario's desired force is on the force chart beside the estimate and the truth.
        let labels = b.eval("window.__hydrotwin.charts.force.plot.series.map((s) => s.label)").await;
        assert!(labels.as_array().unwrap().iter().any(|l| l == "z desired (kN)"), "{labels}");
        b.wait_for("the feller-buncher's twin", "window.__hydrotwin.twin.loaded && window.__hydrotwin.twin.joints.length === 5", Duration::from_secs(30)).await;
        b.click("inject-fault").await;
        let said = b.wait_for("the fault", "document.querySelector('[data-testid=messages]').textContent.includes('/session/inject_fault')", Duration::from_secs(5)).await;
        assert_eq!(said, json!(true));
        let messages = b.text("messages").await;
        assert!(!messages.contains("may not"), "{messages}");
        // Issue 22 item 4 (in part): the camera frames the machine from outside every obstacle,
        // with a clear line of sight (tree-cutting's iso view was inside the tree).
        let started = common::http(addr, "POST", "/api/sessions", "Authorization: Bearer trainer-token\r\n", r#"{"machine": "feller-buncher-cat325", "scenario": "tree-cutting"}"#).await;
        assert_eq!(started.status, 201, "{}", String::from_utf8_lossy(&started.body));
        let trees = started.json()["id"].as_str().unwrap().to_owned();
        b.open(addr, &format!("/sessions/{trees}")).await;
        b.wait_for("the tree-cutting twin", "window.__hydrotwin.twin && window.__hydrotwin.twin.loaded", Duration::from_secs(30)).await;
        for preset in ["iso", "side"] {
            let seen = b
                .eval(&format!(
                    "(() => {{ const t = window.__hydrotwin.twin; t.frame('{preset}'); const boxes = t.obstacles();
                       const eye = t.camera.position.clone(); const target = t.controls.target.clone();
                       const ray = new eye.constructor(); const dir = target.clone().sub(eye); const length = dir.length(); dir.normalize();
                       const blocked = boxes.some((b) => {{ if (b.containsPoint(target)) return false; for (let s = 0.05; s < 0.95; s += 0.05) {{ if (b.containsPoint(eye.clone().addScaledVector(dir, s * length))) return true; }} return false; }});
                       return [boxes.length, boxes.some((b) => b.containsPoint(eye)), blocked]; }})()"
                ))
                .await;
            assert!(seen[0].as_u64().unwrap() > 0, "the world has obstacles: {seen}");
            assert_eq!((seen[1].clone(), seen[2].clone()), (json!(false), json!(false)), "{preset}: inside an obstacle, or blocked: {seen}");
        }
        b.open(addr, "/sessions/s2").await;
        b.connected().await;
        // Issue 22 item 2: the event log says it in words, the raw request one click away.
        b.wait_for("the event log", "document.querySelector('[data-testid=events]').textContent.includes('called the service inject a fault')", Duration::from_secs(10)).await;
        b.wait_for(
            "the start in words",
            "document.querySelector('[data-testid=events]').textContent.includes('started s2: rock-tracking-reflection, feller-buncher-cat325')",
            Duration::from_secs(10),
        )
        .await;
        let raw = b.eval("(() => { const d = document.querySelector('[data-testid=events] details'); return d ? d.querySelector('code').textContent : ''; })()").await;
        assert!(raw.as_str().unwrap().starts_with('{'), "the raw request: {raw}");
        // Newest first; filtered by kind.
        let first = b.eval("document.querySelector('[data-testid=events] tr.event td:nth-child(3)').textContent").await;
        assert!(first.as_str().unwrap().contains("inject a fault"), "newest first: {first}");
        b.eval("(() => { const k = document.querySelector('[data-testid=events-kind]'); k.value = 'session'; k.dispatchEvent(new Event('change')); return true; })()").await;
        let kinds = b.eval("[...document.querySelectorAll('[data-testid=events] tr.event')].map((r) => r.className)").await;
        assert!(
            !kinds.as_array().unwrap().is_empty() && kinds.as_array().unwrap().iter().all(|c| c.as_str().unwrap().contains("session")),
            "{kinds}"
        );
        b
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_trainer_replays_a_recording_with_the_timeline() {
    with_browser("replay", |b, addr| async move {
        // A 10 s session, ended: its recording is catalogued. The stiffness band as set,
        // which the recording carries with the stiffness, read before it ends.
        let band = std::sync::Arc::new(std::sync::Mutex::new(Value::Null));
        let seen = std::sync::Arc::clone(&band);
        let recording = recorded(addr, "{}", Duration::from_secs(10), |id| async move {
            *seen.lock().unwrap() = latest(addr, &id, "/joystick/stiffness").await["band"].clone();
        })
        .await;
        let band = band.lock().unwrap().clone();
        assert_eq!(band.as_array().map(Vec::len), Some(6), "{band}");
        b.open(addr, "/").await;
        b.sign_in("trainer-token", "trainer").await;
        b.open(addr, &format!("/recordings/{recording}")).await;
        b.wait_for("the timeline", "Number(document.querySelector('[data-testid=replay-scrubber]')?.max) > 2", Duration::from_secs(20)).await;
        b.wait_for("frames", "window.__hydrotwin.live.joints.length === 4", Duration::from_secs(10)).await;
        // The stiffness gauge as it was: on the recorded band (a replay has no parameters).
        let flat = |v: &Value| v.as_array().unwrap().iter().flat_map(numbers).collect::<Vec<f64>>();
        let replayed = b.wait_for("the band", "window.__hydrotwin.live.bands", Duration::from_secs(5)).await;
        assert_eq!(flat(&replayed), flat(&band));
        let gauge = b.wait_for("the stiffness gauge", "(() => { const t = document.querySelector('[data-testid=gauge-stiffness]').textContent; return t.includes('%') && t; })()", Duration::from_secs(5)).await;
        assert!(!gauge.as_str().unwrap().contains("(0 %"), "the replay's stiffness gauge: {gauge}");
        let replay = get_json(addr, "/api/sessions").await["sessions"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["backend"] == "replay")
            .expect("a replay session")["id"]
            .as_str()
            .unwrap()
            .to_owned();
        // Pause, seek, speed: each reaches the server.
        b.wait_for("playing", "document.querySelector('[data-testid=replay-play]').textContent === 'Pause'", Duration::from_secs(5)).await;
        // Clicked from the page: a WebDriver click on this busy page can take seconds to be
        // dispatched, longer than is left of the recording.
        b.eval("(() => { document.querySelector('[data-testid=replay-play]').click(); return true; })()").await;
        b.wait_for("paused", "document.querySelector('[data-testid=replay-play]').textContent === 'Play'", Duration::from_secs(5)).await;
        assert_eq!(get_json(addr, &format!("/api/sessions/{replay}")).await["status"]["replay"], "paused");
        b.eval(
            "(() => { const s = document.querySelector('[data-testid=replay-scrubber]'); s.value = '1.5'; s.dispatchEvent(new Event('input')); s.dispatchEvent(new Event('change')); return true; })()",
        )
        .await;
        b.wait_for("seeked", "document.querySelector('[data-testid=replay-time]').textContent.startsWith('1.5 s')", Duration::from_secs(5)).await;
        let t = get_json(addr, &format!("/api/sessions/{replay}")).await["status"]["time_s"].as_f64().unwrap();
        assert!((t - 1.5).abs() < 0.05, "the replay is at {t} s");
        b.eval("(() => { const s = document.querySelector('[data-testid=replay-speed]'); s.value = '2'; s.dispatchEvent(new Event('change')); return true; })()").await;
        b.wait_for("speed", "document.querySelector('[data-testid=replay-time]').textContent.endsWith('2×')", Duration::from_secs(5)).await;
        // Leaving the page ends the replay it started.
        b.client.goto(&format!("http://{addr}/")).await.unwrap();
        let deadline = Instant::now() + Duration::from_secs(10);
        while get_json(addr, "/api/sessions").await["sessions"].as_array().unwrap().iter().any(|s| s["id"] == replay.as_str()) {
            assert!(Instant::now() < deadline, "the replay {replay} still runs");
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
        b
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_page_shows_stale_data_and_reconnects_to_a_restarted_server() {
    let _one = ONE_BROWSER.lock().await;
    let Some(b) = Browser::start().await else {
        return;
    };
    let data = data_dir("reconnect");
    let first = server(&data).await;
    let addr = first.addr;
    let run = async {
        b.open(addr, "/sessions/s1").await;
        b.wait_for(
            "live",
            "window.__hydrotwin.live && window.__hydrotwin.live.timeS > 1",
            Duration::from_secs(30),
        )
        .await;
        first.shutdown().await;
        b.wait_for("disconnected", "document.querySelector('[data-testid=connection]').textContent.startsWith('disconnected')", Duration::from_secs(10)).await;
        let stale = b
            .wait_for(
                "stale",
                "document.querySelector('[data-testid=state]').textContent.startsWith('stale')",
                Duration::from_secs(5),
            )
            .await;
        assert_eq!(stale, json!(true));
        assert!(
            b.text("age").await.contains("STALE"),
            "{}",
            b.text("age").await
        );
        // The same address again: the page reconnects by itself and the data is fresh.
        let second = start(ServeConfig {
            bind: addr,
            data_dir: Some(data.clone()),
            ..ServeConfig::default()
        })
        .await
        .unwrap();
        b.wait_for(
            "reconnected",
            "document.querySelector('[data-testid=connection]').textContent === 'connected'",
            Duration::from_secs(20),
        )
        .await;
        b.wait_for(
            "fresh",
            "!document.querySelector('[data-testid=age]').textContent.includes('STALE')",
            Duration::from_secs(5),
        )
        .await;
        let state = b.text("state").await;
        assert_eq!(state, "disabled", "a fresh state after the restart");
        second.shutdown().await;
    };
    tokio::time::timeout(TEST_LIMIT, run)
        .await
        .expect("not done in time");
    b.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_fingers_drive_with_the_on_screen_stick_and_deadman() {
    with_browser("touch", |b, addr| async move {
        b.open(addr, "/sessions/s1").await;
        b.sign_in("operator-token", "operator").await;
        b.take_the_lease_and_enable().await;
        b.eval("(() => { document.querySelector('[data-testid=deadman]').scrollIntoView({block: 'center'}); return true; })()").await;
        let before = latest(addr, "s1", "/machine/joints").await;
        let deadman = b.client.find(Locator::Css("[data-testid=deadman]")).await.unwrap();
        let stick = b.client.find(Locator::Css("[data-testid=stick-left]")).await.unwrap();
        // One finger holds the deadman, the other pushes the left stick up (reach out).
        let hold = TouchActions::new("hold".into())
            .then(PointerAction::MoveToElement { element: deadman, duration: None, x: 0.0, y: 0.0 })
            .then(PointerAction::Down { button: 0 })
            .then(PointerAction::Pause { duration: Duration::from_millis(10) });
        let push = TouchActions::new("push".into())
            .then(PointerAction::MoveToElement { element: stick, duration: None, x: 0.0, y: 0.0 })
            .then(PointerAction::Down { button: 0 })
            .then(PointerAction::MoveBy { duration: Some(Duration::from_millis(200)), x: 0.0, y: -45.0 });
        b.client.perform_actions(Actions::from(hold).and(push)).await.unwrap();
        b.wait_for("running", "window.__hydrotwin.live.safety === 'running'", Duration::from_secs(5)).await;
        let source = b.text("input-source").await;
        assert!(source.starts_with("virtual stick") && source.contains("deadman held"), "{source}");
        tokio::time::sleep(Duration::from_millis(1500)).await;
        let handle = latest(addr, "s1", "/joystick/state").await;
        let x = numbers(&handle["pose"])[0];
        assert!(x > 0.0025, "the server has the handle reaching out: x = {x} m");
        let after = latest(addr, "s1", "/machine/joints").await;
        assert!(moved(&before, &after) > 0.01, "the machine moved: {before} → {after}");
        // Lifting the fingers re-centres the stick and releases the deadman.
        b.client.release_actions().await.unwrap();
        b.wait_for("halted", "window.__hydrotwin.live.safety === 'timed_out'", Duration::from_secs(5)).await;
        let centred = until(addr, "s1", "/joystick/state", Duration::from_secs(5), |v| numbers(&v["pose"])[0] == 0.0).await;
        assert_eq!(numbers(&centred["pose"])[0], 0.0);
        b
    })
    .await;
}

/// Issue 21 item 4: a supervisor at the site hub (a real `nats-server` on loopback, a server
/// joined to it, the hub) sees the site's session live with its server, stops it with the
/// card's E-STOP over the bus (the alert appears in the banner, the machine's own server says
/// e-stopped), and watches its page, the telemetry relayed by the hub.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_supervisor_at_the_hub_sees_the_site_and_stops_a_machine_over_the_bus() {
    use hydrotwin::serve::hub::{self, HubConfig};
    use hydrotwin::serve::site::SiteConfig;
    let _one = ONE_BROWSER.lock().await;
    let Some(mut bus) = nats::Bus::new("browser-hub") else {
        return;
    };
    bus.start();
    let Some(b) = Browser::start().await else {
        return;
    };
    let data = data_dir("hub");
    let server = start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        data_dir: Some(data.clone()),
        site: Some(SiteConfig::new(&bus.url(), "yard", "alpha")),
        ..ServeConfig::default()
    })
    .await
    .unwrap();
    let hub = hub::start(HubConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        site: SiteConfig::new(&bus.url(), "yard", "hub"),
        tokens: vec![token("supervisor-token", Role::Supervisor, "sam")],
        ..HubConfig::default()
    })
    .await
    .unwrap();
    let body = async {
        b.open(hub.addr, "/").await;
        b.wait_for(
            "the site's card",
            "document.querySelector('[data-testid=\"card-alpha.s1\"]')",
            Duration::from_secs(15),
        )
        .await;
        assert_eq!(b.text("server-alpha.s1").await, "alpha");
        assert!(
            b.text("state-alpha.s1").await.starts_with("disabled"),
            "{}",
            b.text("state-alpha.s1").await
        );
        assert!(
            b.eval("document.querySelector('[data-testid=\"estop-alpha.s1\"]').disabled")
                .await
                == json!(true),
            "an anonymous watcher cannot stop"
        );
        b.sign_in("supervisor-token", "supervisor").await;
        b.wait_for(
            "the card again",
            "document.querySelector('[data-testid=\"estop-alpha.s1\"]')?.disabled === false",
            Duration::from_secs(10),
        )
        .await;
        b.click("estop-alpha.s1").await;
        b.wait_for(
            "acknowledged",
            "document.querySelector('[data-testid=said]').textContent.includes('acknowledged')",
            Duration::from_secs(5),
        )
        .await;
        b.wait_for(
            "the alert in the banner",
            "document.querySelector('[role=alert] [data-testid=\"alarm-e_stopped-alpha.s1\"]')",
            Duration::from_secs(5),
        )
        .await;
        let own = get_json(server.addr, "/api/sessions").await;
        assert_eq!(
            own["sessions"][0]["status"]["safety"], "e_stopped",
            "the machine's own server"
        );
        // The session's page at the hub: the relayed stream, the twin, the state.
        b.click("card-alpha.s1").await;
        b.wait_for(
            "relayed frames",
            "window.__hydrotwin.live && window.__hydrotwin.live.timeS > 0",
            Duration::from_secs(15),
        )
        .await;
        let t0 = b
            .eval("window.__hydrotwin.live.timeS")
            .await
            .as_f64()
            .unwrap();
        b.wait_for(
            "time advances",
            &format!("window.__hydrotwin.live.timeS > {t0} + 0.5"),
            Duration::from_secs(10),
        )
        .await;
        b.wait_for(
            "the twin",
            "window.__hydrotwin.twin && window.__hydrotwin.twin.loaded",
            Duration::from_secs(30),
        )
        .await;
        b.wait_for(
            "e-stopped",
            "document.querySelector('[data-testid=state]').textContent.startsWith('e-stopped')",
            Duration::from_secs(5),
        )
        .await;
        assert!(b.text("at-hub").await.contains("Server alpha"));
        let errors: Vec<_> = b
            .log()
            .await
            .into_iter()
            .filter(|(level, _)| level == "SEVERE")
            .collect();
        assert!(errors.is_empty(), "console errors: {errors:?}");
    };
    tokio::time::timeout(TEST_LIMIT, body)
        .await
        .expect("done within the test's limit");
    b.close().await;
    hub.shutdown().await;
    server.shutdown().await;
}

/// Issue 22 item 1: the alarm banner (`role="alert"`) on every page lists the server's active
/// alarms; an e-stop appears with its session, cause and time, a supervisor acknowledges it
/// (logged), and it clears when the machine is reset. The certificate's state is an alarm
/// when the gains break it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn alarms_appear_are_acknowledged_and_clear() {
    with_browser("alarms", |b, addr| async move {
        b.open(addr, "/sessions/s1").await;
        b.sign_in("supervisor-token", "supervisor").await;
        b.connected().await;
        let margin = get_json(addr, "/api/sessions/s1").await["stability_margin"].as_f64().unwrap();
        let uncertified = "document.querySelector('[role=alert] [data-testid=\"alarm-stability_uncertified-s1\"]') !== null";
        assert_eq!(
            b.wait_for("the banner", "document.querySelector('[data-testid=alarms]') !== null", Duration::from_secs(5)).await,
            json!(true)
        );
        tokio::time::sleep(Duration::from_millis(1500)).await;
        assert_eq!(b.eval(uncertified).await, json!(margin < 0.0), "stability margin {margin}");
        assert_eq!(
            b.eval("document.querySelector('[data-testid=\"alarm-e_stopped-s1\"]') === null").await,
            json!(true)
        );
        // E-STOP by its keyboard shortcut (Esc, on the button): the alarm appears, with its
        // cause and a link to the session.
        assert!(b.text("estop").await.contains("Esc"), "the shortcut is on the button");
        b.client.find(Locator::Css("body")).await.unwrap().send_keys("\u{e00c}").await.unwrap();
        b.wait_for("the e-stop alarm", "document.querySelector('[role=alert] [data-testid=\"alarm-e_stopped-s1\"]') !== null", Duration::from_secs(5)).await;
        let text = b.text("alarm-e_stopped-s1").await;
        assert!(text.contains("E-STOPPED") && text.contains("s1") && text.contains("since"), "{text}");
        // Acknowledged by the supervisor: muted, named, logged.
        b.click("ack-e_stopped-s1").await;
        b.wait_for("acknowledged", "document.querySelector('[data-testid=\"alarm-e_stopped-s1\"]').textContent.includes('acknowledged by sam')", Duration::from_secs(5)).await;
        let events = hydrotwin_tests_events(addr).await;
        assert!(
            events.iter().any(|e| e["action"] == "POST /api/alarms/ack" && e["outcome"] == "ok: acknowledged" && e["detail"] == "e_stopped"),
            "{events:?}"
        );
        b.wait_for(
            "the acknowledgement in the event log",
            "document.querySelector('[data-testid=events]').textContent.includes('acknowledged the alarm e stopped')",
            Duration::from_secs(5),
        )
        .await;
        // The operator resets the machine: the alarm clears, on this page and the overview.
        let (mut socket, ids) = common::open_services(addr, Some("operator-token")).await;
        assert_eq!(common::call_service(&mut socket, ids["/session/lease_acquire"], 1).await["ok"], true);
        assert_eq!(common::call_service(&mut socket, ids["/session/reset"], 2).await["ok"], true);
        b.wait_for("cleared", "document.querySelector('[data-testid=\"alarm-e_stopped-s1\"]') === null", Duration::from_secs(5)).await;
        b.open(addr, "/").await;
        tokio::time::sleep(Duration::from_millis(1500)).await;
        assert_eq!(b.eval("document.querySelector('[data-testid=\"alarm-e_stopped-s1\"]') === null").await, json!(true));
        assert_eq!(b.eval(uncertified).await, json!(margin < 0.0));
        let errors: Vec<_> = b.log().await.into_iter().filter(|(level, _)| level == "SEVERE").collect();
        assert!(errors.is_empty(), "console errors: {errors:?}");
        b
    })
    .await;
}

/// The server's event log, as a supervisor reads it.
async fn hydrotwin_tests_events(addr: SocketAddr) -> Vec<Value> {
    let answer = common::http(
        addr,
        "GET",
        "/api/events?limit=1000",
        "Authorization: Bearer supervisor-token\r\n",
        "",
    )
    .await;
    assert_eq!(answer.status, 200);
    answer.json()["events"]
        .as_array()
        .cloned()
        .unwrap_or_default()
}

/// Issue 22 item 5: every gauge says what it measures and what good is (tooltip and legend),
/// coloured by its thresholds; the stability margin gives the certificate's numbers; the
/// overview's margins are judged and explained too.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn gauges_say_what_they_measure_and_what_good_is() {
    with_browser("gauges", |b, addr| async move {
        b.open(addr, "/").await;
        b.wait_for("the card", "document.querySelector('[data-testid=card-s1]')", Duration::from_secs(10)).await;
        let session = get_json(addr, "/api/sessions/s1").await;
        let margin = session["stability_margin"].as_f64().unwrap();
        let expected = if margin >= 0.1 { "good" } else if margin >= 0.0 { "warn" } else { "bad" };
        let row = b.eval("(() => { const r = document.querySelector('[data-testid=stability-s1]').parentElement; return [r.dataset.level, r.title]; })()").await;
        assert_eq!(row[0], expected, "{row}");
        assert!(row[1].as_str().unwrap().contains("(4.14)"), "{row}");
        b.open(addr, "/sessions/s1").await;
        b.connected().await;
        for testid in ["gauge-stiffness", "gauge-force", "gauge-tip", "gauge-stability", "gauge-timing"] {
            let (legend, title) = (
                b.text(&format!("{testid}-legend")).await,
                b.eval(&format!("document.querySelector('[data-testid={testid}-gauge]').title")).await,
            );
            assert!(legend.len() > 40 && title == json!(legend), "{testid}: {legend} / {title}");
        }
        for testid in ["gauge-force", "gauge-tip", "gauge-stability", "gauge-timing"] {
            assert!(b.text(&format!("{testid}-legend")).await.contains("Good:"), "{testid} says what good is");
        }
        // The machine at home: far from tipping, no contact.
        b.wait_for("the tip-over gauge judged", "document.querySelector('[data-testid=gauge-tip-gauge]').dataset.level === 'good'", Duration::from_secs(10)).await;
        b.wait_for("the force gauge judged", "document.querySelector('[data-testid=gauge-force-gauge]').dataset.level === 'good'", Duration::from_secs(10)).await;
        // The stability margin with the certificate's numbers, judged by its sign.
        let text = b.wait_for("the certificate's numbers", "(() => { const t = document.querySelector('[data-testid=gauge-stability]').textContent; return t.includes('certified') && t; })()", Duration::from_secs(10)).await;
        assert!(text.as_str().unwrap().contains(&format!("{:.0} % headroom", 100.0 * margin)), "{text}");
        assert_eq!(b.eval("document.querySelector('[data-testid=gauge-stability-gauge]').dataset.level").await, json!(expected));
        // Issue 22 item 7: a machine at rest (its readings only sensor noise) is not drawn
        // again, though its stream goes on at 50 Hz.
        let counts = "[window.__hydrotwin.twin.frames, window.__hydrotwin.charts.joints.data[0].length]";
        let before = numbers(&b.eval(counts).await);
        tokio::time::sleep(Duration::from_secs(2)).await;
        let after = numbers(&b.eval(counts).await);
        assert!(after[1] - before[1] > 50.0, "the stream goes on: {before:?} → {after:?}");
        assert!(after[0] - before[0] <= 2.0, "renders at rest: {before:?} → {after:?}");
        // Nor does it ask for animation frames: one is asked for only when something changed.
        b.wait_for("no frame asked for", "window.__hydrotwin.twin.animation === 0", Duration::from_secs(2)).await;
        // Issue 22 item 4 (in part): dark by default, a light theme a click away, kept.
        assert_eq!(b.eval("document.documentElement.dataset.theme").await, json!("dark"));
        b.click("theme").await;
        assert_eq!(b.eval("document.documentElement.dataset.theme").await, json!("light"));
        b.open(addr, "/").await;
        assert_eq!(b.eval("document.documentElement.dataset.theme").await, json!("light"), "the choice is kept");
        b.click("theme").await;
        b
    })
    .await;
}

/// Issue 22 item 4: the overview is a control-room grid that fits 16 sessions on one
/// 1920×1080 screen, and a supervisor tells from it alone which need attention and why: the
/// e-stopped machine's tile is red and says so, the quiet ones say "no alarms"; against a
/// golden (the session clocks masked: they tick).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sixteen_sessions_fit_one_screen_and_those_needing_attention_say_why() {
    with_browser("overview16", |b, addr| async move {
        let trainer = "Authorization: Bearer trainer-token\r\n";
        for k in 2..=16 {
            let spec = if k % 4 == 0 { r#"{"machine": "feller-buncher-cat325", "scenario": "tree-cutting"}"# } else { "{}" };
            let created = common::http(addr, "POST", "/api/sessions", trainer, spec).await;
            assert_eq!(created.status, 201, "{}", String::from_utf8_lossy(&created.body));
        }
        let (mut socket, ids) = common::open_services_at(addr, "?token=supervisor-token&session=s3").await;
        assert_eq!(common::call_service(&mut socket, ids["/session/estop"], 1).await["ok"], true);
        b.viewport(1920, 1080).await;
        b.open(addr, "/").await;
        b.wait_for("16 tiles", "document.querySelectorAll('.cards > .card').length === 16", Duration::from_secs(20)).await;
        b.wait_for("s3 red", "document.querySelector('[data-testid=card-s3]').dataset.attention === 'bad'", Duration::from_secs(10)).await;
        let s3 = b.text("card-alarms-s3").await;
        assert!(s3.contains("E-STOPPED: e-stopped"), "{s3}");
        // Every tile on the one screen.
        let fits = b
            .eval("(() => { const w = innerWidth, h = innerHeight; return [w, h, [...document.querySelectorAll('.cards > .card')].filter((c) => { const r = c.getBoundingClientRect(); return !(r.top >= 0 && r.left >= 0 && r.bottom <= h && r.right <= w); }).map((c) => c.dataset.testid)]; })()")
            .await;
        assert_eq!((fits[0].clone(), fits[1].clone()), (json!(1920), json!(1080)));
        assert_eq!(fits[2], json!([]), "tiles off the 1920×1080 screen: {fits}");
        // The summary and each tile agree with the server's alarms.
        let alarms = get_json(addr, "/api/alarms").await["alarms"].as_array().unwrap().clone();
        let needing: std::collections::BTreeSet<&str> = alarms.iter().map(|a| a["session"].as_str().unwrap()).collect();
        let summary = b.text("attention").await;
        assert!(summary.starts_with("16 · ") && summary.contains(&format!("{} need", needing.len())), "{summary} for {needing:?}");
        for k in 1..=16 {
            let id = format!("s{k}");
            let words = b.text(&format!("card-alarms-{id}")).await;
            assert_eq!(words == "no alarms", !needing.contains(id.as_str()), "{id}: {words}");
        }
        // Against the golden, once every thumbnail is in.
        b.wait_for(
            "the thumbnails",
            "[...document.querySelectorAll('.cards .thumbnail')].every((i) => i.complete && i.naturalWidth > 0)",
            Duration::from_secs(60),
        )
        .await;
        b.eval("(() => { for (const e of document.querySelectorAll('[data-testid^=time-]')) e.style.visibility = 'hidden'; return true; })()").await;
        let cards = b.client.find(Locator::Css("[data-testid=cards]")).await.unwrap();
        let (w, h, rgba) = golden::decode(&cards.screenshot().await.unwrap()).unwrap();
        golden::check("browser-overview-16", w, h, &rgba, TWIN_TOLERANCE, &PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("snapshots"));
        let errors: Vec<_> = b.log().await.into_iter().filter(|(level, _)| level == "SEVERE").collect();
        assert!(errors.is_empty(), "console errors: {errors:?}");
        b
    })
    .await;
}

/// The angle of each of the twin's joints (rad, from its Rz(θ) quaternion) and of the
/// reading the live timeline shows, or `null`.
const TWIN_AND_VIEWED: &str = "(() => { const t = window.__hydrotwin.twin; const v = window.__hydrotwin.history.viewing(); \
    return [t.joints.map((j) => 2 * Math.atan2(j.quaternion.z, j.quaternion.w)), v && v.reading.joints, v && v.timeS, window.__hydrotwin.live.joints]; })()";

/// Issue 22 item 4: the session page at 1400×900 has the twin, the gauges and every plot above
/// the fold; its two dividers resize the panes (keys and pointer) and the sizes are kept;
/// the live timeline scrubs back (the twin and the plots as they were, the e-stop and the
/// state still live) and returns to live.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_session_page_fits_the_fold_resizes_and_scrubs_back_through_the_last_minutes() {
    with_browser("layout", |b, addr| async move {
        b.viewport(1400, 900).await;
        b.open(addr, "/sessions/s1").await;
        b.sign_in("operator-token", "operator").await;
        b.take_the_lease_and_enable().await;
        let below = "(() => { const h = innerHeight; const parts = { twin: document.querySelector('[data-testid=twin]'), \
            gauges: document.querySelector('[data-testid=gauge-timing-gauge]'), estop: document.querySelector('[data-testid=estop]') }; \
            document.querySelectorAll('.plots .chart').forEach((c, k) => { parts[`chart${k}`] = c; }); \
            return [h, Object.keys(parts).length, Object.entries(parts).filter(([, e]) => e.getBoundingClientRect().bottom > h).map(([n]) => n)]; })()";
        let fold = b.eval(below).await;
        assert_eq!(fold[0], json!(900));
        assert_eq!(fold[1], json!(8), "twin, gauges, e-stop and five plots: {fold}");
        assert_eq!(fold[2], json!([]), "below the fold at 1400×900: {fold}");
        // Plot titles on one line.
        let titles = b.eval("[...document.querySelectorAll('.chart .u-title')].map((t) => t.getBoundingClientRect().height)").await;
        assert!(numbers(&titles).iter().all(|h| *h < 20.0), "titles wrap: {titles}");
        // The twin's divider by keys: five steps of 10 px down.
        let height = "document.querySelector('[data-testid=twin]').getBoundingClientRect().height";
        let before = b.eval(height).await.as_f64().unwrap();
        let split = b.client.find(Locator::Css("[data-testid=split-twin]")).await.unwrap();
        for _ in 0..5 {
            split.send_keys("\u{e015}").await.unwrap();
        }
        let after = b.eval(height).await.as_f64().unwrap();
        assert!((after - before - 50.0).abs() < 1.5, "the twin {before} → {after} px");
        // The side's divider by the pointer: 100 px to the left widens the side.
        let width = "document.querySelector('[data-testid=side]').getBoundingClientRect().width";
        let side_before = b.eval(width).await.as_f64().unwrap();
        b.eval("(() => { const s = document.querySelector('[data-testid=split-side]'); const r = s.getBoundingClientRect(); const y = r.top + 50, x = r.left + 4; \
            s.dispatchEvent(new PointerEvent('pointerdown', { clientX: x, clientY: y, pointerId: 7, bubbles: true })); \
            s.dispatchEvent(new PointerEvent('pointermove', { clientX: x - 100, clientY: y, pointerId: 7, bubbles: true })); \
            s.dispatchEvent(new PointerEvent('pointerup', { clientX: x - 100, clientY: y, pointerId: 7, bubbles: true })); return true; })()").await;
        let side_after = b.eval(width).await.as_f64().unwrap();
        assert!((side_after - side_before - 100.0).abs() < 1.5, "the side {side_before} → {side_after} px");
        // Drive for 2 s (deadman and reach out), then stop: the past differs from now.
        let keys = KeyActions::new("keyboard".into()).then(KeyAction::Down { value: ' ' }).then(KeyAction::Down { value: 'w' });
        b.client.perform_actions(keys).await.unwrap();
        tokio::time::sleep(Duration::from_secs(2)).await;
        let keys = KeyActions::new("keyboard".into()).then(KeyAction::Up { value: 'w' }).then(KeyAction::Up { value: ' ' });
        b.client.perform_actions(keys).await.unwrap();
        tokio::time::sleep(Duration::from_secs(2)).await;
        assert_eq!(b.text("history-time").await, "live");
        // Scrub back 3 s, to the middle of the motion.
        b.eval("(() => { const s = document.querySelector('[data-testid=history-scrubber]'); s.value = String(Number(s.max) - 3); s.dispatchEvent(new Event('input')); return true; })()").await;
        let scrubbed = b.text("history-time").await;
        assert!(scrubbed.contains("ago"), "{scrubbed}");
        tokio::time::sleep(Duration::from_millis(600)).await;
        let seen = b.eval(TWIN_AND_VIEWED).await;
        let (twin, viewed, now) = (numbers(&seen[0]), numbers(&seen[1]), numbers(&seen[3]));
        assert!(twin.iter().zip(&viewed).all(|(a, b)| (a - b).abs() < 1e-6), "the twin shows the moment scrubbed to: {seen}");
        assert!(viewed.iter().zip(&now).any(|(a, b)| (a - b).abs() > 0.005), "the moment scrubbed to differs from now: {seen}");
        let viewed_at = seen[2].as_f64().unwrap();
        let window = b.eval("window.__hydrotwin.charts.joints.shown()").await;
        assert!((numbers(&window)[1] - viewed_at).abs() < 0.2, "the plots end at {viewed_at} s: {window}");
        // The state and e-stop stay live while scrubbed back.
        assert!(b.eval("document.querySelector('[data-testid=estop]').disabled").await == json!(false));
        // Back to live: the twin follows the stream again.
        b.click("history-live").await;
        tokio::time::sleep(Duration::from_millis(600)).await;
        assert_eq!(b.text("history-time").await, "live");
        let seen = b.eval(TWIN_AND_VIEWED).await;
        assert!(seen[1].is_null(), "{seen}");
        let (twin, now) = (numbers(&seen[0]), numbers(&seen[3]));
        assert!(twin.iter().zip(&now).all(|(a, b)| (a - b).abs() < 1e-3), "the twin follows again: {seen}");
        let window = numbers(&b.eval("window.__hydrotwin.charts.joints.shown()").await);
        assert!(window[1] > viewed_at + 2.5, "the plots follow again: {window:?}");
        // The pane sizes are kept.
        b.open(addr, "/sessions/s1").await;
        b.connected().await;
        let kept = (b.eval(height).await.as_f64().unwrap(), b.eval(width).await.as_f64().unwrap());
        assert!((kept.0 - after).abs() < 1.5 && (kept.1 - side_after).abs() < 1.5, "{kept:?} vs {after}, {side_after}");
        let errors: Vec<_> = b.log().await.into_iter().filter(|(level, _)| level == "SEVERE").collect();
        assert!(errors.is_empty(), "console errors: {errors:?}");
        b
    })
    .await;
}

/// A trainer's session of `body` run for `length`, `before_end` given its id at the end,
/// then ended: its recording's catalog id.
async fn recorded<F, Fut>(addr: SocketAddr, body: &str, length: Duration, before_end: F) -> i64
where
    F: FnOnce(String) -> Fut,
    Fut: std::future::Future<Output = ()>,
{
    let trainer = "Authorization: Bearer trainer-token\r\n";
    let created = common::http(addr, "POST", "/api/sessions", trainer, body).await;
    assert_eq!(
        created.status,
        201,
        "{}",
        String::from_utf8_lossy(&created.body)
    );
    let id = created.json()["id"].as_str().unwrap().to_owned();
    tokio::time::sleep(length).await;
    before_end(id.clone()).await;
    let ended = common::http(addr, "DELETE", &format!("/api/sessions/{id}"), trainer, "").await;
    assert_eq!(ended.status, 200);
    get_json(addr, "/api/recordings").await["recordings"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["session"] == id.as_str())
        .expect("the ended session's recording")["id"]
        .as_i64()
        .unwrap()
}

/// Issue 22 items 3 and 8: a tree-cutting recording replays in its world — the scenario's
/// ground and trees around the feller-buncher, as live — against a golden (the replay
/// paused at 1 s, the iso preset); the same moment on flat soil does not pass for it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_replay_shows_the_recording_s_world_against_a_golden() {
    with_browser("replay-world", |b, addr| async move {
        let body = r#"{"machine": "feller-buncher-cat325", "scenario": "tree-cutting"}"#;
        let recording = recorded(addr, body, Duration::from_secs(3), |_| async {}).await;
        b.open(addr, "/").await;
        b.sign_in("trainer-token", "trainer").await;
        b.open(addr, &format!("/recordings/{recording}")).await;
        b.wait_for("the twin", "window.__hydrotwin?.twin?.loaded", Duration::from_secs(20)).await;
        b.wait_for("frames", "window.__hydrotwin.live.joints.length === 5", Duration::from_secs(10)).await;
        // The world is the recording's: the trees stand around the machine.
        let obstacles = b.eval("window.__hydrotwin.twin.obstacles().length").await;
        assert!(obstacles.as_u64().unwrap() >= 1, "the tree-cutting world's trees: {obstacles}");
        // Paused at 1 s, so that the picture is of one moment.
        b.eval("(() => { document.querySelector('[data-testid=replay-play]').click(); return true; })()").await;
        b.wait_for("paused", "document.querySelector('[data-testid=replay-play]').textContent === 'Play'", Duration::from_secs(5)).await;
        b.eval(
            "(() => { const s = document.querySelector('[data-testid=replay-scrubber]'); s.value = '1'; s.dispatchEvent(new Event('input')); s.dispatchEvent(new Event('change')); return true; })()",
        )
        .await;
        b.wait_for("seeked", "document.querySelector('[data-testid=replay-time]').textContent.startsWith('1.0 s')", Duration::from_secs(5)).await;
        b.click("camera-iso").await;
        b.eval("(() => { document.querySelector('.presets').style.visibility = 'hidden'; return true; })()").await;
        tokio::time::sleep(Duration::from_millis(800)).await;
        let twin = b.client.find(Locator::Css("[data-testid=twin]")).await.unwrap();
        let (w, h, rgba) = golden::decode(&twin.screenshot().await.unwrap()).unwrap();
        golden::check(
            "browser-replay-tree-cutting",
            w,
            h,
            &rgba,
            TWIN_TOLERANCE,
            &PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("snapshots"),
        );
        // Not blind: without its world (the trees hidden) the view does not pass for it.
        b.eval("(() => { const t = window.__hydrotwin.twin; t.root.traverse((n) => { if (n.isMesh && n.name !== 'ground' && (n.parent?.name?.startsWith('ground') || Number.isInteger(n.parent?.userData?.tree))) n.visible = false; }); t.dirty = true; return true; })()").await;
        tokio::time::sleep(Duration::from_millis(800)).await;
        let bare = golden::decode(&twin.screenshot().await.unwrap()).unwrap().2;
        if let Ok((_, _, with_world)) = golden::decode(&std::fs::read(golden::golden_dir().join("browser-replay-tree-cutting.png")).unwrap_or_default()) {
            assert!(golden::compare(&bare, &with_world, TWIN_TOLERANCE).is_err(), "the view without the trees matched the golden");
        }
        b
    })
    .await;
}

/// The kinds of the machine events the event log holds for `session`.
async fn logged_kinds(addr: SocketAddr, session: &str) -> Vec<String> {
    let path = format!("/api/events?session={session}&limit=10000");
    let events = common::http(
        addr,
        "GET",
        &path,
        "Authorization: Bearer trainer-token\r\n",
        "",
    )
    .await
    .json();
    events["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|e| e["action"].as_str().map(str::to_owned))
        .collect()
}

/// Issue 22 item 3: the trees' states over time, live and in the replay. While an operator
/// fells the tree of a tree-cutting session, the watching page's twin carries the cut tree
/// with the head and lays the bunched one on the ground; a page opened later finds it
/// bunched (from the event log); the recording's replay shows it bunched once played past
/// the drop, standing again when sought back to the start, and bunched when sought past the
/// drop without playing there.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_twin_follows_the_trees_live_and_in_the_replay() {
    with_browser("trees", |b, addr| async move {
        let trainer = "Authorization: Bearer trainer-token\r\n";
        let body = r#"{"machine": "feller-buncher-cat325", "scenario": "tree-cutting"}"#;
        let created = common::http(addr, "POST", "/api/sessions", trainer, body).await;
        assert_eq!(created.status, 201);
        let id = created.json()["id"].as_str().unwrap().to_owned();
        b.open(addr, "/").await;
        b.sign_in("trainer-token", "trainer").await;
        b.open(addr, &format!("/sessions/{id}")).await;
        b.wait_for("the twin's tree", "window.__hydrotwin?.twin?.trees?.length === 1", Duration::from_secs(20)).await;
        let standing = "window.__hydrotwin.twin.trees[0].state";
        assert_eq!(b.eval(standing).await, json!("standing"));

        let (mut operator, services) = common::open_services_at(addr, &format!("?token=operator-token&session={id}")).await;
        operator.send(common::service_call(services["/session/lease_acquire"], 1, &json!({}))).await.unwrap();
        assert_eq!(common::service_response(&mut operator, 1).await["ok"], true);
        common::fell_a_tree(&mut operator, &services, || logged_kinds(addr, &id)).await;
        b.wait_for("bunched on the page", "window.__hydrotwin.twin.trees[0].state === 'bunched'", Duration::from_secs(5)).await;
        // Lying: the trunk's axis (its node's z) is horizontal in the scene (three.js y up).
        let lying = "(() => { const t = window.__hydrotwin.twin; const n = t.trees[0].node; const e = n.matrixWorld.elements; const len = Math.hypot(e[8], e[9], e[10]); return Math.abs(e[9] / len); })()";
        let vertical = b.eval(lying).await.as_f64().unwrap();
        assert!(vertical < 0.1, "the bunched tree lies: its axis' vertical share {vertical}");
        // The page saw it cut first: carried by the head.
        let seen: Vec<String> = serde_json::from_value(b.eval("window.__hydrotwin.live.treeEvents.map((e) => e.kind)").await).unwrap();
        assert_eq!(seen, ["grabbed", "cut", "bunched"]);

        // A page opened now finds it bunched.
        b.open(addr, &format!("/sessions/{id}")).await;
        b.wait_for("bunched on a new page", "window.__hydrotwin?.twin?.trees?.[0]?.state === 'bunched'", Duration::from_secs(20)).await;

        // The replay: bunched once played past the drop; standing when sought back.
        let ended = common::http(addr, "DELETE", &format!("/api/sessions/{id}"), trainer, "").await;
        assert_eq!(ended.status, 200);
        let recording = get_json(addr, "/api/recordings").await["recordings"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["session"] == id.as_str())
            .expect("the session's recording")["id"]
            .as_i64()
            .unwrap();
        b.open(addr, &format!("/recordings/{recording}")).await;
        b.wait_for("the replay's tree", "window.__hydrotwin?.twin?.trees?.length === 1", Duration::from_secs(20)).await;
        b.wait_for("bunched in the replay", "window.__hydrotwin.twin.trees[0].state === 'bunched'", Duration::from_secs(30)).await;
        b.eval("(() => { document.querySelector('[data-testid=replay-play]').click(); return true; })()").await;
        b.wait_for("paused", "document.querySelector('[data-testid=replay-play]').textContent === 'Play'", Duration::from_secs(5)).await;
        b.eval(
            "(() => { const s = document.querySelector('[data-testid=replay-scrubber]'); s.value = '0.2'; s.dispatchEvent(new Event('input')); s.dispatchEvent(new Event('change')); return true; })()",
        )
        .await;
        b.wait_for("standing again at the start", "window.__hydrotwin.twin.trees[0].state === 'standing'", Duration::from_secs(10)).await;
        // Sought to the end without playing there: what was skipped is sent, and the tree
        // lies bunched again.
        b.eval(
            "(() => { const s = document.querySelector('[data-testid=replay-scrubber]'); s.value = s.max; s.dispatchEvent(new Event('input')); s.dispatchEvent(new Event('change')); return true; })()",
        )
        .await;
        b.wait_for("bunched after a seek past the drop", "window.__hydrotwin.twin.trees[0].state === 'bunched'", Duration::from_secs(10)).await;
        let kinds: Vec<String> = serde_json::from_value(b.eval("window.__hydrotwin.live.treeEvents.map((e) => e.kind)").await).unwrap();
        assert_eq!(kinds, ["grabbed", "cut", "bunched"], "each event kept once");
        b
    })
    .await;
}

/// Issue 23: a trainee drives a scenario in the browser; the session page shows the attempt
/// running, then scored metric by metric; the trainee's record (one click away) lists it
/// with its recording a click further, and draws the progress chart. The progress chart of
/// a fixed record (four attempts at two scenarios, kept straight into the catalog) against
/// a golden.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[allow(
    clippy::too_many_lines,
    reason = "one story, end to end: the attempt driven, scored, found in the record"
)]
async fn a_trainee_drives_a_scenario_and_finds_the_score_in_their_record() {
    let _one = ONE_BROWSER.lock().await;
    let Some(b) = Browser::start().await else {
        return;
    };
    let data = data_dir("trainee");
    let server = server(&data).await;
    let addr = server.addr;
    let drive = async {
        let trainer = "Authorization: Bearer trainer-token\r\n";
        let created = common::http(
            addr,
            "POST",
            "/api/sessions",
            trainer,
            r#"{"scenario": "line-up", "trainee": "tina"}"#,
        )
        .await;
        assert_eq!(
            created.status,
            201,
            "{}",
            String::from_utf8_lossy(&created.body)
        );
        let id = created.json()["id"].as_str().unwrap().to_owned();
        b.open(addr, &format!("/sessions/{id}")).await;
        b.sign_in("operator-token", "operator").await;
        b.wait_for(
            "the attempt panel",
            "document.querySelector('[data-testid=attempt]')?.dataset.stage === 'waiting'",
            Duration::from_secs(10),
        )
        .await;
        assert!(
            b.text("attempt-stage").await.starts_with("Waiting"),
            "{}",
            b.text("attempt-stage").await
        );
        b.take_the_lease_and_enable().await;
        // Hold the deadman (Space) and push the handle up (R) for 3 s, then let go.
        let keys = KeyActions::new("keyboard".into())
            .then(KeyAction::Down { value: ' ' })
            .then(KeyAction::Down { value: 'r' });
        b.client.perform_actions(keys).await.unwrap();
        b.wait_for(
            "running",
            "document.querySelector('[data-testid=attempt]').dataset.stage === 'running'",
            Duration::from_secs(10),
        )
        .await;
        tokio::time::sleep(Duration::from_secs(3)).await;
        let running = b.text("attempt-stage").await;
        assert!(running.starts_with("Running: "), "{running}");
        let keys = KeyActions::new("keyboard".into()).then(KeyAction::Up { value: 'r' });
        b.client.perform_actions(keys).await.unwrap();
        // A trainer's note on the attempt (through the API, as the trainer's page sends it)
        // shows on the operator's page; the operator has no instructor's controls.
        let noted = common::http(
            addr,
            "POST",
            &format!("/api/sessions/{id}/attempt"),
            trainer,
            r#"{"action": "note", "text": "steady push"}"#,
        )
        .await;
        assert_eq!(noted.status, 200);
        b.wait_for("the note", "document.querySelector('[data-testid=attempt-notes]').textContent.includes('tom: steady push')", Duration::from_secs(5)).await;
        assert_eq!(
            b.eval("document.querySelector('[data-testid=attempt-pause]') === null")
                .await,
            json!(true)
        );
        b.wait_for(
            "scored",
            "document.querySelector('[data-testid=attempt]').dataset.stage === 'scored'",
            Duration::from_secs(20),
        )
        .await;
        let keys = KeyActions::new("keyboard".into()).then(KeyAction::Up { value: ' ' });
        b.client.perform_actions(keys).await.unwrap();
        let described = get_json(addr, &format!("/api/sessions/{id}")).await;
        let attempt = &described["attempt"];
        let scenario = hydrotwin::scenario::load("line-up").unwrap();
        let rows = b.eval("[...document.querySelectorAll('[data-testid=attempt-metrics] tbody tr')].map((r) => [r.dataset.metric, r.className])").await;
        let rows = rows.as_array().unwrap();
        assert_eq!(rows.len(), scenario.file.metrics.len(), "{rows:?}");
        for row in rows {
            let name = row[0].as_str().unwrap();
            let passed = attempt["metrics"][name]["passed"].as_bool().unwrap();
            assert_eq!(row[1], if passed { "pass" } else { "fail" }, "{name}");
        }
        let stage = b.text("attempt-stage").await;
        let verdict = if attempt["passed"] == true {
            "Scored: passed"
        } else {
            "Scored: not passed"
        };
        assert!(stage.starts_with(verdict), "{stage} for {attempt}");
        // The record, one click away.
        b.click("trainee-record").await;
        b.wait_for(
            "the record",
            "document.querySelector('[data-testid=trainee-attempts]')",
            Duration::from_secs(10),
        )
        .await;
        assert_eq!(
            b.client.current_url().await.unwrap().path(),
            "/trainees/tina"
        );
        assert_eq!(
            b.text("trainee-summary").await,
            format!(
                "1 attempt at 1 scenario; {} passed.",
                u8::from(attempt["passed"] == true)
            )
        );
        let recording = described["recording"].as_i64().unwrap();
        let link = b
            .eval(&format!(
                "document.querySelector('[data-attempt=\"{}\"] a[href^=\"/recordings/\"]').getAttribute('href')",
                attempt["attempt"]
            ))
            .await;
        assert_eq!(link, json!(format!("/recordings/{recording}")));
        b.wait_for(
            "the chart",
            "document.querySelector('[data-testid=progress-chart] canvas')",
            Duration::from_secs(5),
        )
        .await;
        // The report downloads from the record: the link's PDF, fetched as the signed-in
        // page would save it.
        let report = b
            .eval(
                "(async () => { const a = document.querySelector('[data-testid=trainee-report]');
                   const r = await fetch(a.href, { credentials: 'same-origin' });
                   const head = new Uint8Array(await r.arrayBuffer()).slice(0, 5);
                   return [r.status, r.headers.get('content-type'), r.headers.get('content-disposition'), String.fromCharCode(...head)]; })()",
            )
            .await;
        assert_eq!(
            report,
            json!([
                200,
                "application/pdf",
                "attachment; filename=\"report-tina.pdf\"",
                "%PDF-"
            ])
        );
        // The attempt beside the scenario's reference run, one click from the record.
        let number = attempt["attempt"].as_i64().unwrap();
        b.client
            .find(Locator::Css(&format!(
                "[data-attempt=\"{number}\"] a[href=\"/attempts/{number}\"]"
            )))
            .await
            .unwrap()
            .click()
            .await
            .unwrap();
        b.wait_for(
            "the attempt page",
            "document.querySelectorAll('[data-testid=attempt-plot] canvas').length >= 4",
            Duration::from_secs(30),
        )
        .await;
        assert_eq!(
            b.client.current_url().await.unwrap().path(),
            format!("/attempts/{number}")
        );
        let compared = common::http(
            addr,
            "GET",
            &format!("/api/attempts/{number}/comparison"),
            trainer,
            "",
        )
        .await;
        assert_eq!(compared.status, 200, "{}", compared.headers);
        let compared = compared.json();
        let plots = compared["comparison"]["plots"].as_array().unwrap();
        let shown = b
            .eval("[...document.querySelectorAll('[data-testid=attempt-plot]')].map((p) => [p.dataset.signal, [...p.querySelectorAll('.u-legend .u-series')].map((s) => s.textContent.trim())])")
            .await;
        let shown = shown.as_array().unwrap();
        assert_eq!(shown.len(), plots.len(), "{shown:?}");
        for (plot, on_page) in plots.iter().zip(shown) {
            assert_eq!(on_page[0], plot["signal"]);
            let legend: Vec<&str> = on_page[1]
                .as_array()
                .unwrap()
                .iter()
                .filter_map(Value::as_str)
                .collect();
            assert!(
                legend.contains(&"attempt") && legend.contains(&"reference run"),
                "{legend:?}"
            );
            assert_eq!(
                legend.contains(&"bound"),
                plot["limit"].is_number(),
                "{legend:?}"
            );
        }
        // The path in its plane: the attempt's and the reference's, as the server drew them.
        let paths = b
            .eval("[...document.querySelectorAll('[data-testid=attempt-path] polyline[data-series]')].map((p) => [p.dataset.series, p.getAttribute('points').split(' ').length])")
            .await;
        let path = &compared["comparison"]["path"];
        assert_eq!(
            paths,
            json!([
                ["reference", path["reference"].as_array().unwrap().len()],
                ["attempt", path["attempt"].as_array().unwrap().len()]
            ])
        );
        assert!(
            b.text("attempt-time")
                .await
                .starts_with("Time on task: 5.0 s driven")
        );
        // Each metric: the attempt's verdict as kept, beside the reference run's.
        let verdicts = b
            .eval("[...document.querySelectorAll('[data-testid=attempt-compared-metrics] tr[data-metric]')].map((r) => [r.dataset.metric, r.children[3].textContent, r.children[5].textContent])")
            .await;
        let verdicts = verdicts.as_array().unwrap();
        assert_eq!(verdicts.len(), scenario.file.metrics.len());
        let word = |passed: bool| if passed { "pass" } else { "FAIL" };
        for (row, m) in verdicts.iter().zip(compared["metrics"].as_array().unwrap()) {
            let name = row[0].as_str().unwrap();
            assert_eq!(name, m["name"]);
            let kept = attempt["metrics"][name]["passed"].as_bool().unwrap();
            assert_eq!(row[1], word(kept), "{name}");
            assert_eq!(row[2], word(m["reference"]["passed"] == true), "{name}");
        }
        // A fixed record against the golden.
        let result = |name: &str, passed: bool| hydrotwin::scenario::MetricResult {
            name: name.into(),
            kind: hydrotwin::scenario::MetricKind::Maximum,
            value: if passed { 1.0 } else { 3.0 },
            min: None,
            max: Some(2.0),
            passed,
        };
        let setup = json!({"scenario": "line-up"});
        for (k, (scenario, passes)) in [
            ("line-up", 1),
            ("step-boom", 3),
            ("line-up", 2),
            ("step-boom", 4),
            ("line-up", 4),
        ]
        .into_iter()
        .enumerate()
        {
            let metrics: Vec<_> = (0..4)
                .map(|m| result(&format!("m{m}"), m < passes))
                .collect();
            server
                .state
                .catalog
                .add_attempt(&hydrotwin::catalog::AttemptEntry {
                    server: "golden",
                    session: "s0",
                    trainee: Some("gina"),
                    scenario,
                    started_ms: 1_798_000_000_000 + k as i64 * 3_600_000,
                    elapsed_s: 5.0,
                    completed: true,
                    passed: passes == 4,
                    metrics: &metrics,
                    incidents: &json!([]),
                    recording: None,
                    setup: &setup,
                    inputs: None,
                    ended: "time_up",
                    notes: &json!([]),
                })
                .unwrap();
        }
        b.open(addr, "/trainees/gina").await;
        b.wait_for(
            "the chart",
            "document.querySelector('[data-testid=progress-chart] canvas')",
            Duration::from_secs(5),
        )
        .await;
        let cells = b.eval("[...document.querySelectorAll('[data-testid=trainee-scenarios] tr[data-scenario]')].map((r) => [...r.children].map((c) => c.textContent))").await;
        assert_eq!(
            cells,
            json!([
                ["line-up", "3", "1", "100 %", "100 %", "improving"],
                ["step-boom", "2", "1", "100 %", "100 %", "improving"]
            ])
        );
        // The class, as a trainer sees it: both trainees, each a link to their record.
        b.open(addr, "/").await;
        b.click("sign-out").await;
        b.wait_for(
            "signed out",
            "document.querySelector('[data-testid=token]')",
            Duration::from_secs(10),
        )
        .await;
        b.sign_in("trainer-token", "trainer").await;
        b.open(addr, "/class").await;
        b.wait_for("the class", "document.querySelectorAll('[data-testid=class-trainees] tr[data-trainee]').length === 2", Duration::from_secs(10)).await;
        let class = b.eval("[...document.querySelectorAll('[data-testid=class-trainees] tr[data-trainee]')].map((r) => r.dataset.trainee)").await;
        assert_eq!(class, json!(["gina", "tina"]));
        b.click("nav-class").await;
        b.open(addr, "/trainees/gina").await;
        b.wait_for(
            "the chart",
            "document.querySelector('[data-testid=progress-chart] canvas')",
            Duration::from_secs(5),
        )
        .await;
        let chart = b
            .client
            .find(Locator::Css("[data-testid=progress-chart]"))
            .await
            .unwrap();
        let (w, h, rgba) = golden::decode(&chart.screenshot().await.unwrap()).unwrap();
        golden::check(
            "browser-trainee-progress",
            w,
            h,
            &rgba,
            TWIN_TOLERANCE,
            &PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("snapshots"),
        );
        let log = b.log().await;
        assert!(
            log.iter().all(|(level, _)| level != "SEVERE"),
            "console errors: {log:?}"
        );
    };
    tokio::time::timeout(TEST_LIMIT, drive)
        .await
        .unwrap_or_else(|_| panic!("trainee: not done within {TEST_LIMIT:?}"));
    b.close().await;
    server.shutdown().await;
}
