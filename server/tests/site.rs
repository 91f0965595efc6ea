//! Issue 21 (items 1–3, in part): a server joins its site on a real `nats-server` (Debian's,
//! started here on loopback): each session's status at 1 Hz and its telemetry downsampled to
//! 10 Hz, read by a NATS client of the test's own; an e-stop by request/reply from the site,
//! answered within 100 ms and seen on the machine's own stream; a bus that is down at the
//! start or lost later changes nothing but `site`, and the server joins when it comes back.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

mod common;
mod nats;

use futures_util::StreamExt as _;
use hydrotwin::serve::site::SiteConfig;
use hydrotwin::serve::{Running, ServeConfig};
use nats::{Bus, free_port};
use serde_json::{Value, json};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// A server with one simulated excavator that joins site `test` as `alpha` on `bus`.
async fn server_on(bus: &Bus) -> Running {
    server_with(SiteConfig::new(&bus.url(), "test", "alpha")).await
}

/// A server with one simulated excavator that joins the site `site` names.
async fn server_with(site: SiteConfig) -> Running {
    hydrotwin::serve::start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        site: Some(site),
        ..ServeConfig::default()
    })
    .await
    .unwrap()
}

/// The first session as `GET /api/sessions` describes it.
async fn described(addr: SocketAddr) -> Value {
    let answer = common::http(addr, "GET", "/api/sessions", "", "").await;
    assert_eq!(answer.status, 200);
    answer.json()["sessions"][0].clone()
}

/// Waits up to `limit` for the first session's `site` to read `state`; how long it took.
async fn site_reads(addr: SocketAddr, state: &str, limit: Duration) -> Duration {
    let started = Instant::now();
    loop {
        let s = described(addr).await;
        if s["site"] == state {
            return started.elapsed();
        }
        assert!(
            started.elapsed() < limit,
            "site is {} after {limit:?}, not {state}",
            s["site"]
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The actions of the events in the site's event stream, oldest first.
async fn streamed_actions(client: &async_nats::Client) -> Vec<String> {
    let js = async_nats::jetstream::new(client.clone());
    // After a node is lost, JetStream answers once the cluster has a meta leader again
    // (NATS's election: seconds, longer on a loaded machine): asked again until then.
    let deadline = Instant::now() + Duration::from_secs(60);
    let (stream, last) = loop {
        let asked = async {
            let mut stream = js.get_stream("HYDROTWIN_EVENTS_test").await.ok()?;
            let last = stream.info().await.ok()?.state.last_sequence;
            Some((stream, last))
        };
        if let Some(found) = asked.await {
            break found;
        }
        assert!(Instant::now() < deadline, "the event stream did not answer");
        tokio::time::sleep(Duration::from_millis(500)).await;
    };
    let mut actions = Vec::new();
    for seq in 1..=last {
        if let Ok(m) = stream.get_raw_message(seq).await {
            assert_eq!(m.subject.as_str(), "hydrotwin.test.alpha.events");
            let event: Value = serde_json::from_slice(&m.payload).unwrap();
            assert_eq!(event["kind"], "event", "{event}");
            assert_eq!(event["server_name"], "alpha");
            actions.push(event["action"].as_str().unwrap().to_owned());
        }
    }
    actions
}

/// Waits up to 5 s for the site's event stream to hold `action`.
async fn streamed(client: &async_nats::Client, action: &str) {
    streamed_times(client, action, 1).await;
}

/// Waits up to 5 s for the site's event stream to hold `action` `times` times.
async fn streamed_times(client: &async_nats::Client, action: &str, times: usize) {
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        let actions = streamed_actions(client).await;
        if actions.iter().filter(|a| *a == action).count() >= times {
            return;
        }
        assert!(Instant::now() < deadline, "{action} not in {actions:?}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Waits for the server at `addr` to read `connected`, then for a status of its session on
/// `bus` within 3 s: the test's client and that status.
async fn joined(bus: &Bus, addr: SocketAddr) -> (async_nats::Client, Value) {
    site_reads(addr, "connected", Duration::from_secs(5)).await;
    let client = watcher(bus).await;
    let mut status = client
        .subscribe("hydrotwin.test.alpha.s1.status")
        .await
        .unwrap();
    let m = tokio::time::timeout(Duration::from_secs(3), status.next())
        .await
        .expect("a status within 3 s of joining")
        .unwrap();
    (client, serde_json::from_slice(&m.payload).unwrap())
}

/// The test's own client of the bus.
async fn watcher(bus: &Bus) -> async_nats::Client {
    async_nats::connect(bus.url()).await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_publishes_status_and_telemetry_and_is_stopped_from_the_site() {
    let Some(mut bus) = Bus::new("publish") else {
        return;
    };
    bus.start();
    let server = server_on(&bus).await;
    let client = watcher(&bus).await;
    let mut messages = client.subscribe("hydrotwin.test.alpha.>").await.unwrap();
    site_reads(server.addr, "connected", Duration::from_secs(5)).await;
    // 3 s of what the server publishes.
    let (mut statuses, mut joints) = (Vec::new(), 0);
    let until = tokio::time::Instant::now() + Duration::from_secs(3);
    while let Ok(Some(m)) = tokio::time::timeout_at(until, messages.next()).await {
        let payload: Value = serde_json::from_slice(&m.payload).unwrap();
        match m.subject.as_str() {
            "hydrotwin.test.alpha.s1.status" => statuses.push(payload),
            "hydrotwin.test.alpha.s1.topic.machine.joints" => {
                assert_eq!(payload["measured_rad"].as_array().unwrap().len(), 4);
                joints += 1;
            }
            _ => {}
        }
    }
    assert!(
        (2..=4).contains(&statuses.len()),
        "{} statuses in 3 s, at 1 Hz",
        statuses.len()
    );
    let status = &statuses[0];
    assert_eq!(status["machine"], "excavator-cat215");
    assert_eq!(status["server"], "alpha");
    assert_eq!(status["site_name"], "test");
    assert_eq!(status["site"], "connected");
    assert!(status["status"]["safety"].is_string(), "{status}");
    assert!(
        (20..=40).contains(&joints),
        "{joints} /machine/joints in 3 s, at 10 Hz"
    );

    // An e-stop from anywhere on the site: answered at once, and the machine's own stream
    // (its WebSocket's /control/mode) says so.
    let mut socket = common::connect(server.addr, None).await;
    common::subscribe_topic(&mut socket, "/control/mode").await;
    let started = Instant::now();
    let reply = client
        .request(
            "hydrotwin.test.alpha.s1.safety",
            json!({"command": "estop"}).to_string().into(),
        )
        .await
        .unwrap();
    let took = started.elapsed();
    let answer: Value = serde_json::from_slice(&reply.payload).unwrap();
    assert_eq!(answer["ok"], true, "{answer}");
    assert!(took < Duration::from_millis(100), "answered in {took:?}");
    let mut seen = false;
    let until = Instant::now() + Duration::from_secs(3);
    while !seen && Instant::now() < until {
        let Ok(Some(Ok(m))) = tokio::time::timeout(Duration::from_secs(1), socket.next()).await
        else {
            continue;
        };
        if let tokio_tungstenite::tungstenite::Message::Binary(b) = m
            && b.len() > 13
            && b[0] == 1
            && let Ok(payload) = serde_json::from_slice::<Value>(&b[13..])
        {
            seen = payload["safety"] == "e_stopped";
        }
    }
    assert!(seen, "the machine's stream shows the site's e-stop");
    // And the site's event stream keeps it (JetStream: durable, site-wide).
    streamed(&client, "site_estop").await;
    // Bad requests are answered in words, and change nothing.
    for (subject, body, says) in [
        (
            "hydrotwin.test.alpha.s1.safety",
            json!({"command": "dance"}),
            "expected",
        ),
        (
            "hydrotwin.test.alpha.s99.safety",
            json!({"command": "estop"}),
            "no session",
        ),
    ] {
        let reply = client
            .request(subject, body.to_string().into())
            .await
            .unwrap();
        let answer: Value = serde_json::from_slice(&reply.payload).unwrap();
        assert_eq!(answer["ok"], false, "{answer}");
        assert!(answer["error"].as_str().unwrap().contains(says), "{answer}");
    }
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_bus_down_or_lost_changes_nothing_but_site_and_the_server_joins_when_it_is_back() {
    let Some(mut bus) = Bus::new("lost") else {
        return;
    };
    // Started while the bus is down: it works alone.
    let server = server_on(&bus).await;
    let addr = server.addr;
    site_reads(addr, "lost", Duration::from_secs(1)).await;
    // An event while the bus is down (a client connects): kept, and sent once it is up.
    let socket = common::connect(addr, None).await;
    let time_s = |s: &Value| s["status"]["time_s"].as_f64().unwrap_or(0.0);
    let before = time_s(&described(addr).await);
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert!(
        time_s(&described(addr).await) > before + 0.3,
        "the loop runs"
    );
    // The bus comes up: the server joins by itself.
    bus.start();
    let (client, _) = joined(&bus, addr).await;
    streamed(&client, "connect").await;
    drop(socket);
    drop(client);
    // Lost: within 3 s the session says so; its loop goes on, its safety state as it was.
    let safety = described(addr).await["status"]["safety"].clone();
    bus.kill();
    let took = site_reads(addr, "lost", Duration::from_secs(3)).await;
    eprintln!("site lost seen after {took:?}");
    // An event while it is lost: sent when it is back, nothing lost.
    let socket = common::connect(addr, None).await;
    let before = time_s(&described(addr).await);
    tokio::time::sleep(Duration::from_millis(500)).await;
    let after = described(addr).await;
    assert!(time_s(&after) > before + 0.3, "the loop runs: {after}");
    assert_eq!(
        after["status"]["safety"], safety,
        "the bus is not the loop's"
    );
    // Back: joined again, publishing.
    bus.start();
    let (client, status) = joined(&bus, addr).await;
    assert_eq!(status["site"], "connected");
    streamed_times(&client, "connect", 2).await;
    drop(socket);
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cluster_node_lost_leaves_no_status_gap_and_no_event_lost() {
    let _one = ONE_CLUSTER.lock().await;
    let Some(mut nodes) = Bus::cluster("site-cluster") else {
        return;
    };
    for node in &mut nodes {
        node.start();
    }
    // The server knows only the first node; it learns the others from the cluster.
    let mut site = SiteConfig::new(&nodes[0].url(), "test", "alpha");
    site.stream_replicas = 3;
    let server = server_with(site).await;
    let addr = server.addr;
    // A watcher on the third node, which stays up.
    site_reads(addr, "connected", Duration::from_secs(5)).await;
    let client = async_nats::connect(nodes[2].url()).await.unwrap();
    let mut statuses = client
        .subscribe("hydrotwin.test.alpha.s1.status")
        .await
        .unwrap();
    tokio::time::timeout(Duration::from_secs(10), statuses.next())
        .await
        .expect("a status through the cluster")
        .unwrap();
    // Its events reach the three-replica stream (the cluster's JetStream takes a few
    // seconds to elect its leaders).
    let first = common::connect(addr, None).await;
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let js = async_nats::jetstream::new(client.clone());
        if let Ok(mut stream) = js.get_stream("HYDROTWIN_EVENTS_test").await
            && let Ok(info) = stream.info().await
        {
            assert_eq!(info.config.num_replicas, 3);
            if info.state.messages >= 1 {
                break;
            }
        }
        assert!(Instant::now() < deadline, "no event in the stream");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    // The node the server joined by dies; events go on being logged.
    nodes[0].kill();
    let killed = Instant::now();
    let second = common::connect(addr, None).await;
    let mut last = Instant::now();
    let mut longest = Duration::ZERO;
    while killed.elapsed() < Duration::from_secs(6) {
        match tokio::time::timeout(Duration::from_millis(500), statuses.next()).await {
            Ok(Some(_)) => {
                longest = longest.max(last.elapsed());
                last = Instant::now();
            }
            Ok(None) => panic!("the watcher's subscription ended"),
            Err(_) => {}
        }
    }
    longest = longest.max(last.elapsed());
    eprintln!("longest status gap across the node's loss: {longest:?}");
    assert!(
        longest <= Duration::from_secs(3),
        "a status gap of {longest:?}"
    );
    // Both connections' events are in the stream, none lost.
    streamed_times(&client, "connect", 2).await;
    drop((first, second));
    server.shutdown().await;
}

/// A server of site `test` named `name` whose session drives the real machine at
/// `machine` (nothing answers there: the lease is what is tested), with operator token
/// `op-<name>`; its data directory holds the machine link's key.
/// Held by a test that runs a three-node cluster: one at a time on two cores.
static ONE_CLUSTER: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// Waits up to 30 s for a three-node cluster's JetStream to make a stream of three copies.
async fn jetstream_ready(url: &str) {
    let js = async_nats::jetstream::new(async_nats::connect(url).await.unwrap());
    let deadline = Instant::now() + Duration::from_secs(30);
    while js
        .get_or_create_stream(async_nats::jetstream::stream::Config {
            name: "READY".into(),
            subjects: vec!["ready".into()],
            num_replicas: 3,
            ..Default::default()
        })
        .await
        .is_err()
    {
        assert!(
            Instant::now() < deadline,
            "the cluster's JetStream is not up"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// [`server_of_machine`], joined to the bus at `url` (`bus`'s own, a link to it, or a
/// cluster's nodes), the site's streams and bucket with `replicas` copies.
async fn server_of_machine_on(
    (url, replicas): (&str, usize),
    bus: &Bus,
    name: &str,
    machine: SocketAddr,
) -> (Running, PathBuf) {
    use hydrotwin::serve::auth::{Role, TokenEntry};
    let dir = bus.dir.join(format!("server-{name}"));
    std::fs::create_dir_all(dir.join("link-keys")).unwrap();
    hydrotwin::hardware::protocol::LinkKey::write_new(&dir.join("link-keys/excavator-cat215.key"))
        .unwrap();
    let spec: hydrotwin::serve::spec::SessionSpec =
        serde_json::from_value(json!({"backend": "hardware", "address": machine.to_string()}))
            .unwrap();
    let server = hydrotwin::serve::start(ServeConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        sessions: vec![spec],
        data_dir: Some(dir.clone()),
        tokens: vec![TokenEntry {
            token: format!("op-{name}"),
            role: Role::Operator,
            name: format!("operator-{name}"),
        }],
        site: Some(SiteConfig {
            stream_replicas: replicas,
            ..SiteConfig::new(url, "test", name)
        }),
        ..ServeConfig::default()
    })
    .await
    .unwrap();
    (server, dir)
}

/// Issue 21 item 3: a machine has one operator site-wide. Two servers, on two nodes of a
/// three-node cluster, whose sessions drive the same machine; their operators ask for the lease at once: exactly one gets it, the
/// other is told who holds it; once the holder gives it back, the other gets it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_operators_racing_on_two_servers_for_one_machine_one_wins() {
    let _one = ONE_CLUSTER.lock().await;
    let Some(mut nodes) = Bus::cluster("lease") else {
        return;
    };
    for node in &mut nodes {
        node.start();
    }
    // The cluster's JetStream elects its leaders first (a few seconds).
    jetstream_ready(&nodes[2].url()).await;
    // Each server on a node of its own; the bucket with three copies.
    let machine: SocketAddr = format!("127.0.0.1:{}", free_port()).parse().unwrap();
    let (alpha, _) = server_of_machine_on((&nodes[0].url(), 3), &nodes[0], "alpha", machine).await;
    let (beta, _) = server_of_machine_on((&nodes[1].url(), 3), &nodes[1], "beta", machine).await;
    site_reads(alpha.addr, "connected", Duration::from_secs(5)).await;
    site_reads(beta.addr, "connected", Duration::from_secs(5)).await;
    // The servers make the bucket when they join; its three copies elect a leader.
    let js = async_nats::jetstream::new(async_nats::connect(nodes[2].url()).await.unwrap());
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        if let Ok(stream) = js.get_stream("KV_hydrotwin_leases_test").await
            && let Ok(info) = stream.get_info().await
            && info
                .cluster
                .is_some_and(|c| c.leader.is_some() && c.replicas.len() == 2)
        {
            break;
        }
        assert!(Instant::now() < deadline, "the lease bucket has no leader");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let (mut a, a_ids) = common::open_services(alpha.addr, Some("op-alpha")).await;
    let (mut b, b_ids) = common::open_services(beta.addr, Some("op-beta")).await;
    let acquire = "/session/lease_acquire";
    let (won_a, won_b) = tokio::join!(
        common::call_service(&mut a, a_ids[acquire], 1),
        common::call_service(&mut b, b_ids[acquire], 1)
    );
    let won = |answer: &Value| answer["ok"] == true;
    assert!(
        won(&won_a) != won(&won_b),
        "exactly one wins: {won_a} / {won_b}"
    );
    let winner_addr = if won(&won_a) { alpha.addr } else { beta.addr };
    let (winner, loser, mut winner_socket, winner_ids, mut loser_socket, loser_ids) = if won(&won_a)
    {
        (won_a, won_b, a, a_ids, b, b_ids)
    } else {
        (won_b, won_a, b, b_ids, a, a_ids)
    };
    assert!(
        loser["message"]
            .as_str()
            .is_some_and(|m| m.contains("holds this machine on server")),
        "the loser is told who holds it: {loser} (the winner: {winner})"
    );
    // The holder keeps it while it is active (heartbeats), past the bucket's lease timeout.
    for call in 2..6 {
        tokio::time::sleep(Duration::from_millis(600)).await;
        let renewed = common::call_service(&mut winner_socket, winner_ids[acquire], call).await;
        assert_eq!(renewed["ok"], true, "{renewed}");
    }
    let still = common::call_service(&mut loser_socket, loser_ids[acquire], 10).await;
    assert_ne!(still["ok"], true, "{still}");
    // Given back: the other operator gets it.
    let released =
        common::call_service(&mut winner_socket, winner_ids["/session/lease_release"], 20).await;
    assert_eq!(released["ok"], true, "{released}");
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut call = 30;
    loop {
        let answer = common::call_service(&mut loser_socket, loser_ids[acquire], call).await;
        if answer["ok"] == true {
            break;
        }
        assert!(Instant::now() < deadline, "never given: {answer}");
        call += 1;
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    // Now the first operator is the one refused; and with the bus lost, no new lease is
    // given on its server, while the holder's goes on.
    let refused = common::call_service(&mut winner_socket, winner_ids[acquire], 100).await;
    assert_ne!(refused["ok"], true, "{refused}");
    for node in &mut nodes {
        node.kill();
    }
    site_reads(winner_addr, "lost", Duration::from_secs(3)).await;
    let refused = common::call_service(&mut winner_socket, winner_ids[acquire], 101).await;
    assert!(
        refused["message"]
            .as_str()
            .is_some_and(|m| m.contains("site bus is lost")),
        "{refused}"
    );
    let renewed = common::call_service(&mut loser_socket, loser_ids[acquire], 102).await;
    assert_eq!(renewed["ok"], true, "the holder's lease goes on: {renewed}");
    alpha.shutdown().await;
    beta.shutdown().await;
}

/// A TCP forwarder on loopback to `to`, which the test can cut (every connection through it
/// dropped, nothing accepted) and mend (on the same port): one server's own link to the bus.
struct Link {
    port: u16,
    to: SocketAddr,
    tasks: std::sync::Arc<std::sync::Mutex<Vec<tokio::task::JoinHandle<()>>>>,
}

impl Link {
    async fn new(to: SocketAddr) -> Self {
        let link = Self {
            port: free_port(),
            to,
            tasks: std::sync::Arc::default(),
        };
        link.mend().await;
        link
    }

    fn url(&self) -> String {
        format!("nats://127.0.0.1:{}", self.port)
    }

    async fn mend(&self) {
        let listener = tokio::net::TcpListener::bind(("127.0.0.1", self.port))
            .await
            .unwrap();
        let (to, tasks) = (self.to, std::sync::Arc::clone(&self.tasks));
        let accepting = tokio::spawn(async move {
            while let Ok((mut inbound, _)) = listener.accept().await {
                let forward = tokio::spawn(async move {
                    if let Ok(mut outbound) = tokio::net::TcpStream::connect(to).await {
                        let _ = tokio::io::copy_bidirectional(&mut inbound, &mut outbound).await;
                    }
                });
                tasks.lock().unwrap().push(forward);
            }
        });
        self.tasks.lock().unwrap().push(accepting);
    }

    fn cut(&self) {
        for task in self.tasks.lock().unwrap().drain(..) {
            task.abort();
        }
    }
}

/// Issue 21 item 3, the keeper: a holder whose server lost the bus for longer than the lease
/// timeout loses the machine to an operator on another server; when its bus is back, its
/// server finds the site's key taken, revokes the local lease and disables the session — one
/// operator per machine, even across a partition.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_holder_cut_off_past_the_timeout_loses_the_machine_and_is_revoked_when_back() {
    let Some(mut bus) = Bus::new("takeover") else {
        return;
    };
    bus.start();
    let node: SocketAddr = format!("127.0.0.1:{}", bus.port).parse().unwrap();
    let alpha_link = Link::new(node).await;
    let machine: SocketAddr = format!("127.0.0.1:{}", free_port()).parse().unwrap();
    // Alpha reaches the bus only through its link; beta directly.
    let (alpha, _) = server_of_machine_on((&alpha_link.url(), 1), &bus, "alpha", machine).await;
    let (beta, _) = server_of_machine_on((&bus.url(), 1), &bus, "beta", machine).await;
    site_reads(alpha.addr, "connected", Duration::from_secs(5)).await;
    site_reads(beta.addr, "connected", Duration::from_secs(5)).await;
    let (mut a, a_ids) = common::open_services(alpha.addr, Some("op-alpha")).await;
    let (mut b, b_ids) = common::open_services(beta.addr, Some("op-beta")).await;
    let acquire = "/session/lease_acquire";
    let got = common::call_service(&mut a, a_ids[acquire], 1).await;
    assert_eq!(got["ok"], true, "{got}");
    // Alpha's link is cut; its operator stays active (heartbeats) past the lease timeout
    // (2 s): the site's key expires, and beta's operator gets the machine.
    alpha_link.cut();
    site_reads(alpha.addr, "lost", Duration::from_secs(5)).await;
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut call = 10;
    loop {
        let held = common::call_service(&mut a, a_ids[acquire], call).await;
        assert_eq!(held["ok"], true, "alpha's lease goes on locally: {held}");
        let taken = common::call_service(&mut b, b_ids[acquire], call).await;
        if taken["ok"] == true {
            break;
        }
        assert!(Instant::now() < deadline, "beta never got it: {taken}");
        call += 1;
        tokio::time::sleep(Duration::from_millis(400)).await;
    }
    // The link is back: alpha's keeper finds the key taken and revokes alpha's lease, though
    // its operator goes on heartbeating; asking again, alpha's operator is told who holds it.
    alpha_link.mend().await;
    let deadline = Instant::now() + Duration::from_secs(10);
    let refused = loop {
        let renewed = common::call_service(&mut a, a_ids[acquire], call).await;
        if renewed["ok"] != true {
            break renewed;
        }
        assert!(
            Instant::now() < deadline,
            "alpha's lease was not revoked: {renewed}"
        );
        call += 1;
        tokio::time::sleep(Duration::from_millis(300)).await;
    };
    assert_eq!(described(alpha.addr).await["site"], "connected");
    assert!(
        refused["message"]
            .as_str()
            .is_some_and(|m| m.contains("holds this machine on server beta")),
        "{refused}"
    );
    let held = common::call_service(&mut b, b_ids[acquire], 101).await;
    assert_eq!(held["ok"], true, "beta holds it: {held}");
    alpha.shutdown().await;
    beta.shutdown().await;
}
