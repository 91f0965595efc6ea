//! `hydrotwin hub`: the site console for supervisors. It runs no machine: it listens to the
//! site's bus and serves the same web console with the whole site in it.
//!
//! - [`roster`]: every server and session as last heard (`….status`, `….server`, 1 Hz), `lost`
//!   after [`roster::LOST_AFTER`] of silence, and the alerts their statuses raise.
//! - [`relay`]: a session's telemetry over `foxglove.websocket.v1` from the bus, its safety
//!   services back over the bus.
//! - [`routes`]: `GET /api/sessions` (every session of the site, with `server` and `state`),
//!   `GET /api/sessions/{id}`, `POST /api/sessions/{id}/estop|disable` (request/reply over
//!   the bus), `GET /api/events` and `GET /api/scores` (the site's JetStream streams, as
//!   [`book`] follows them),
//!   `GET /api/trainees/{name}/scores`; and a server's `/api/me`, sign-in, machines and
//!   console.
//!
//! Roles and tokens are a server's ([`crate::auth`]). What callers do at the hub (signing in,
//! stopping machines) is kept in the hub's own catalog and goes to the site's event stream
//! like a server's.

pub mod book;
pub mod relay;
pub mod roster;
pub mod routes;

use crate::api::{ApiError, Authority};
use crate::auth::{AuthRefusal, Principal, TokenEntry, Tokens, check_origin, token_of};
use crate::catalog::Catalog;
use crate::site::{SiteConfig, SiteLink};
use serde_json::{Value, json};
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Longest a stop waits for the machine's server to answer over the bus.
pub const STOP_WAIT: Duration = Duration::from_secs(1);

/// Settings of [`start`] (the `hub` config file's form).
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct HubConfig {
    /// Where to listen.
    pub bind: SocketAddr,
    /// The site's bus; `server_name` is the hub's own name on it (what it logs under).
    pub site: SiteConfig,
    /// The tokens and their roles (none: `DATA_DIR/tokens.toml`, generated on first start).
    pub tokens: Vec<TokenEntry>,
    /// Clients without a token may watch (`None`: only when bound to loopback).
    pub anonymous_watch: Option<bool>,
    /// Data directory: the hub's own catalog `hub.sqlite` (`None`: kept in memory).
    pub data_dir: Option<std::path::PathBuf>,
    /// The console's files from this `web/` directory (`None`: those built in).
    pub web_dir: Option<std::path::PathBuf>,
    /// Names the hub is reached by besides IP addresses and `localhost`.
    pub allowed_hosts: Vec<String>,
    /// Browser origins allowed besides the hub's own.
    pub allowed_origins: Vec<String>,
    /// How the logs on stderr are written (`--log-format` wins over it).
    pub log_format: crate::LogFormat,
}

impl Default for HubConfig {
    /// 127.0.0.1:8090, the site `site` on `nats://127.0.0.1:4222` as `hub`, nothing on disk.
    fn default() -> Self {
        Self {
            bind: SocketAddr::from(([127, 0, 0, 1], 8090)),
            site: SiteConfig::new("nats://127.0.0.1:4222", "site", "hub"),
            tokens: Vec::new(),
            anonymous_watch: None,
            data_dir: None,
            web_dir: None,
            allowed_hosts: Vec::new(),
            allowed_origins: Vec::new(),
            log_format: crate::LogFormat::Text,
        }
    }
}

/// What the hub serves.
pub struct HubState {
    /// The settings.
    config: HubConfig,
    /// This hub run (Foxglove's `sessionId`).
    pub run_id: String,
    tokens: Tokens,
    anonymous_watch: bool,
    /// The hub's own events.
    catalog: Arc<Catalog>,
    /// The bus.
    pub link: Arc<SiteLink>,
    /// Every server and session of the site.
    pub roster: Mutex<roster::Roster>,
    /// The sessions watched through the hub.
    pub relays: relay::Relays,
    /// The site's event log (its stream's newest entries).
    pub events: Arc<book::Book>,
    /// The site's score book (its stream's newest entries).
    pub scores: Arc<book::Book>,
    /// The site's active alarms.
    pub alarms: crate::alarms::Alarms,
    /// Requests refused, by error kind.
    pub refusals: Arc<crate::metrics::Refusals>,
}

impl Authority for HubState {
    fn principal(
        &self,
        headers: &axum::http::HeaderMap,
        query_token: Option<&str>,
    ) -> Result<Principal, AuthRefusal> {
        check_origin(headers, &self.config.allowed_origins)?;
        self.tokens
            .principal(token_of(headers, query_token), self.anonymous_watch)
    }

    fn tokens(&self) -> &Tokens {
        &self.tokens
    }

    fn allowed_origins(&self) -> &[String] {
        &self.config.allowed_origins
    }

    fn log(
        &self,
        session: Option<&str>,
        who: &Principal,
        action: &str,
        detail: &str,
        outcome: &str,
    ) {
        self.catalog
            .log_by(&self.run_id, session, who, (action, detail, outcome));
    }

    fn console(&self) -> Value {
        json!({"kind": "hub", "site": self.link.config.site, "hub": self.link.config.server_name})
    }

    fn raised(&self) -> Vec<(String, crate::alarms::Alarm)> {
        self.with_roster(roster::Roster::raised)
    }

    fn refusals(&self) -> &Arc<crate::metrics::Refusals> {
        &self.refusals
    }

    fn alarms(&self) -> &crate::alarms::Alarms {
        &self.alarms
    }
}

impl HubState {
    /// Logs what `who` did to hub session `id` at the hub.
    pub(crate) fn log_action(
        &self,
        id: Option<&str>,
        who: &Principal,
        action: &str,
        outcome: &str,
    ) {
        Authority::log(self, id, who, action, "", outcome);
    }

    /// The hub's own catalog (its events, kept before they reach the site's stream).
    pub(crate) fn catalog(&self) -> Arc<Catalog> {
        Arc::clone(&self.catalog)
    }

    /// The roster, as of now.
    pub fn with_roster<T>(&self, read: impl FnOnce(&roster::Roster, Instant) -> T) -> T {
        let roster = self
            .roster
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        read(&roster, Instant::now())
    }

    /// E-stops or disables (`command`) hub session `id` over the bus: the server's answer, or
    /// why not (502: refused or nobody answers; 504: no answer within [`STOP_WAIT`]; 503: the
    /// bus is lost). Logged either way.
    pub async fn stop(&self, who: &Principal, id: &str, command: &str) -> Result<Value, ApiError> {
        use axum::http::StatusCode;
        let action = format!("site {command}");
        let by = format!(
            "{:?} {} at {}",
            who.role, who.name, self.link.config.server_name
        )
        .to_lowercase();
        let outcome = self.ask_to_stop(id, command, &by).await;
        let said = match &outcome {
            Ok(reply) => format!(
                "ok: acknowledged by {}",
                reply["session"].as_str().unwrap_or(id)
            ),
            Err((_, why)) => format!("refused: {why}"),
        };
        self.log_action(Some(id), who, &action, &said);
        outcome.map_err(|(status, why)| {
            let status = match status {
                503 => StatusCode::SERVICE_UNAVAILABLE,
                504 => StatusCode::GATEWAY_TIMEOUT,
                404 => StatusCode::NOT_FOUND,
                _ => StatusCode::BAD_GATEWAY,
            };
            ApiError::new(status, "site", why)
        })
    }

    async fn ask_to_stop(&self, id: &str, command: &str, by: &str) -> Result<Value, (u16, String)> {
        let (server, session) = roster::split_id(id).ok_or_else(|| {
            (
                404,
                format!("no session {id:?}: expected <server>.<session>"),
            )
        })?;
        let client = self.link.connected().ok_or((
            503,
            "the site bus is lost: the stop cannot be sent".to_owned(),
        ))?;
        let subject = format!(
            "hydrotwin.{}.{server}.{session}.safety",
            self.link.config.site
        );
        let payload = json!({"command": command, "by": by}).to_string();
        let reply = match tokio::time::timeout(STOP_WAIT, client.request(subject, payload.into()))
            .await
        {
            Err(_) => {
                return Err((
                    504,
                    format!(
                        "{server} did not answer within {} ms",
                        STOP_WAIT.as_millis()
                    ),
                ));
            }
            Ok(Err(e)) => {
                return Err((
                    502,
                    format!("{server} does not answer ({e}): the server is lost or not on the bus"),
                ));
            }
            Ok(Ok(reply)) => reply,
        };
        let reply: Value = serde_json::from_slice(&reply.payload).unwrap_or(Value::Null);
        if reply["ok"] == true {
            Ok(reply)
        } else {
            Err((
                502,
                format!(
                    "{server} refused: {}",
                    reply["error"].as_str().unwrap_or("?")
                ),
            ))
        }
    }
}

/// Why the hub could not start.
#[derive(Debug, thiserror::Error)]
pub enum HubError {
    /// A setting.
    #[error("config: {0}")]
    Config(String),
    /// The catalog.
    #[error(transparent)]
    Catalog(#[from] crate::catalog::CatalogError),
    /// The socket or the data directory.
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

/// A running hub.
pub struct RunningHub {
    /// Where it listens.
    pub addr: SocketAddr,
    /// Its state.
    pub state: Arc<HubState>,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<()>,
}

impl RunningHub {
    /// Stops serving and waits.
    pub async fn shutdown(mut self) {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        let _ = self.task.await;
    }
}

/// Starts the hub (inside a tokio runtime): joins the bus in the background (the console
/// says the bus is lost until it is up) and serves.
pub async fn start(config: HubConfig) -> Result<RunningHub, HubError> {
    config.site.check().map_err(HubError::Config)?;
    let catalog = match &config.data_dir {
        Some(dir) => {
            std::fs::create_dir_all(dir)?;
            Catalog::open(&dir.join("hub.sqlite"))?
        }
        None => Catalog::in_memory()?,
    };
    let run_id = format!("{}", crate::catalog::now_ms());
    let link = Arc::new(SiteLink::new(config.site.clone(), Duration::from_secs(2)));
    let client = link.connect().await.map_err(HubError::Config)?;
    let catalog = Arc::new(catalog);
    let (kept, spooled) = tokio::sync::mpsc::unbounded_channel();
    catalog.forward_to(kept);
    tokio::spawn(crate::site::spool(
        Arc::clone(&link),
        client.clone(),
        spooled,
        run_id.clone(),
    ));
    let state = Arc::new(HubState {
        run_id,
        tokens: Tokens::new(config.tokens.clone()),
        anonymous_watch: config
            .anonymous_watch
            .unwrap_or(config.bind.ip().is_loopback()),
        catalog,
        link,
        roster: Mutex::new(roster::Roster::default()),
        relays: relay::Relays::default(),
        events: Arc::default(),
        scores: Arc::default(),
        alarms: crate::alarms::Alarms::default(),
        refusals: Arc::default(),
        config: config.clone(),
    });
    let [(events, _), (scores, _)] = crate::site::streams(&config.site.site);
    tokio::spawn(book::follow(
        client.clone(),
        events,
        Arc::clone(&state.events),
    ));
    tokio::spawn(book::follow(
        client.clone(),
        scores,
        Arc::clone(&state.scores),
    ));
    tokio::spawn(listen(Arc::clone(&state), client));
    let listener = tokio::net::TcpListener::bind(config.bind).await?;
    let addr = listener.local_addr()?;
    // A server's connection handling (limits, read timeouts, no Nagle), its defaults.
    let defaults = crate::ServeConfig::default();
    let limits = crate::listen::Limits::within_descriptors(
        defaults.max_connections,
        defaults.reserved_connections,
        Duration::from_secs_f64(defaults.read_timeout_s),
        crate::listen::raise_descriptor_limit(),
    )
    .map_err(HubError::Config)?;
    let (tx, task) = crate::serve_console(
        listener,
        Arc::clone(&state),
        routes::router(),
        (config.web_dir.as_ref(), &config.allowed_hosts),
        crate::listen::Gate::new(limits),
    );
    tracing::info!(%addr, site = config.site.site, "hub serving");
    Ok(RunningHub {
        addr,
        state,
        shutdown: Some(tx),
        task,
    })
}

/// Takes the site's statuses and servers' announcements into the roster.
async fn listen(state: Arc<HubState>, client: async_nats::Client) {
    use futures_util::StreamExt as _;
    let site = state.link.config.site.clone();
    let (statuses, servers) = (
        client
            .subscribe(format!("hydrotwin.{site}.*.*.status"))
            .await,
        client.subscribe(format!("hydrotwin.{site}.*.server")).await,
    );
    let (Ok(statuses), Ok(servers)) = (statuses, servers) else {
        tracing::error!("hub: the site's statuses are not taken");
        return;
    };
    let mut heard = futures_util::stream::select(statuses, servers);
    while let Some(message) = heard.next().await {
        let tokens: Vec<&str> = message.subject.split('.').collect();
        let Ok(said) = serde_json::from_slice::<Value>(&message.payload) else {
            continue;
        };
        let now = Instant::now();
        let mut roster = state
            .roster
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        match tokens.as_slice() {
            [_, _, server, session, "status"] => roster.heard_status(server, session, said, now),
            [_, _, server, "server"] => roster.heard_server(server, said, now),
            _ => {}
        }
    }
}
