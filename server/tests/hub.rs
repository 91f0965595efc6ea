//! Issue 21 items 4 and 5: the site hub on a real three-node NATS cluster (Debian's
//! `nats-server`, on loopback) with five hydrotwin servers, each its own process with one
//! simulated machine. The hub lists every session of the site with its server and state;
//! relays a session's telemetry over `foxglove.websocket.v1`; stops a machine over the bus
//! (seen on the machine's own stream); reads the site's event log and score book from
//! JetStream. A cluster node killed mid-run leaves no status gap over 3 s and loses no event
//! (three replicas); a server killed is `lost` at the hub within 3 s.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

mod common;
mod nats;

use futures_util::StreamExt as _;
use hydrotwin::serve::auth::{Role, TokenEntry};
use hydrotwin::serve::hub::{HubConfig, RunningHub};
use hydrotwin::serve::site::SiteConfig;
use nats::Bus;
use serde_json::{Value, json};
use std::net::SocketAddr;
use std::process::Child;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

/// The servers of the test site.
const SERVERS: usize = 5;

/// A `hydrotwin serve` process of site `test` named `name`, on the cluster `urls`, with a
/// trainer token `tr`; killed when dropped.
struct Server {
    name: String,
    child: Child,
    addr: SocketAddr,
}

impl Server {
    fn start(name: &str, urls: &str, dir: &std::path::Path) -> Self {
        let data = dir.join(name);
        std::fs::create_dir_all(&data).unwrap();
        let config = data.join("serve.toml");
        std::fs::write(
            &config,
            format!(
                "bind = \"127.0.0.1:0\"\ncontrol_rate_hz = 500.0\n\
                 [[tokens]]\ntoken = \"tr\"\nrole = \"trainer\"\nname = \"tina\"\n\
                 [site]\nurl = \"{urls}\"\nsite = \"test\"\nserver_name = \"{name}\"\nstream_replicas = 3\n"
            ),
        )
        .unwrap();
        let mut command = std::process::Command::new(env!("CARGO_BIN_EXE_hydrotwin"));
        command
            .args(["serve", "--config"])
            .arg(&config)
            .arg("--data-dir")
            .arg(&data);
        let (child, addr, _) = common::serving(command);
        Self {
            name: name.to_owned(),
            child,
            addr,
        }
    }

    /// SIGKILL: the process gone, nothing said.
    fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.kill();
    }
}

/// The hub of site `test` on `urls`, supervisor `sup` (sam), anonymous watching allowed.
async fn hub_on(urls: &str) -> RunningHub {
    let mut site = SiteConfig::new(urls, "test", "hub");
    site.stream_replicas = 3;
    hydrotwin::serve::hub::start(HubConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        site,
        tokens: vec![TokenEntry {
            token: "sup".into(),
            role: Role::Supervisor,
            name: "sam".into(),
        }],
        ..HubConfig::default()
    })
    .await
    .unwrap()
}

/// `GET /api/sessions` at the hub.
async fn site_sessions(hub: SocketAddr) -> Value {
    let answer = common::http(hub, "GET", "/api/sessions", "", "").await;
    assert_eq!(
        answer.status,
        200,
        "{}",
        String::from_utf8_lossy(&answer.body)
    );
    answer.json()
}

/// Waits up to `limit` for `ready` to hold of the hub's sessions.
async fn until_sessions(
    hub: SocketAddr,
    limit: Duration,
    ready: impl Fn(&[Value]) -> bool,
) -> Vec<Value> {
    let deadline = Instant::now() + limit;
    loop {
        let listed = site_sessions(hub).await;
        let sessions = listed["sessions"].as_array().cloned().unwrap_or_default();
        if ready(&sessions) {
            return sessions;
        }
        assert!(
            Instant::now() < deadline,
            "not as expected after {limit:?}: {listed}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// The events of the site's stream that the hub reads, for `session` (a hub id) if given.
async fn site_events(hub: SocketAddr, session: Option<&str>) -> Vec<Value> {
    let path = match session {
        Some(s) => format!("/api/events?limit=10000&session={s}"),
        None => "/api/events?limit=10000".to_owned(),
    };
    let answer = common::http(hub, "GET", &path, "Authorization: Bearer sup\r\n", "").await;
    assert_eq!(
        answer.status,
        200,
        "{}",
        String::from_utf8_lossy(&answer.body)
    );
    answer.json()["events"]
        .as_array()
        .cloned()
        .unwrap_or_default()
}

/// How long an event logged on the site may take to reach the hub's event log.
const EVENT_WAIT: Duration = Duration::from_secs(30);

/// Waits up to `limit` for the site's event log at the hub to hold an event `matches`.
async fn until_event(
    hub: SocketAddr,
    session: Option<&str>,
    limit: Duration,
    matches: impl Fn(&Value) -> bool,
) -> Value {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(e) = site_events(hub, session).await.into_iter().find(&matches) {
            return e;
        }
        assert!(Instant::now() < deadline, "no such event after {limit:?}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// The payloads of subscription 1 on `socket` for `span`.
async fn received(socket: &mut common::Socket, span: Duration) -> Vec<Value> {
    let until = tokio::time::Instant::now() + span;
    let mut payloads = Vec::new();
    while let Ok(Some(Ok(m))) = tokio::time::timeout_at(until, socket.next()).await {
        if let Message::Binary(b) = m
            && b.len() > 13
            && b[0] == 1
            && b[1..5] == 1u32.to_le_bytes()
        {
            payloads.push(serde_json::from_slice(&b[13..]).unwrap());
        }
    }
    payloads
}

/// A `/ws` connection at the hub to session `id` as supervisor sam.
async fn hub_socket(hub: SocketAddr, id: &str) -> common::Socket {
    common::open(hub, &format!("?session={id}&token=sup")).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_hub_sees_and_stops_every_machine_of_the_site_through_a_node_and_a_server_lost() {
    let Some(mut nodes) = Bus::cluster("hub-cluster") else {
        return;
    };
    for node in &mut nodes {
        node.start();
    }
    let urls: Vec<String> = nodes.iter().map(Bus::url).collect();
    // Each server knows one node first (round robin) and the others as fallbacks.
    let mut servers: Vec<Server> = (0..SERVERS)
        .map(|i| {
            let mut mine = urls.clone();
            mine.rotate_left(i % 3);
            Server::start(&format!("m{i}"), &mine.join(","), &nodes[0].dir)
        })
        .collect();
    let hub = hub_on(&[urls[2].clone(), urls[1].clone()].join(",")).await;
    let at = hub.addr;

    // Every session of the site, with its server and state.
    let sessions = until_sessions(at, Duration::from_secs(20), |s| {
        s.len() == SERVERS && s.iter().all(|s| s["state"] == "live")
    })
    .await;
    let mut named: Vec<&str> = sessions
        .iter()
        .map(|s| s["server"].as_str().unwrap())
        .collect();
    named.sort_unstable();
    assert_eq!(named, ["m0", "m1", "m2", "m3", "m4"]);
    for s in &sessions {
        assert_eq!(s["id"], format!("{}.s1", s["server"].as_str().unwrap()));
        assert_eq!(s["machine"], "excavator-cat215");
        assert!(s["status"]["safety"].is_string(), "{s}");
    }
    let servers_listed = site_sessions(at).await["servers"].as_array().unwrap().len();
    assert_eq!(servers_listed, SERVERS);
    // Issue 24 item 1 at the hub: it answers, and is ready (its catalog, the bus).
    let health = common::http(at, "GET", "/healthz", "", "").await;
    assert_eq!(
        (health.status, health.json()["sessions"].clone()),
        (200, json!(SERVERS))
    );
    let ready = common::http(at, "GET", "/readyz", "", "").await;
    assert_eq!(
        ready.status,
        200,
        "{}",
        String::from_utf8_lossy(&ready.body)
    );
    assert_eq!(ready.json()["checks"]["site"]["ok"], true);
    assert_eq!(ready.json()["checks"]["catalog"]["ok"], true);

    relays_a_session(at).await;
    stops_a_machine(at, &servers).await;
    survives_a_node_lost(at, &servers, &mut nodes[0]).await;
    // A server dies: the hub marks it lost within 3 s; the others stay live.
    let victim = servers.iter_mut().find(|s| s.name == "m4").unwrap();
    victim.kill();
    let killed = Instant::now();
    until_sessions(at, Duration::from_secs(3), |s| {
        s.iter().any(|s| s["id"] == "m4.s1" && s["state"] == "lost")
    })
    .await;
    eprintln!(
        "a killed server was lost at the hub after {:?}",
        killed.elapsed()
    );
    let listed = site_sessions(at).await;
    for s in listed["sessions"].as_array().unwrap() {
        let expected = if s["server"] == "m4" { "lost" } else { "live" };
        assert_eq!(s["state"], expected, "{s}");
    }
    assert!(
        listed["alerts"]
            .as_array()
            .unwrap()
            .iter()
            .any(|a| a["kind"] == "lost" && a["session"] == "m4.s1"),
        "{}",
        listed["alerts"]
    );
    hub.shutdown().await;
}

/// Its telemetry relayed from the bus at full rate, over foxglove.websocket.v1.
async fn relays_a_session(at: SocketAddr) {
    // Its telemetry relayed from the bus at full rate (the hub asks for it), over
    // foxglove.websocket.v1; the same channels as the server's own.
    let mut watching = hub_socket(at, "m1.s1").await;
    let info = common::next_text(&mut watching).await;
    assert_eq!(info["op"], "serverInfo");
    assert!(
        info["capabilities"]
            .as_array()
            .unwrap()
            .contains(&json!("services"))
    );
    common::subscribe_topic(&mut watching, "/machine/joints").await;
    let joints = received(&mut watching, Duration::from_secs(3)).await;
    assert!(
        joints.len() >= 60,
        "{} /machine/joints in 3 s through the hub (full rate is 50 Hz)",
        joints.len()
    );
    assert_eq!(joints[0]["measured_rad"].as_array().unwrap().len(), 4);
    // `/scene`: the machine's and the world's models first (made at the hub: too large for
    // a bus message), then what moves, relayed.
    let mut scene = hub_socket(at, "m1.s1").await;
    common::subscribe_topic(&mut scene, "/scene").await;
    let updates = received(&mut scene, Duration::from_secs(2)).await;
    let models: Vec<&Value> = updates[0]["entities"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["models"].as_array().is_some_and(|m| !m.is_empty()))
        .collect();
    assert!(
        models.len() >= 4
            && models
                .iter()
                .all(|e| e["models"][0]["media_type"] == "model/gltf-binary"),
        "the fixed scene's link models: {} of them",
        models.len()
    );
    assert!(updates.len() > 5, "{} /scene updates in 2 s", updates.len());
}

/// A site e-stop from the hub, over REST and over its WebSocket.
async fn stops_a_machine(at: SocketAddr, servers: &[Server]) {
    // A site e-stop from the hub: acknowledged within 100 ms of loopback work (the server's
    // answer), seen on the machine's own stream, raised as an alert at the hub, logged.
    let m3 = servers.iter().find(|s| s.name == "m3").unwrap().addr;
    let mut own = common::connect(m3, None).await;
    common::subscribe_topic(&mut own, "/control/mode").await;
    received(&mut own, Duration::from_millis(300)).await;
    let refused = common::http(at, "POST", "/api/sessions/m3.s1/estop", "", "").await;
    assert_eq!(
        refused.status, 401,
        "an anonymous watcher may not stop a machine"
    );
    let stopped = common::http(
        at,
        "POST",
        "/api/sessions/m3.s1/estop",
        "Authorization: Bearer sup\r\n",
        "",
    )
    .await;
    assert_eq!(
        stopped.status,
        200,
        "{}",
        String::from_utf8_lossy(&stopped.body)
    );
    let answered_ms = stopped.json()["answered_ms"].as_f64().unwrap();
    eprintln!("site e-stop acknowledged in {answered_ms:.1} ms");
    assert!(answered_ms < 100.0, "acknowledged in {answered_ms} ms");
    let modes = received(&mut own, Duration::from_secs(1)).await;
    assert!(
        modes.iter().any(|m| m["safety"] == "e_stopped"),
        "the machine's own stream shows the hub's e-stop: {:?}",
        modes.last()
    );
    until_sessions(at, Duration::from_secs(3), |s| {
        s.iter().any(|s| {
            s["id"] == "m3.s1"
                && s["alerts"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|a| a["kind"] == "e_stopped")
        })
    })
    .await;
    let alerts = site_sessions(at).await["alerts"].clone();
    assert!(
        alerts
            .as_array()
            .unwrap()
            .iter()
            .any(|a| a["session"] == "m3.s1" && a["kind"] == "e_stopped"),
        "{alerts}"
    );
    // The server logged who stopped it, and the hub what it did: both in the site's stream.
    // Kept first, then sent to JetStream and read back by the hub's consumer: seconds on a
    // loaded machine (once over 5 s in a full suite). The e-stop itself was answered above.
    let logged = until_event(at, Some("m3.s1"), EVENT_WAIT, |e| {
        e["action"] == "site_estop"
    })
    .await;
    assert_eq!(logged["principal"], "supervisor sam at hub", "{logged}");
    assert_eq!(logged["server"], "m3");
    until_event(at, None, EVENT_WAIT, |e| {
        e["action"] == "site estop" && e["server"] == "hub"
    })
    .await;
    // The same over the hub's WebSocket, as the console's E-STOP button does it.
    let mut services = hub_socket(at, "m2.s1").await;
    let estop = loop {
        let m = common::next_text(&mut services).await;
        if m["op"] == "advertiseServices" {
            let names: Vec<&str> = m["services"]
                .as_array()
                .unwrap()
                .iter()
                .map(|s| s["name"].as_str().unwrap())
                .collect();
            assert_eq!(names, ["/session/estop", "/session/disable"]);
            break m["services"][0]["id"].as_u64().unwrap() as u32;
        }
    };
    let answer = common::call_service(&mut services, estop, 7).await;
    assert_eq!(answer["ok"], true, "{answer}");
    // A session that is not there: a visible failure, not a hang.
    let nowhere = common::http(
        at,
        "POST",
        "/api/sessions/m9.s1/estop",
        "Authorization: Bearer sup\r\n",
        "",
    )
    .await;
    assert_eq!(
        nowhere.status,
        502,
        "{}",
        String::from_utf8_lossy(&nowhere.body)
    );
}

/// A score kept, then a cluster node lost mid-run.
async fn survives_a_node_lost(at: SocketAddr, servers: &[Server], node: &mut Bus) {
    // A score kept on a server reaches the site's score book.
    let m0 = servers.iter().find(|s| s.name == "m0").unwrap().addr;
    let run = common::http(
        m0,
        "POST",
        "/api/scenarios/line-up/run",
        "Authorization: Bearer tr\r\n",
        r#"{"trainee":"tom"}"#,
    )
    .await;
    assert_eq!(run.status, 200, "{}", String::from_utf8_lossy(&run.body));

    // A cluster node dies mid-run: no session's status is missed for over 3 s at the hub,
    // and events logged meanwhile (connections to every server) are all kept.
    node.kill();
    let killed = Instant::now();
    let killed_ms = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_millis() as i64;
    let mut connections = Vec::new();
    for s in servers {
        connections.push(common::connect(s.addr, None).await);
    }
    let mut oldest = 0u64;
    while killed.elapsed() < Duration::from_secs(6) {
        for s in site_sessions(at).await["sessions"].as_array().unwrap() {
            oldest = oldest.max(s["age_ms"].as_u64().unwrap());
            assert_eq!(s["state"], "live", "{s}");
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    eprintln!("longest status silence at the hub across the node's loss: {oldest} ms");
    assert!(oldest <= 3000, "a status gap of {oldest} ms");
    for s in servers {
        let server = s.name.clone();
        until_event(
            at,
            Some(&format!("{server}.s1")),
            // The hub's consumer is made again once JetStream has its meta leader back: NATS's
            // own election, 0–18 s after the test's window in five runs alone, longer on a
            // loaded machine (once over 30 s in a full suite). Nothing may be lost; how soon
            // is the cluster's.
            Duration::from_secs(90),
            |e| e["action"] == "connect" && e["at_ms"].as_i64().unwrap() >= killed_ms,
        )
        .await;
        eprintln!(
            "{server}'s connect event at the hub {:?} after the node was killed",
            killed.elapsed()
        );
    }
    // The score reaches the hub's score book through the stream (its consumer made again on
    // a node that stayed up, where the killed node had it).
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let scores = common::http(
            at,
            "GET",
            "/api/trainees/tom/scores",
            "Authorization: Bearer sup\r\n",
            "",
        )
        .await;
        assert_eq!(scores.status, 200);
        let sets = scores.json()["scores"].clone();
        if sets
            .as_array()
            .unwrap()
            .iter()
            .any(|s| s["server_name"] == "m0" && s["trainee"] == "tom")
        {
            eprintln!(
                "the score reached the hub {:?} after the node was killed",
                killed.elapsed()
            );
            break;
        }
        assert!(
            Instant::now() < deadline,
            "no score of tom at the hub: {sets}"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    drop(connections);
}
