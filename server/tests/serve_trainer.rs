//! A trainer's tools over `foxglove.websocket.v1`. Parameters: every joystick axis's gains and
//! certificate are readable; a setting that breaks the stability certificate (4.14) is
//! refused with the numbers and changes nothing; a certified one reaches the loop (the
//! streamed stiffness follows it) and every client following the parameter is told; other
//! roles are refused. Fault injection: a sensor of the simulated machine fails as asked for
//! as long as asked, the others untouched; bad requests and other roles are refused.

#![allow(
    clippy::too_many_lines,
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report; each test reads as one story, end to end"
)]

use futures_util::{SinkExt, StreamExt};
use hydrotwin::serve::auth::{Role, TokenEntry};
use hydrotwin::serve::{Running, ServeConfig, start};
/// Set beside uncertified gains to apply them knowingly.
const FORCE_UNCERTIFIED: &str = "joystick.force_uncertified";
use serde_json::{Value, json};
use std::net::SocketAddr;
use std::time::Duration;
use tokio::time::timeout;
use tokio_tungstenite::tungstenite::Message;

mod common;
use common::{Socket, service_call};

async fn connect(addr: SocketAddr, token: &str) -> Socket {
    let mut socket = common::open(addr, &format!("?token={token}")).await;
    let info = next_op(&mut socket, "serverInfo").await;
    let capabilities = info["capabilities"].as_array().unwrap();
    assert!(capabilities.contains(&json!("parameters")));
    assert!(capabilities.contains(&json!("parametersSubscribe")));
    socket
}

async fn send(socket: &mut Socket, v: Value) {
    socket
        .send(Message::Text(v.to_string().into()))
        .await
        .unwrap();
}

/// The next text message with this `op`.
async fn next_op(socket: &mut Socket, op: &str) -> Value {
    loop {
        let m = timeout(Duration::from_secs(5), socket.next())
            .await
            .unwrap_or_else(|_| panic!("no {op} within 5 s"))
            .unwrap()
            .unwrap();
        if let Message::Text(t) = m {
            let v: Value = serde_json::from_str(t.as_str()).unwrap();
            if v["op"] == op {
                return v;
            }
        }
    }
}

/// A server on loopback with a trainer (`trainer-1`, tom) and a supervisor (`sup-1`, sam).
async fn trainer_and_supervisor() -> Running {
    let token = |t: &str, role, name: &str| TokenEntry {
        token: t.into(),
        role,
        name: name.into(),
    };
    start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        tokens: vec![
            token("trainer-1", Role::Trainer, "tom"),
            token("sup-1", Role::Supervisor, "sam"),
        ],
        ..ServeConfig::default()
    })
    .await
    .unwrap()
}

/// The id of the advertised service `name`.
fn service_id(services: &Value, name: &str) -> u32 {
    services["services"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == name)
        .unwrap_or_else(|| panic!("no service {name}"))["id"]
        .as_u64()
        .unwrap() as u32
}

fn value(reply: &Value, name: &str) -> f64 {
    reply["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == name)
        .unwrap_or_else(|| panic!("no {name} in {reply}"))["value"]
        .as_f64()
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn gains_are_parameters_checked_by_the_certificate() {
    let server = trainer_and_supervisor().await;
    let addr = server.addr;
    let mut trainer = connect(addr, "trainer-1").await;
    let mut supervisor = connect(addr, "sup-1").await;

    // Everything is readable: the profile, the profiles and the force switch, then 6 axes ×
    // (5 gains + 2 certificate figures).
    send(
        &mut trainer,
        json!({"op": "getParameters", "parameterNames": [], "id": "all"}),
    )
    .await;
    let all = next_op(&mut trainer, "parameterValues").await;
    assert_eq!(all["id"], "all");
    // And the robot description (`/robot_description`, the URDF).
    assert_eq!(all["parameters"].as_array().unwrap().len(), 46);
    let machine = hydrotwin::machines::load("excavator-cat215").unwrap();
    assert_eq!(
        value(&all, "joystick.z.kp_max"),
        machine.joystick.gains[2].kp_max
    );
    // The certificate figures agree with (4.14) on the reported gains, the defaults inside
    // it.
    let (kd, kp_max) = (
        value(&all, "joystick.z.kd"),
        value(&all, "joystick.z.kp_max"),
    );
    let margin = value(&all, "joystick.z.certificate_margin");
    assert!(margin <= kd * kd - 4.0 * machine.joystick.flotor_mass_kg * kp_max + 1e-9);
    let largest = value(&all, "joystick.z.largest_certified_kp_max");
    assert!(largest > 0.0);
    assert_eq!(kp_max < largest, margin > 0.0);
    assert!(margin > 0.0, "the default gains are certified: {margin}");

    // A name that is no parameter is answered with an error status naming it (issue 24
    // item 8), the known ones still with their values; setting one is refused the same way.
    send(
        &mut trainer,
        json!({"op": "getParameters", "parameterNames": ["joystick.z.certificate_margins", "joystick.z.kd"], "id": "typo"}),
    )
    .await;
    let status = next_op(&mut trainer, "status").await;
    assert_eq!(status["level"], 2);
    assert_eq!(
        status["message"],
        "no such parameter: joystick.z.certificate_margins"
    );
    let known = next_op(&mut trainer, "parameterValues").await;
    assert_eq!(known["id"], "typo");
    assert_eq!(value(&known, "joystick.z.kd"), kd);
    assert_eq!(known["parameters"].as_array().unwrap().len(), 1);
    send(
        &mut trainer,
        json!({"op": "setParameters", "parameters": [{"name": "joystick.w.kd", "value": 1.0}]}),
    )
    .await;
    let status = next_op(&mut trainer, "status").await;
    assert_eq!(status["level"], 2);
    assert!(
        status["message"]
            .as_str()
            .unwrap()
            .contains("joystick.w.kd: no such parameter"),
        "{status}"
    );

    // The supervisor follows z's K_max; it may not set anything.
    send(
        &mut supervisor,
        json!({"op": "subscribeParameterUpdates", "parameterNames": ["joystick.z.kp_max"]}),
    )
    .await;
    send(
        &mut supervisor,
        json!({"op": "setParameters", "parameters": [{"name": "joystick.z.kp_nom", "value": 1.0}]}),
    )
    .await;
    let refused = next_op(&mut supervisor, "status").await;
    assert!(
        refused["message"]
            .as_str()
            .unwrap()
            .contains("may not set parameters")
    );

    // Beyond the certificate: refused with the numbers, nothing changes.
    send(
        &mut trainer,
        json!({"op": "setParameters", "id": "too-stiff",
               "parameters": [{"name": "joystick.z.kp_max", "value": 2.0 * largest}]}),
    )
    .await;
    let status = next_op(&mut trainer, "status").await;
    let message = status["message"].as_str().unwrap();
    assert_eq!(status["level"], 2);
    assert!(
        message.contains("(4.14)") && message.contains("largest certified kp_max"),
        "{message}"
    );
    let unchanged = next_op(&mut trainer, "parameterValues").await;
    assert_eq!(unchanged["id"], "too-stiff");
    assert_eq!(
        value(&unchanged, "joystick.z.kp_max"),
        machine.joystick.gains[2].kp_max
    );
    for (bad, says) in [
        (
            json!([{"name": "joystick.z.kp_min", "value": 1e9}]),
            "kp_min ≤ kp_nom",
        ),
        (
            json!([{"name": "joystick.q.kp_max", "value": 1.0}]),
            "joystick.q",
        ),
        (
            json!([{"name": "joystick.z.certificate_margin", "value": 1.0}]),
            "read-only",
        ),
        (
            json!([{"name": "joystick.z.kd", "value": "soft"}]),
            "a number",
        ),
        // Issue 18 item 6: gains without physical sense are refused with the numbers, forced
        // or not (kd = 1e308 and deadband = 1e300 were accepted).
        (
            json!([{"name": "joystick.z.kd", "value": 1e308}, {"name": FORCE_UNCERTIFIED, "value": true}]),
            "renders at most 90000 N/m and 1800 N·s/m",
        ),
        (
            json!([{"name": "joystick.z.kp_max", "value": 90001.0}]),
            "renders at most",
        ),
        (
            json!([{"name": "joystick.x.deadband", "value": 1e300}]),
            "beyond twice the flotor's travel of ±0.005 m",
        ),
        (
            json!([{"name": "joystick.ry.deadband", "value": 0.25}]),
            "±0.12",
        ),
    ] {
        send(
            &mut trainer,
            json!({"op": "setParameters", "parameters": bad}),
        )
        .await;
        let s = next_op(&mut trainer, "status").await;
        assert_eq!(s["level"], 2, "{bad}: {s}");
        assert!(s["message"].as_str().unwrap().contains(says), "{bad}: {s}");
    }

    // A certified constant stiffness: the loop applies it, the follower hears of it.
    let stiffness = 0.5 * largest.min(machine.joystick.gains[2].kp_max);
    send(
        &mut trainer,
        json!({"op": "setParameters", "id": "flat", "parameters": [
            {"name": "joystick.z.kp_min", "value": stiffness},
            {"name": "joystick.z.kp_nom", "value": stiffness},
            {"name": "joystick.z.kp_max", "value": stiffness}]}),
    )
    .await;
    let set = next_op(&mut trainer, "parameterValues").await;
    assert_eq!(set["id"], "flat");
    assert_eq!(value(&set, "joystick.z.kp_nom"), stiffness);
    let update = next_op(&mut supervisor, "parameterValues").await;
    assert!(update.get("id").is_none());
    assert_eq!(value(&update, "joystick.z.kp_max"), stiffness);
    assert_eq!(update["parameters"].as_array().unwrap().len(), 1);

    send(
        &mut trainer,
        json!({"op": "subscribe", "subscriptions": [{"id": 4, "channelId": 4}]}),
    )
    .await;
    let streamed = timeout(Duration::from_secs(5), async {
        loop {
            let Some(Ok(Message::Binary(b))) = trainer.next().await else {
                continue;
            };
            if b[0] != 1 || u32::from_le_bytes(b[1..5].try_into().unwrap()) != 4 {
                continue;
            }
            let v: Value = serde_json::from_slice(&b[13..]).unwrap();
            let k = v["stiffness"][2].as_f64().unwrap();
            if (k - stiffness).abs() < 1e-9 {
                return k;
            }
        }
    })
    .await
    .expect("the streamed z stiffness becomes the set constant");
    assert!((streamed - stiffness).abs() < 1e-9);

    let events = server
        .state
        .catalog
        .events(&server.state.server_id, Some("s1"), 100)
        .unwrap();
    assert!(
        events
            .iter()
            .any(|e| e.action == "setParameters" && e.outcome.starts_with("refused"))
    );
    assert!(
        events
            .iter()
            .any(|e| e.action == "setParameters" && e.outcome.starts_with("ok"))
    );
    server.shutdown().await;
}

fn text<'a>(reply: &'a Value, name: &str) -> &'a Value {
    reply["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == name)
        .unwrap_or_else(|| panic!("no {name} in {reply}"))
}

/// The built-in sessions start certified; the thesis's table as printed is a profile a
/// trainer may choose only knowingly: refused without `force_uncertified`, at start or live,
/// and when forced it reaches the loop, is logged and shows as uncertified.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_thesis_table_is_a_profile_chosen_knowingly() {
    let server = trainer_and_supervisor().await;
    let addr = server.addr;
    let auth = "Authorization: Bearer trainer-1\r\n";
    let machine = hydrotwin::machines::load("excavator-cat215").unwrap();
    let table = machine.joystick.profile("thesis-table-6-7").unwrap();

    // The default session: certified, positive headroom, the default profile.
    let s1 = common::http(addr, "GET", "/api/sessions/s1", auth, "")
        .await
        .json();
    assert!(s1["stability_margin"].as_f64().unwrap() > 0.0, "{s1}");
    assert_eq!(s1["gain_profile"], "default");

    // At start: an unknown profile and the uncertified table without force are refused.
    for (spec, says) in [
        (json!({"gain_profile": "soft"}), "not a gain profile"),
        (
            json!({"gain_profile": "thesis-table-6-7"}),
            "force_uncertified",
        ),
    ] {
        let a = common::http(addr, "POST", "/api/sessions", auth, &spec.to_string()).await;
        assert_eq!(a.status, 400, "{spec}");
        assert!(
            a.json()["error"]["message"]
                .as_str()
                .unwrap()
                .contains(says),
            "{spec}"
        );
    }
    let forced = json!({"gain_profile": "thesis-table-6-7", "force_uncertified": true});
    let a = common::http(addr, "POST", "/api/sessions", auth, &forced.to_string()).await;
    assert_eq!(a.status, 201, "{}", String::from_utf8_lossy(&a.body));
    let started = a.json();
    let id = started["id"].as_str().unwrap().to_owned();
    assert_eq!(started["gain_profile"], "thesis-table-6-7");
    assert!(
        started["stability_margin"].as_f64().unwrap() < 0.0,
        "{started}"
    );
    let mut socket = connect(addr, &format!("trainer-1&session={id}")).await;
    send(
        &mut socket,
        json!({"op": "getParameters", "parameterNames": ["joystick.z.kd", "joystick.profile"], "id": "p"}),
    )
    .await;
    let p = next_op(&mut socket, "parameterValues").await;
    assert_eq!(value(&p, "joystick.z.kd"), table[2].kd);
    assert_eq!(text(&p, "joystick.profile")["value"], "thesis-table-6-7");
    drop(socket);

    // Live, on the certified session: the table is refused without force and nothing
    // changes; with force it is applied and logged.
    let mut trainer = connect(addr, "trainer-1&session=s1").await;
    send(
        &mut trainer,
        json!({"op": "setParameters", "id": "table",
               "parameters": [{"name": "joystick.profile", "value": "thesis-table-6-7"}]}),
    )
    .await;
    let status = next_op(&mut trainer, "status").await;
    assert!(
        status["message"]
            .as_str()
            .unwrap()
            .contains("joystick.force_uncertified"),
        "{status}"
    );
    let unchanged = next_op(&mut trainer, "parameterValues").await;
    assert_eq!(text(&unchanged, "joystick.profile")["value"], "default");
    send(
        &mut trainer,
        json!({"op": "setParameters", "id": "forced", "parameters": [
            {"name": "joystick.profile", "value": "thesis-table-6-7"},
            {"name": "joystick.force_uncertified", "value": true}]}),
    )
    .await;
    let set = next_op(&mut trainer, "parameterValues").await;
    assert_eq!(set["id"], "forced");
    assert_eq!(text(&set, "joystick.profile")["value"], "thesis-table-6-7");
    send(
        &mut trainer,
        json!({"op": "getParameters", "parameterNames": [], "id": "now"}),
    )
    .await;
    let now = next_op(&mut trainer, "parameterValues").await;
    assert_eq!(value(&now, "joystick.x.kd"), table[0].kd);
    assert!(value(&now, "joystick.z.certificate_margin") < 0.0);
    let s1 = common::http(addr, "GET", "/api/sessions/s1", auth, "")
        .await
        .json();
    assert!(s1["stability_margin"].as_f64().unwrap() < 0.0, "{s1}");
    // Back to the default, certified, without force; a hand-tuned axis reads `custom`.
    send(
        &mut trainer,
        json!({"op": "setParameters", "id": "back",
               "parameters": [{"name": "joystick.profile", "value": "default"}]}),
    )
    .await;
    let back = next_op(&mut trainer, "parameterValues").await;
    assert_eq!(text(&back, "joystick.profile")["value"], "default");
    send(
        &mut trainer,
        json!({"op": "setParameters", "id": "tuned",
               "parameters": [{"name": "joystick.z.kp_max", "value": 3000.0}]}),
    )
    .await;
    let tuned = next_op(&mut trainer, "parameterValues").await;
    assert_eq!(tuned["id"], "tuned");
    send(
        &mut trainer,
        json!({"op": "getParameters", "parameterNames": ["joystick.profile", "joystick.z.kd"], "id": "custom"}),
    )
    .await;
    let custom = next_op(&mut trainer, "parameterValues").await;
    assert_eq!(text(&custom, "joystick.profile")["value"], "custom");
    assert_eq!(
        value(&custom, "joystick.z.kd"),
        machine.joystick.gains[2].kd
    );
    let s1 = common::http(addr, "GET", "/api/sessions/s1", auth, "")
        .await
        .json();
    assert!(s1["stability_margin"].as_f64().unwrap() > 0.0, "{s1}");

    let events = server
        .state
        .catalog
        .events(&server.state.server_id, None, 100)
        .unwrap();
    assert!(events.iter().any(|e| e.action == "POST /api/sessions"
        && e.detail.contains("force_uncertified\":true")
        && e.outcome.starts_with("ok")));
    assert!(
        events
            .iter()
            .any(|e| e.action == "setParameters" && e.outcome.contains("forced: uncertified"))
    );
    server.shutdown().await;
}

/// A trainer switches a live session's free-motion model; the description follows; a bad
/// name and other roles are refused.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn trainers_switch_the_free_motion_model_live() {
    let server = trainer_and_supervisor().await;
    let addr = server.addr;
    let auth = "Authorization: Bearer trainer-1\r\n";
    let described = || async {
        common::http(addr, "GET", "/api/sessions/s1", auth, "")
            .await
            .json()["load_model"]
            .clone()
    };
    assert_eq!(described().await, "dynamic");
    let mut trainer = connect(addr, "trainer-1").await;
    let services = next_op(&mut trainer, "advertiseServices").await;
    let set = service_id(&services, "/session/set_load_model");
    trainer
        .send(service_call(set, 1, &json!({"load_model": "static"})))
        .await
        .unwrap();
    reply(&mut trainer, 1).await.unwrap();
    assert_eq!(described().await, "static");
    trainer
        .send(service_call(set, 2, &json!({"load_model": "clairvoyant"})))
        .await
        .unwrap();
    assert!(
        reply(&mut trainer, 2)
            .await
            .unwrap_err()
            .contains("expected dynamic or static")
    );
    let mut supervisor = connect(addr, "sup-1").await;
    supervisor
        .send(service_call(set, 3, &json!({"load_model": "dynamic"})))
        .await
        .unwrap();
    assert!(
        reply(&mut supervisor, 3)
            .await
            .unwrap_err()
            .contains("may not")
    );
    assert_eq!(described().await, "static");
    trainer
        .send(service_call(set, 4, &json!({"load_model": "dynamic"})))
        .await
        .unwrap();
    reply(&mut trainer, 4).await.unwrap();
    assert_eq!(described().await, "dynamic");
    server.shutdown().await;
}

/// The reply to call `call`: a response's JSON, or a failure's text message.
async fn reply(socket: &mut Socket, call: u32) -> Result<Value, String> {
    loop {
        let m = timeout(Duration::from_secs(5), socket.next())
            .await
            .expect("a reply within 5 s")
            .unwrap()
            .unwrap();
        match m {
            Message::Binary(b)
                if b[0] == 3 && u32::from_le_bytes(b[5..9].try_into().unwrap()) == call =>
            {
                let encoding_len = u32::from_le_bytes(b[9..13].try_into().unwrap()) as usize;
                return Ok(serde_json::from_slice(&b[13 + encoding_len..]).unwrap());
            }
            Message::Text(t) => {
                let v: Value = serde_json::from_str(t.as_str()).unwrap();
                if v["op"] == "serviceCallFailure" && v["callId"] == call {
                    return Err(v["message"].as_str().unwrap().to_owned());
                }
            }
            _ => {}
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn trainers_inject_sensor_faults_into_simulated_sessions() {
    let server = trainer_and_supervisor().await;
    let addr = server.addr;
    let mut trainer = connect(addr, "trainer-1").await;
    let services = next_op(&mut trainer, "advertiseServices").await;
    let inject = service_id(&services, "/session/inject_fault");

    let mut supervisor = connect(addr, "sup-1").await;
    let fault = json!({"channel": "joint:1", "kind": "nan", "duration_s": 0.5});
    supervisor
        .send(service_call(inject, 1, &fault))
        .await
        .unwrap();
    assert!(
        reply(&mut supervisor, 1)
            .await
            .unwrap_err()
            .contains("may not")
    );
    for (bad, expected) in [
        (
            json!({"channel": "joint:7", "kind": "nan", "duration_s": 1}),
            "joint index",
        ),
        (
            json!({"channel": "valve:1", "kind": "nan", "duration_s": 1}),
            "expected `joint:<i>`",
        ),
        (
            json!({"channel": "joint:1", "kind": "melt", "duration_s": 1}),
            "kind",
        ),
        (
            json!({"channel": "joint:1", "kind": "spike", "duration_s": 1}),
            "amplitude",
        ),
        (
            json!({"channel": "joint:1", "kind": "nan", "duration_s": -1}),
            "duration_s",
        ),
    ] {
        trainer.send(service_call(inject, 2, &bad)).await.unwrap();
        let e = reply(&mut trainer, 2).await.unwrap_err();
        assert!(e.contains(expected), "{bad}: {e}");
    }

    send(
        &mut trainer,
        json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": 1}, {"id": 6, "channelId": 6}]}),
    )
    .await;
    trainer.send(service_call(inject, 3, &fault)).await.unwrap();
    assert_eq!(reply(&mut trainer, 3).await.unwrap()["ok"], true);
    // The boom resolver reads NaN for half a second: the session raises it as a sensor fault
    // (on /control/mode) and holds its last plausible reading (the joints stay numbers); then
    // the fault clears.
    let mut seen_fault = false;
    let recovered = timeout(Duration::from_secs(5), async {
        loop {
            let Some(Ok(Message::Binary(b))) = trainer.next().await else {
                continue;
            };
            if b[0] != 1 {
                continue;
            }
            let v: Value = serde_json::from_slice(&b[13..]).unwrap();
            match u32::from_le_bytes(b[1..5].try_into().unwrap()) {
                1 => assert!(
                    v["measured_rad"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .all(Value::is_number),
                    "held, never NaN: {v}"
                ),
                6 => {
                    let faults = v["sensor_faults"].as_array().unwrap();
                    if faults.is_empty() {
                        if seen_fault {
                            return true;
                        }
                    } else {
                        assert_eq!(faults, &[json!("joint:1")], "only the faulted channel");
                        seen_fault = true;
                    }
                }
                _ => {}
            }
        }
    })
    .await
    .expect("the fault shows and ends");
    assert!(recovered);
    server.shutdown().await;
}

/// A machine file whose own gain profiles pass what it says the joystick renders is refused
/// when it loads, naming the profile and axis.
#[test]
fn a_machine_file_cannot_ask_for_more_than_its_joystick_renders() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../assets/machines/excavator-cat215.toml"
    ))
    .unwrap();
    assert!(hydrotwin::machines::parse("excavator-cat215", &text).is_ok());
    let tight = text.replace("max_kd_n_s_per_mm = 1.8", "max_kd_n_s_per_mm = 0.1");
    assert_ne!(tight, text);
    let refused = hydrotwin::machines::parse("excavator-cat215", &tight)
        .map(|_| ())
        .expect_err("refused")
        .to_string();
    assert!(
        refused.contains("joystick_gains.x")
            && refused.contains("beyond what the joystick renders"),
        "{refused}"
    );
}

/// The kinds of the machine events the event log holds for `session`.
async fn machine_event_kinds(addr: SocketAddr, session: &str) -> Vec<String> {
    let events = common::http(
        addr,
        "GET",
        &format!("/api/events?session={session}&limit=500"),
        "Authorization: Bearer trainer-1\r\n",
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

/// Issue 22 item 3 (in part): the operator of a simulated feller-buncher among trees works
/// its head live — grab, saw, release — and the world answers as in a scripted run: the tree
/// is grabbed, cut through, then bunched, each a machine event in the log (and on `/events`,
/// which the recording keeps).
/// Where there is no head (an excavator), or without the lease, the call is refused.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_operator_grabs_saws_and_bunches_a_tree() {
    let token = |t: &str, role, name: &str| TokenEntry {
        token: t.into(),
        role,
        name: name.into(),
    };
    let server = start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        tokens: vec![
            token("trainer-1", Role::Trainer, "tom"),
            token("op-1", Role::Operator, "olga"),
            token("op-2", Role::Operator, "otto"),
            token("sup-1", Role::Supervisor, "sam"),
        ],
        ..ServeConfig::default()
    })
    .await
    .unwrap();
    let addr = server.addr;
    let created = common::http(
        addr,
        "POST",
        "/api/sessions",
        "Authorization: Bearer trainer-1\r\n",
        r#"{"machine": "feller-buncher-cat325", "scenario": "tree-cutting"}"#,
    )
    .await;
    assert_eq!(created.status, 201);
    let id = created.json()["id"].as_str().unwrap().to_owned();

    let (mut supervisor, services) =
        common::open_services_at(addr, &format!("?token=sup-1&session={id}")).await;
    let head = services["/session/head"];
    let lease = services["/session/lease_acquire"];
    let grab = json!({"action": "grab"});
    supervisor.send(service_call(head, 1, &grab)).await.unwrap();
    assert!(
        reply(&mut supervisor, 1).await.is_err(),
        "only the lease holder works the head"
    );

    let (mut operator, services) =
        common::open_services_at(addr, &format!("?token=op-1&session={id}")).await;
    operator
        .send(service_call(lease, 1, &json!({})))
        .await
        .unwrap();
    reply(&mut operator, 1).await.unwrap();
    let bad = json!({"action": "chop"});
    operator.send(service_call(head, 2, &bad)).await.unwrap();
    let refused = reply(&mut operator, 2).await.unwrap_err();
    assert!(refused.contains("action"), "{refused}");

    common::fell_a_tree(&mut operator, &services, || machine_event_kinds(addr, &id)).await;
    let kinds = machine_event_kinds(addr, &id).await;
    let at = |k: &str| kinds.iter().position(|x| x == k).unwrap();
    // In the order they happened (the log lists the oldest first).
    assert!(
        at("grabbed") < at("cut") && at("cut") < at("bunched"),
        "{kinds:?}"
    );

    // An excavator has no felling head.
    let (mut excavator, services) = common::open_services_at(addr, "?token=op-2&session=s1").await;
    excavator
        .send(service_call(
            services["/session/lease_acquire"],
            1,
            &json!({}),
        ))
        .await
        .unwrap();
    reply(&mut excavator, 1).await.unwrap();
    excavator
        .send(service_call(services["/session/head"], 2, &grab))
        .await
        .unwrap();
    let refused = reply(&mut excavator, 2).await.unwrap_err();
    assert!(refused.contains("no felling head"), "{refused}");
    server.shutdown().await;
}
