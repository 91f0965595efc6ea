//! The site bus (NATS, `async-nats`): a server that joins a site (`serve --nats URL --site
//! NAME --server-name NAME`) publishes, from this side only, each session's status at 1 Hz
//! on `hydrotwin.<site>.<server>.<session>.status` and its telemetry, the topics' payloads
//! downsampled to `telemetry_rate_hz` (`/events` whole), on
//! `hydrotwin.<site>.<server>.<session>.topic.<topic>` (`/machine/joints` →
//! `topic.machine.joints`); and answers e-stop and disable requests from anywhere on the
//! site on `hydrotwin.<site>.<server>.<session>.safety` (`{"command":"estop"|"disable"}`,
//! optionally `"by"`: who asks, for the event log),
//! which go to the loop by its safety path, never behind input. Every event the server
//! logs (who did what, and what the machines did) and every score it keeps go to the site's
//! JetStream streams `HYDROTWIN_EVENTS_<site>` (`hydrotwin.<site>.<server>.events`) and
//! `HYDROTWIN_SCORES_<site>` (`….scores`): durable, site-wide, replayable; kept in order
//! while the bus is away (up to [`SPOOL_MAX`]) and sent once it is back, each once
//! (JetStream's de-duplication by message id).
//!
//! A machine has one operator site-wide: a new operator's lease is also claimed in the
//! site's key-value bucket `hydrotwin_leases_<site>` (`create`, or compare-and-set for this
//! session's own key), under the machine's name (`machine-<address>` for a real machine,
//! `<server>-<session>` for a simulated one); a keeper refreshes it while the lease is held
//! (the bucket forgets a key after the lease timeout) and deletes it when it goes. Two
//! operators racing on two servers for one machine: one wins. While the bus is lost no new
//! lease is given (a held one goes on).
//!
//! Each server also says it is there, at 1 Hz, on `hydrotwin.<site>.<server>.server`
//! (`{"server", "site", "sessions": [ids], "server_run", "at_ms"}`): the hub learns from it
//! which sessions have ended. A hub that relays a session to its supervisors asks for its
//! telemetry at full rate by publishing on `….<session>.watch` (at least every
//! [`WATCH_FOR`]`/ 3`); telemetry messages carry their Unix time in the
//! [`UNIX_NS_HEADER`] header.
//!
//! The control loops never touch the bus: the bridge reads the sessions' published frames
//! as any client does. A bus that is lost or not up yet changes nothing but `site` in each
//! session's description (`connected` or `lost`); the client keeps trying (every 0.25 s,
//! backing off to 2 s) and, once back, publishes again (nothing is queued while lost: the
//! next status is the news).

use crate::AppState;
use crate::session::LiveSession;
use hydrotwin_session::live::SessionCommand;
use serde_json::{Value, json};
use std::collections::HashSet;
use std::sync::{Arc, OnceLock};
use std::time::Duration;

/// How often each session's status is published.
pub const STATUS_EVERY: Duration = Duration::from_secs(1);
/// Most events and scores held while the bus is away; past it the oldest go (counted).
pub const SPOOL_MAX: usize = 100_000;
/// A session's telemetry goes at full rate for this long after a hub asked (`….watch`).
pub const WATCH_FOR: Duration = Duration::from_secs(3);
/// The header of a telemetry message that carries its Unix time, ns.
pub const UNIX_NS_HEADER: &str = "Hydrotwin-Unix-Ns";

/// `site` of the serve config: where the site's bus is and who this server is on it.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct SiteConfig {
    /// The bus: `nats://HOST:PORT`, or several, comma-separated (a cluster's nodes).
    pub url: String,
    /// The site's name (letters, digits, `-` and `_`: a subject token).
    pub site: String,
    /// This server's name on the site (the same characters).
    pub server_name: String,
    /// A token the bus takes.
    #[serde(default)]
    pub token: Option<String>,
    /// A user and password the bus takes.
    #[serde(default)]
    pub user: Option<String>,
    /// The user's password.
    #[serde(default)]
    pub password: Option<String>,
    /// Refuse a bus that does not speak TLS.
    #[serde(default)]
    pub tls_required: bool,
    /// The CA certificate (PEM) to trust the bus's TLS certificate by.
    #[serde(default)]
    pub tls_ca_file: Option<std::path::PathBuf>,
    /// Telemetry published per session, Hz (`/events` whole).
    #[serde(default = "default_telemetry_rate_hz")]
    pub telemetry_rate_hz: f64,
    /// Replicas of the site's event and score streams (3 on a three-node cluster).
    #[serde(default = "default_stream_replicas")]
    pub stream_replicas: usize,
}

fn default_stream_replicas() -> usize {
    1
}

fn default_telemetry_rate_hz() -> f64 {
    10.0
}

/// A subject token: letters, digits, `-` and `_`, not empty.
fn token(what: &str, value: &str) -> Result<(), String> {
    if value.is_empty()
        || !value
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        return Err(format!(
            "{what} = {value:?}: expected letters, digits, '-' and '_' (a NATS subject token)"
        ));
    }
    Ok(())
}

impl SiteConfig {
    /// The site `site` on the bus at `url`, this server named `server_name`, the rest by
    /// default.
    pub fn new(url: &str, site: &str, server_name: &str) -> Self {
        Self {
            url: url.to_owned(),
            site: site.to_owned(),
            server_name: server_name.to_owned(),
            token: None,
            user: None,
            password: None,
            tls_required: false,
            tls_ca_file: None,
            telemetry_rate_hz: default_telemetry_rate_hz(),
            stream_replicas: default_stream_replicas(),
        }
    }

    /// Checks the names, the address and the rate.
    pub fn check(&self) -> Result<(), String> {
        token("site", &self.site)?;
        token("server_name", &self.server_name)?;
        if self.url.trim().is_empty() {
            return Err("site url: empty (nats://HOST:PORT)".into());
        }
        if !(1..=5).contains(&self.stream_replicas) {
            return Err(format!(
                "site stream_replicas = {}: expected 1 to 5",
                self.stream_replicas
            ));
        }
        if self.user.is_some() != self.password.is_some() {
            return Err("site user and password: both or neither".into());
        }
        if !(self.telemetry_rate_hz.is_finite() && (0.1..=1000.0).contains(&self.telemetry_rate_hz))
        {
            return Err(format!(
                "site telemetry_rate_hz = {}: expected 0.1 to 1000",
                self.telemetry_rate_hz
            ));
        }
        Ok(())
    }

    /// `hydrotwin.<site>.<server>.<session>.<leaf>`.
    pub fn subject(&self, session: &str, leaf: &str) -> String {
        format!(
            "hydrotwin.{}.{}.{session}.{leaf}",
            self.site, self.server_name
        )
    }

    /// The subject of a topic's telemetry: `/machine/joints` → `…topic.machine.joints`.
    pub fn topic_subject(&self, session: &str, topic: &str) -> String {
        let path = topic.trim_matches('/').replace('/', ".");
        self.subject(session, &format!("topic.{path}"))
    }
}

/// Where this server stands with its site.
pub struct SiteLink {
    /// The settings.
    pub config: SiteConfig,
    client: OnceLock<async_nats::Client>,
    /// The site's lease bucket, once made.
    leases: tokio::sync::OnceCell<async_nats::jetstream::kv::Store>,
    /// The lease keys this server holds, by session.
    held: std::sync::Mutex<std::collections::HashMap<String, HeldLease>>,
    /// How long the bucket keeps a key its holder does not refresh.
    lease_ttl: Duration,
    /// Until when each session's telemetry goes at full rate (a hub relays it).
    watched: std::sync::Mutex<std::collections::HashMap<String, std::time::Instant>>,
}

impl SiteLink {
    /// Not joined yet; leases forgotten `lease_ttl` after their last refresh.
    pub fn new(config: SiteConfig, lease_ttl: Duration) -> Self {
        Self {
            config,
            client: OnceLock::new(),
            leases: tokio::sync::OnceCell::new(),
            held: std::sync::Mutex::new(std::collections::HashMap::new()),
            lease_ttl,
            watched: std::sync::Mutex::new(std::collections::HashMap::new()),
        }
    }

    /// The bus client, once [`SiteLink::connect`]ed.
    pub(crate) fn client(&self) -> Option<&async_nats::Client> {
        self.client.get()
    }

    /// Connects in the background (returns at once; the bus may be down) and keeps the client.
    pub(crate) async fn connect(&self) -> Result<async_nats::Client, String> {
        let addresses = self
            .config
            .url
            .split(',')
            .map(|u| u.trim().parse::<async_nats::ServerAddr>())
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| format!("site url {}: {e}", self.config.url))?;
        let client = options(&self.config)
            .connect(addresses)
            .await
            .map_err(|e| format!("site url {}: {e}", self.config.url))?;
        let _ = self.client.set(client.clone());
        Ok(client)
    }

    /// Whether a hub relays `session` now (its telemetry then goes at full rate).
    fn is_watched(&self, session: &str) -> bool {
        self.watched.lock().is_ok_and(|w| {
            w.get(session)
                .is_some_and(|until| *until > std::time::Instant::now())
        })
    }

    /// The name of `session`'s machine in the lease bucket.
    fn lease_key(&self, session: &LiveSession) -> String {
        if session.info.lease_key.is_empty() {
            format!("{}-{}", self.config.server_name, session.id())
        } else {
            session.info.lease_key.clone()
        }
    }

    /// The site's lease bucket (its stream made here: Debian's nats-server 2.9 answers
    /// `create_key_value` in a form the client cannot read).
    async fn leases(&self) -> Result<&async_nats::jetstream::kv::Store, String> {
        use async_nats::jetstream::{self, stream};
        self.leases
            .get_or_try_init(|| async {
                let client = self.connected().ok_or("the site bus is lost")?.clone();
                let js = jetstream::new(client);
                let bucket = format!("hydrotwin_leases_{}", self.config.site);
                js.get_or_create_stream(stream::Config {
                    name: format!("KV_{bucket}"),
                    subjects: vec![format!("$KV.{bucket}.>")],
                    max_messages_per_subject: 1,
                    allow_rollup: true,
                    deny_delete: true,
                    allow_direct: true,
                    discard: stream::DiscardPolicy::New,
                    max_age: self.lease_ttl,
                    num_replicas: self.config.stream_replicas,
                    ..Default::default()
                })
                .await
                .map_err(|e| format!("the site's lease bucket: {e}"))?;
                js.get_key_value(bucket)
                    .await
                    .map_err(|e| format!("the site's lease bucket: {e}"))
            })
            .await
    }

    /// Claims `session`'s machine site-wide for `operator` (a new holder of its lease): refused
    /// while another server's operator holds it, or while the bus is lost.
    pub async fn claim(&self, session: &LiveSession, operator: &str) -> Result<(), String> {
        use async_nats::jetstream::kv::{CreateErrorKind, Operation};
        let kv = self.leases().await?;
        if self.connected().is_none() {
            return Err("the site bus is lost: no new operator until it is back".into());
        }
        let key = self.lease_key(session);
        let value = json!({"server": self.config.server_name, "session": session.id(),
                           "operator": operator})
        .to_string()
        .into_bytes();
        let revision = match kv.create(&key, value.clone().into()).await {
            Ok(revision) => revision,
            Err(e) if e.kind() == CreateErrorKind::AlreadyExists => {
                let entry = kv
                    .entry(&key)
                    .await
                    .map_err(|e| format!("the site's lease: {e}"))?
                    .filter(|e| e.operation == Operation::Put)
                    .ok_or("the site's lease changed meanwhile: try again")?;
                let holder: Value = serde_json::from_slice(&entry.value).unwrap_or(Value::Null);
                let ours = holder["server"] == self.config.server_name.as_str()
                    && holder["session"] == session.id();
                if !ours {
                    return Err(format!(
                        "operator {} holds this machine on server {} (session {})",
                        holder["operator"].as_str().unwrap_or("?"),
                        holder["server"].as_str().unwrap_or("?"),
                        holder["session"].as_str().unwrap_or("?")
                    ));
                }
                kv.update(&key, value.clone().into(), entry.revision)
                    .await
                    .map_err(|e| format!("the site's lease: {e}"))?
            }
            Err(e) => return Err(format!("the site's lease: {e}")),
        };
        if let Ok(mut held) = self.held.lock() {
            held.insert(
                session.id().to_owned(),
                HeldLease {
                    key,
                    revision,
                    value,
                },
            );
        }
        Ok(())
    }

    /// `connected`, or `lost` (not up yet, or gone: the client keeps trying).
    pub fn state(&self) -> &'static str {
        match self.client.get().map(async_nats::Client::connection_state) {
            Some(async_nats::connection::State::Connected) => "connected",
            _ => "lost",
        }
    }

    /// Adds to a session's description where this server stands with its site: `site`
    /// (`connected` or `lost`), `site_name` and `server` (its name on the site).
    pub fn annotate(&self, description: &mut Value) {
        if let Some(o) = description.as_object_mut() {
            o.insert("site".into(), json!(self.state()));
            o.insert("site_name".into(), json!(self.config.site));
            o.insert("server".into(), json!(self.config.server_name));
        }
    }

    /// Adds `site_name` and `server` to what goes to the site's streams.
    fn annotate_kept(&self, kept: &mut Value) {
        if let Some(o) = kept.as_object_mut() {
            o.insert("site_name".into(), json!(self.config.site));
            o.insert("server_name".into(), json!(self.config.server_name));
        }
    }

    pub(crate) fn connected(&self) -> Option<&async_nats::Client> {
        self.client
            .get()
            .filter(|c| c.connection_state() == async_nats::connection::State::Connected)
    }
}

/// A lease key this server holds in the site's bucket.
#[derive(Clone, Debug)]
struct HeldLease {
    /// The machine's name in the bucket.
    key: String,
    /// The revision last written.
    revision: u64,
    /// The holder, as written.
    value: Vec<u8>,
}

/// The connection's options from the settings.
fn options(config: &SiteConfig) -> async_nats::ConnectOptions {
    let mut options = async_nats::ConnectOptions::new()
        .name(format!("hydrotwin {}", config.server_name))
        .retry_on_initial_connect()
        .max_reconnects(None)
        .reconnect_delay_callback(|attempts| {
            Duration::from_millis((250 * attempts as u64).clamp(250, 2000))
        })
        .require_tls(config.tls_required);
    if let Some(t) = &config.token {
        options = options.token(t.clone());
    }
    if let (Some(u), Some(p)) = (&config.user, &config.password) {
        options = options.user_and_password(u.clone(), p.clone());
    }
    if let Some(ca) = &config.tls_ca_file {
        options = options.add_root_certificates(ca.clone());
    }
    options
}

/// Joins the site: connects in the background and starts publishing and answering; returns
/// at once (the bus may be down: the server works alone meanwhile).
pub async fn join(state: Arc<AppState>, link: Arc<SiteLink>) -> Result<(), String> {
    let client = link.connect().await?;
    let (kept, spooled) = tokio::sync::mpsc::unbounded_channel();
    state.catalog.forward_to(kept);
    tokio::spawn(spool(
        Arc::clone(&link),
        client.clone(),
        spooled,
        state.server_id.clone(),
    ));
    tokio::spawn(publish_status(Arc::clone(&state), Arc::clone(&link)));
    tokio::spawn(make_leases(Arc::clone(&link)));
    tokio::spawn(keep_leases(Arc::clone(&state), Arc::clone(&link)));
    tokio::spawn(publish_telemetry(Arc::clone(&state), Arc::clone(&link)));
    tokio::spawn(follow_watchers(Arc::clone(&link), client.clone()));
    tokio::spawn(answer_safety(state, link, client));
    Ok(())
}

/// Notes the hubs' `….<session>.watch` requests: that session's telemetry at full rate for
/// [`WATCH_FOR`].
async fn follow_watchers(link: Arc<SiteLink>, client: async_nats::Client) {
    use futures_util::StreamExt as _;
    let Ok(mut asks) = client.subscribe(link.config.subject("*", "watch")).await else {
        tracing::error!("site: watch requests not taken");
        return;
    };
    while let Some(ask) = asks.next().await {
        let session = ask.subject.split('.').nth(3).unwrap_or_default().to_owned();
        if let Ok(mut w) = link.watched.lock() {
            let now = std::time::Instant::now();
            w.retain(|_, until| *until > now);
            w.insert(session, now + WATCH_FOR);
        }
    }
}

/// Each session's status, at [`STATUS_EVERY`], while connected.
async fn publish_status(state: Arc<AppState>, link: Arc<SiteLink>) {
    let mut every = tokio::time::interval(STATUS_EVERY);
    every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        every.tick().await;
        let Some(client) = link.connected() else {
            continue;
        };
        let running = sessions(&state);
        let at_ms = crate::catalog::now_ms();
        for session in &running {
            let mut status = session.describe();
            link.annotate(&mut status);
            if let Some(o) = status.as_object_mut() {
                o.insert("start_unix_ns".into(), json!(session.info.start_unix_ns));
                o.insert("at_ms".into(), json!(at_ms));
            }
            let subject = link.config.subject(session.id(), "status");
            let _ = client.publish(subject, status.to_string().into()).await;
        }
        let here = json!({
            "server": link.config.server_name,
            "site": link.config.site,
            "sessions": running.iter().map(|s| s.id()).collect::<Vec<_>>(),
            "server_run": state.server_id,
            "at_ms": at_ms,
        });
        let subject = format!(
            "hydrotwin.{}.{}.server",
            link.config.site, link.config.server_name
        );
        let _ = client.publish(subject, here.to_string().into()).await;
    }
}

/// Makes the site's lease bucket as soon as the bus is there (on a fresh cluster its
/// replicas take seconds to elect a leader: not on an operator's first claim).
async fn make_leases(link: Arc<SiteLink>) {
    loop {
        if link.connected().is_some() && link.leases().await.is_ok() {
            return;
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
}

/// Refreshes the site's keys of the leases this server's sessions hold, four times per lease
/// timeout, and deletes those whose lease has gone (released, revoked, expired). A key that
/// cannot be refreshed because someone else's revision is there (the bus was away past the
/// timeout and another operator took the machine) revokes the local lease.
async fn keep_leases(state: Arc<AppState>, link: Arc<SiteLink>) {
    let mut every = tokio::time::interval((link.lease_ttl / 4).max(Duration::from_millis(50)));
    every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        every.tick().await;
        if link.connected().is_none() {
            continue;
        }
        let Ok(kv) = link.leases().await else {
            continue;
        };
        let held: Vec<(String, HeldLease)> = link
            .held
            .lock()
            .map(|h| h.iter().map(|(k, v)| (k.clone(), v.clone())).collect())
            .unwrap_or_default();
        let running = sessions(&state);
        for (id, lease) in held {
            let HeldLease {
                key,
                revision,
                value,
            } = lease;
            let session = running.iter().find(|s| s.id() == id);
            let holding = session.as_ref().is_some_and(|s| s.lease.holder().is_some());
            if holding {
                match kv.update(&key, value.clone().into(), revision).await {
                    Ok(next) => {
                        if let Ok(mut h) = link.held.lock() {
                            h.insert(
                                id,
                                HeldLease {
                                    key,
                                    revision: next,
                                    value,
                                },
                            );
                        }
                    }
                    // A claim for a new holder moved the revision meanwhile: nothing lost.
                    Err(_)
                        if link
                            .held
                            .lock()
                            .is_ok_and(|h| h.get(&id).map(|v| v.revision) != Some(revision)) => {}
                    Err(e) => {
                        tracing::warn!(key, error = %e, "site: the lease was lost; revoked here");
                        if let Some(s) = &session
                            && s.lease.revoke().is_some()
                            && let Some(c) = &s.commander
                        {
                            let _ = c.send(SessionCommand::Disable);
                        }
                        forget(&link, &id, revision);
                    }
                }
            } else {
                let _ = kv.delete_expect_revision(&key, Some(revision)).await;
                forget(&link, &id, revision);
            }
        }
    }
}

/// Forgets `session`'s key if it is still at `revision` (a new holder's claim since is kept).
fn forget(link: &SiteLink, session: &str, revision: u64) {
    if let Ok(mut h) = link.held.lock()
        && h.get(session).map(|v| v.revision) == Some(revision)
    {
        h.remove(session);
    }
}

fn sessions(state: &AppState) -> Vec<Arc<LiveSession>> {
    state.sessions.read().map(|s| s.clone()).unwrap_or_default()
}

/// Starts a telemetry publisher for each session as it appears.
async fn publish_telemetry(state: Arc<AppState>, link: Arc<SiteLink>) {
    let mut started: HashSet<String> = HashSet::new();
    let mut every = tokio::time::interval(Duration::from_millis(250));
    loop {
        every.tick().await;
        for session in sessions(&state) {
            if started.insert(session.id().to_owned()) {
                tokio::spawn(session_telemetry(session, Arc::clone(&link)));
            }
        }
    }
}

/// One session's frames, every `1 / telemetry_rate_hz` of session time (its `/events` every
/// one), each topic's payload on its subject, while connected; ends with the session.
async fn session_telemetry(session: Arc<LiveSession>, link: Arc<SiteLink>) {
    use tokio::sync::broadcast::error::RecvError;
    let Some(mut frames) = session.subscribe() else {
        return;
    };
    let every_ns = (1e9 / link.config.telemetry_rate_hz) as u64;
    let mut next_ns = 0u64;
    loop {
        let frame = match frames.recv().await {
            Ok(frame) => frame,
            Err(RecvError::Lagged(_)) => continue,
            Err(RecvError::Closed) => return,
        };
        let Some(client) = link.connected() else {
            continue;
        };
        let due = frame.timestamp_ns >= next_ns || link.is_watched(session.id());
        if due {
            next_ns = frame.timestamp_ns.saturating_add(every_ns);
        }
        let mut headers = async_nats::HeaderMap::new();
        let unix_ns = session
            .info
            .start_unix_ns
            .saturating_add(frame.timestamp_ns);
        headers.insert(UNIX_NS_HEADER, unix_ns.to_string().as_str());
        for (topic, payload) in &frame.messages {
            if due || *topic == hydrotwin_record::topics::Topic::Events {
                let subject = link.config.topic_subject(session.id(), topic.name());
                let _ = client
                    .publish_with_headers(subject, headers.clone(), payload.clone().into())
                    .await;
            }
        }
    }
}

/// Answers `…<session>.safety` requests: `{"command":"estop"|"disable"}` to the session's
/// loop by its safety path; the reply says what was done or why not.
async fn answer_safety(state: Arc<AppState>, link: Arc<SiteLink>, client: async_nats::Client) {
    use futures_util::StreamExt as _;
    let wildcard = link.config.subject("*", "safety");
    let mut requests = match client.subscribe(wildcard.clone()).await {
        Ok(s) => s,
        Err(e) => {
            tracing::error!(subject = wildcard, error = %e, "site: safety requests not taken");
            return;
        }
    };
    while let Some(request) = requests.next().await {
        let session = request.subject.split('.').nth(3).unwrap_or_default();
        let answer = safety(&state, session, &request.payload);
        let outcome = answer.get("error").and_then(Value::as_str).map_or_else(
            || "ok: from the site bus".to_owned(),
            |e| format!("refused: {e}"),
        );
        let command = answer.get("command").and_then(Value::as_str).unwrap_or("?");
        // Who asked, as the asker says it (a hub: `supervisor sam at hub`), else the site.
        let asked: Value = serde_json::from_slice(&request.payload).unwrap_or(Value::Null);
        let by = asked["by"].as_str().unwrap_or(&link.config.site);
        if let Err(e) = state.catalog.log_event(
            &state.server_id,
            Some(session).filter(|s| !s.is_empty()),
            ("site", by),
            &format!("site_{command}"),
            request.subject.as_str(),
            &outcome,
        ) {
            tracing::warn!("event not kept: {e}");
        }
        if let Some(reply) = request.reply {
            let _ = client.publish(reply, answer.to_string().into()).await;
        }
    }
}

/// Carries out one safety request for `session`: `{"ok":true,…}` or `{"ok":false,"error"}`.
fn safety(state: &AppState, session: &str, payload: &[u8]) -> Value {
    let asked: Value = serde_json::from_slice(payload).unwrap_or(Value::Null);
    let name = asked.get("command").and_then(Value::as_str).unwrap_or("");
    let command = match name {
        "estop" => SessionCommand::EStop,
        "disable" => SessionCommand::Disable,
        _ => {
            return json!({"ok": false, "session": session,
                "error": format!("command {name:?}: expected {{\"command\":\"estop\"|\"disable\"}}")});
        }
    };
    let Some(target) = sessions(state).into_iter().find(|s| s.id() == session) else {
        return json!({"ok": false, "session": session, "command": name,
            "error": format!("no session {session:?} on this server")});
    };
    match &target.commander {
        Some(c) => match c.send(command) {
            Ok(()) => json!({"ok": true, "session": session, "command": name}),
            Err(e) => {
                json!({"ok": false, "session": session, "command": name, "error": e.to_string()})
            }
        },
        None => json!({"ok": false, "session": session, "command": name,
            "error": "a replay has no machine to stop"}),
    }
}

/// The site's streams of what servers keep: `(name, subjects)`.
pub(crate) fn streams(site: &str) -> [(String, String); 2] {
    [
        (
            format!("HYDROTWIN_EVENTS_{site}"),
            format!("hydrotwin.{site}.*.events"),
        ),
        (
            format!("HYDROTWIN_SCORES_{site}"),
            format!("hydrotwin.{site}.*.scores"),
        ),
    ]
}

/// Sends what the catalog keeps (`spooled`) to the site's streams in order, each once: held
/// while the bus is away or a stream is not there yet, retried until JetStream acknowledges
/// it (a message id, `<server run>-<n>`, makes a retry that had landed a duplicate JetStream
/// drops).
pub(crate) async fn spool(
    link: Arc<SiteLink>,
    client: async_nats::Client,
    mut spooled: tokio::sync::mpsc::UnboundedReceiver<crate::catalog::Kept>,
    server_run: String,
) {
    use async_nats::jetstream;
    let js = jetstream::new(client);
    let mut backlog: std::collections::VecDeque<(String, String, Vec<u8>)> =
        std::collections::VecDeque::new();
    let (mut made, mut numbered, mut dropped) = (false, 0u64, 0u64);
    loop {
        if backlog.is_empty() {
            match spooled.recv().await {
                Some(k) => backlog.push_back(numbered_entry(&link, &server_run, &mut numbered, &k)),
                None => return,
            }
        }
        while let Ok(k) = spooled.try_recv() {
            backlog.push_back(numbered_entry(&link, &server_run, &mut numbered, &k));
            if backlog.len() > SPOOL_MAX {
                backlog.pop_front();
                dropped += 1;
                tracing::warn!(
                    dropped,
                    "site: the spool is full, the oldest event is dropped"
                );
            }
        }
        if link.connected().is_none() {
            tokio::time::sleep(Duration::from_millis(250)).await;
            continue;
        }
        if !made {
            made = true;
            for (name, subjects) in streams(&link.config.site) {
                let made_now = js
                    .get_or_create_stream(jetstream::stream::Config {
                        name: name.clone(),
                        subjects: vec![subjects],
                        num_replicas: link.config.stream_replicas,
                        storage: jetstream::stream::StorageType::File,
                        duplicate_window: Duration::from_secs(120),
                        ..Default::default()
                    })
                    .await;
                if let Err(e) = made_now {
                    tracing::warn!(stream = name, error = %e, "site: stream not made yet");
                    made = false;
                }
            }
            if !made {
                tokio::time::sleep(Duration::from_millis(500)).await;
                continue;
            }
        }
        let Some((subject, id, payload)) = backlog.front().cloned() else {
            continue;
        };
        let sent = js
            .send_publish(
                subject,
                jetstream::message::PublishMessage::build()
                    .payload(payload.into())
                    .message_id(id),
            )
            .await;
        let acknowledged = match sent {
            Ok(ack) => ack.await.is_ok(),
            Err(_) => false,
        };
        if acknowledged {
            backlog.pop_front();
        } else {
            tokio::time::sleep(Duration::from_millis(250)).await;
        }
    }
}

/// A kept event or score as `(subject, message id, payload)`.
fn numbered_entry(
    link: &SiteLink,
    server_run: &str,
    numbered: &mut u64,
    kept: &crate::catalog::Kept,
) -> (String, String, Vec<u8>) {
    use crate::catalog::Kept;
    *numbered += 1;
    let leaf = match kept {
        Kept::Event { .. } => "events",
        Kept::Scores { .. } => "scores",
    };
    let mut payload = serde_json::to_value(kept).unwrap_or(Value::Null);
    link.annotate_kept(&mut payload);
    (
        format!(
            "hydrotwin.{}.{}.{leaf}",
            link.config.site, link.config.server_name
        ),
        format!("{}-{server_run}-{numbered}", link.config.server_name),
        payload.to_string().into_bytes(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_site_s_names_are_subject_tokens_and_bad_settings_are_refused_in_words() {
        let good = SiteConfig::new("nats://127.0.0.1:4222", "quarry-north", "excavator_07");
        assert_eq!(good.check(), Ok(()));
        assert_eq!(
            good.subject("s1", "status"),
            "hydrotwin.quarry-north.excavator_07.s1.status"
        );
        assert_eq!(
            good.topic_subject("s1", "/machine/joints"),
            "hydrotwin.quarry-north.excavator_07.s1.topic.machine.joints"
        );
        let refused = |change: &dyn Fn(&mut SiteConfig), says: &str| {
            let mut bad = good.clone();
            change(&mut bad);
            let e = bad.check().expect_err(says);
            assert!(e.contains(says), "{e}");
        };
        refused(
            &|c| c.site = "quarry north".into(),
            "site = \"quarry north\"",
        );
        refused(&|c| c.server_name = "a.b".into(), "server_name");
        refused(&|c| c.server_name = String::new(), "server_name");
        refused(&|c| c.url = " ".into(), "url");
        refused(&|c| c.user = Some("u".into()), "both or neither");
        refused(&|c| c.telemetry_rate_hz = f64::NAN, "telemetry_rate_hz");
        refused(&|c| c.stream_replicas = 0, "stream_replicas");
    }
}
