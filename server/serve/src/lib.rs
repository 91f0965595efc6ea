//! `hydrotwin serve`: the HTTP and WebSocket server around live sessions.
//!
//! REST (JSON; errors are `{"error": {"kind", "message"}}`): `GET/POST /api/sessions`,
//! `GET/DELETE /api/sessions/{id}`, `GET /api/recordings`, `GET /api/recordings/{id}`,
//! `GET /api/recordings/{id}/file`, `POST /api/recordings/{id}/replay`, `GET /api/events`,
//! `POST /api/scenarios/{name}/run`, `GET /api/trainees/{name}/scores`,
//! `GET /api/machines/{id}/model.glb`, `GET /api/machines/{id}/robot.urdf` (and
//! `meshes/{link}.glb` beside it), `GET /api/sessions/{id}/snapshot.png`,
//! `GET /api/me`, `GET /api/library` (machines and scenarios), `POST /api/sign-in`,
//! `POST /api/sign-out`. `/ws?session=ID` speaks `foxglove.websocket.v1` for one session
//! (the first by default). Everything else is the browser console ([`web`]).

pub mod alarms;
pub mod attempt;
pub mod catalog;
pub mod curriculum;
pub mod launch;
pub mod stream;

pub mod api;
pub mod auth;
pub mod hub;
pub mod lease;
pub mod listen;
pub mod metrics;
pub mod parameters;
pub mod record;
pub mod report;
mod services;
pub mod session;
pub mod site;
pub mod spec;
pub mod web;
pub mod ws;

use crate::catalog::Catalog;
use auth::{
    Action, AuthRefusal, Principal, TokenEntry, Tokens, allows, check_host, check_origin, token_of,
};
use axum::extract::State;
use axum::http::{HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use serde_json::{Value, json};
use session::LiveSession;
use spec::{Context, SessionSpec};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, RwLock};

/// Largest WebSocket message and frame a client may send, bytes.
pub const MAX_CLIENT_MESSAGE_BYTES: usize = 64 * 1024;
/// Kernel send buffer of each connection, bytes (Linux doubles it for bookkeeping).
pub const SEND_BUFFER_BYTES: usize = 64 * 1024;
/// Largest REST request body, bytes.
pub const MAX_REQUEST_BYTES: usize = 16 * 1024;

/// What the server serves.
pub struct AppState {
    /// The sessions.
    pub sessions: RwLock<Vec<Arc<LiveSession>>>,
    /// This server instance (Foxglove's `sessionId`).
    pub server_id: String,
    /// Who may connect.
    pub tokens: Tokens,
    /// Clients without a token may watch.
    pub anonymous_watch: bool,
    /// Sessions, recordings, trainees, scores and events (shared with the sessions' bridges,
    /// which log what the machines do).
    pub catalog: Arc<Catalog>,
    /// How sessions are run and recorded.
    config: ServeConfig,
    /// Where recordings go.
    recordings: Option<std::path::PathBuf>,
    /// Where identified sets are (`<data_dir>/identified`).
    identified: Option<std::path::PathBuf>,
    /// Where the machine links' keys are (`<data_dir>/link-keys`).
    link_keys: Option<std::path::PathBuf>,
    /// Held while a session starts.
    starting: std::sync::Mutex<()>,
    /// One snapshot render at a time.
    renders: Arc<tokio::sync::Semaphore>,
    /// Numbers sessions (`s1`, `s2`, …).
    next_session: AtomicU64,
    /// The offscreen renderer, made on the first snapshot (or why there is none).
    renderer: std::sync::OnceLock<Result<hydrotwin_render::Renderer, String>>,
    /// The client connections, held and pending, and their limits.
    pub connections: Arc<listen::Gate>,
    /// The site this server has joined, if any.
    pub site: Option<Arc<site::SiteLink>>,
    /// The active alarms of its sessions.
    pub alarms: alarms::Alarms,
    /// Requests refused, by error kind (for `/metrics`).
    pub refusals: Arc<metrics::Refusals>,
}

impl AppState {
    /// Where recordings go (none without a data directory).
    pub(crate) fn recordings_dir(&self) -> Option<&std::path::Path> {
        self.recordings.as_deref()
    }

    /// Who a request is, or why it is refused (origin, token).
    pub fn principal(
        &self,
        headers: &HeaderMap,
        query_token: Option<&str>,
    ) -> Result<Principal, AuthRefusal> {
        check_origin(headers, &self.config.allowed_origins)?;
        self.tokens
            .principal(token_of(headers, query_token), self.anonymous_watch)
    }

    /// Starts the session `spec` asks for and lists it.
    pub fn start_session(&self, spec: &SessionSpec) -> Result<Arc<LiveSession>, spec::SpecError> {
        // One start at a time, from the count to the listing: parallel creates cannot pass
        // max_sessions together.
        let _starting = self
            .starting
            .lock()
            .map_err(|_| spec::SpecError::Start("the session list is unavailable".into()))?;
        let running = self.sessions.read().map_or(0, |s| s.len());
        if running >= self.config.max_sessions {
            return Err(spec::SpecError::Start(format!(
                "{running} sessions are running, the most this server runs (max_sessions)"
            )));
        }
        let id = format!("s{}", self.next_session.fetch_add(1, Ordering::Relaxed));
        let session = Arc::new(spec::start(
            spec,
            id,
            &Context {
                server_id: &self.server_id,
                control_rate_hz: self.config.control_rate_hz,
                stream_rate_hz: self.config.stream_rate_hz,
                recordings: self.recordings.as_deref(),
                identified: self.identified.as_deref(),
                link_keys: self.link_keys.as_deref(),
                lease_timeout: std::time::Duration::from_secs_f64(self.config.lease_timeout_s),
                catalog: &self.catalog,
            },
        )?);
        if let Ok(mut sessions) = self.sessions.write() {
            sessions.push(Arc::clone(&session));
        }
        tracing::info!(session = session.id(), machine = %session.info.machine, backend = %session.info.backend, "session started");
        Ok(session)
    }

    /// The session `id`.
    pub fn session(&self, id: &str) -> Option<Arc<LiveSession>> {
        self.sessions
            .read()
            .ok()?
            .iter()
            .find(|s| s.id() == id)
            .cloned()
    }

    /// Stops and unlists the session `id`: its loop stops, its recording is closed and
    /// catalogued, its clients' streams end. Returns its description, or `None`.
    pub fn end_session(&self, id: &str) -> Option<Value> {
        let session = {
            let mut sessions = self.sessions.write().ok()?;
            let i = sessions.iter().position(|s| s.id() == id)?;
            sessions.remove(i)
        };
        let description = session.describe();
        let finished = session.close();
        let mut recording = Value::Null;
        if session.info.backend != "replay"
            && let Some(rid) = session.info.recording
        {
            if let Err(e) =
                self.catalog
                    .recording_finished(rid, finished.messages, finished.dropped)
            {
                tracing::warn!("recording {rid} not catalogued as finished: {e}");
            }
            recording =
                json!({"id": rid, "messages": finished.messages, "dropped": finished.dropped});
        }
        if let Err(e) = self.catalog.session_ended(&self.server_id, id) {
            tracing::warn!("session {id} not catalogued as ended: {e}");
        }
        tracing::info!(session = id, "session ended");
        Some(json!({"session": description, "recording": recording}))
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
            .log_by(&self.server_id, session, who, (action, detail, outcome));
    }
}

/// An error answer: `{"error": {"kind", "message"}}`, marked with its kind for `/metrics`'
/// count of refusals.
fn error(status: StatusCode, kind: &'static str, message: impl std::fmt::Display) -> Response {
    (
        status,
        axum::Extension(metrics::RefusedAs(kind)),
        axum::Json(api::openapi::ErrorBody {
            error: api::openapi::ErrorDetail {
                kind: kind.to_owned(),
                message: message.to_string(),
            },
        }),
    )
        .into_response()
}

/// Settings of [`start`] (the `serve` config file's form; every field has a default).
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServeConfig {
    /// Where to listen.
    pub bind: SocketAddr,
    /// Sessions started at boot.
    pub sessions: Vec<SessionSpec>,
    /// Control rate of every session, Hz.
    pub control_rate_hz: f64,
    /// Streaming rate to clients, Hz.
    pub stream_rate_hz: f64,
    /// Most sessions running at once.
    pub max_sessions: usize,
    /// The tokens and their roles (none: `DATA_DIR/tokens.toml`, generated on first start).
    pub tokens: Vec<TokenEntry>,
    /// Clients without a token may watch (`None`: only when bound to loopback).
    pub anonymous_watch: Option<bool>,
    /// Data directory: `recordings/`, `hydrotwin.sqlite` (`None`: nothing kept on disk).
    pub data_dir: Option<std::path::PathBuf>,
    /// The console's files from this `web/` directory (`None`: those built in).
    pub web_dir: Option<std::path::PathBuf>,
    /// An operator lease expires after this long without its holder's input or heartbeat, s.
    pub lease_timeout_s: f64,
    /// Names this server is reached by besides IP addresses and `localhost` (the `Host` of
    /// every request must be one: a page on another name is refused, DNS rebinding).
    pub allowed_hosts: Vec<String>,
    /// Browser origins allowed besides the server's own (`https://app.foxglove.dev`, say):
    /// none by default.
    pub allowed_origins: Vec<String>,
    /// Most client connections held at once (fewer when the process may open fewer files).
    pub max_connections: usize,
    /// Of `max_connections`, how many only a client whose token may e-stop gets.
    pub reserved_connections: usize,
    /// Longest wait for a request's headers (the first, or the next on a kept-alive
    /// connection) and again for its body, s; the connection is closed after it.
    pub read_timeout_s: f64,
    /// The site bus to join (`None`: this server works alone).
    pub site: Option<site::SiteConfig>,
    /// How the logs on stderr are written (`--log-format` wins over it).
    pub log_format: LogFormat,
}

/// How the long-running commands write their logs on stderr: `text` (`key=value` fields, for
/// a person) or `json` (one object a line, for a log collector: `timestamp`, `level`,
/// `fields` with `message`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LogFormat {
    /// `key=value` fields.
    #[default]
    Text,
    /// One JSON object a line.
    Json,
}

impl std::str::FromStr for LogFormat {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "text" => Ok(Self::Text),
            "json" => Ok(Self::Json),
            _ => Err(format!("{s:?}: expected text or json")),
        }
    }
}

impl Default for ServeConfig {
    /// 127.0.0.1:8080, one simulated excavator, 1 kHz control, 50 Hz streaming, 16 sessions
    /// at most, no tokens, anonymous watching on loopback only, nothing on disk.
    fn default() -> Self {
        Self {
            bind: SocketAddr::from(([127, 0, 0, 1], 8080)),
            sessions: vec![SessionSpec::default()],
            control_rate_hz: 1000.0,
            stream_rate_hz: 50.0,
            max_sessions: 16,
            tokens: Vec::new(),
            anonymous_watch: None,
            data_dir: None,
            web_dir: None,
            lease_timeout_s: 2.0,
            allowed_hosts: Vec::new(),
            allowed_origins: Vec::new(),
            max_connections: 1024,
            reserved_connections: 32,
            read_timeout_s: 10.0,
            site: None,
            log_format: LogFormat::Text,
        }
    }
}

impl ServeConfig {
    /// What `hydrotwin serve` runs without a config file: the defaults with data in `./data`
    /// (`assets/serve.toml` spells it out).
    pub fn cli_default() -> Self {
        Self {
            data_dir: Some("data".into()),
            ..Self::default()
        }
    }

    /// Checks the numbers (the sessions are checked when they start).
    pub fn check(&self) -> Result<(), String> {
        if !(self.control_rate_hz.is_finite() && (10.0..=10_000.0).contains(&self.control_rate_hz))
        {
            return Err(format!(
                "control_rate_hz = {}: expected 10 to 10000",
                self.control_rate_hz
            ));
        }
        if !(self.stream_rate_hz.is_finite()
            && self.stream_rate_hz >= 1.0
            && self.stream_rate_hz <= self.control_rate_hz)
        {
            return Err(format!(
                "stream_rate_hz = {}: expected 1 to control_rate_hz",
                self.stream_rate_hz
            ));
        }
        if !(self.lease_timeout_s.is_finite() && (0.2..=3600.0).contains(&self.lease_timeout_s)) {
            return Err(format!(
                "lease_timeout_s = {}: expected 0.2 to 3600",
                self.lease_timeout_s
            ));
        }
        if !(self.read_timeout_s.is_finite() && (0.2..=600.0).contains(&self.read_timeout_s)) {
            return Err(format!(
                "read_timeout_s = {}: expected 0.2 to 600",
                self.read_timeout_s
            ));
        }
        if self.reserved_connections == 0 || self.max_connections < 2 * self.reserved_connections {
            return Err(format!(
                "max_connections = {}, reserved_connections = {}: at least one reserved, and \
                 at most half of the connections",
                self.max_connections, self.reserved_connections
            ));
        }
        if let Some(site) = &self.site {
            site.check()?;
        }
        if self.max_sessions == 0 || self.max_sessions < self.sessions.len() {
            return Err(format!(
                "max_sessions = {}: at least 1 and the boot sessions ({})",
                self.max_sessions,
                self.sessions.len()
            ));
        }
        Ok(())
    }
}

/// Why the server could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// A setting.
    #[error("config: {0}")]
    Config(String),
    /// A boot session (its number in `sessions`, from 1).
    #[error("sessions[{index}]: {source}")]
    Session {
        /// Its place in the config, from 1.
        index: usize,
        /// Why.
        source: spec::SpecError,
    },
    /// The catalog.
    #[error(transparent)]
    Catalog(#[from] catalog::CatalogError),
    /// The socket or the data directory.
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

/// A running server.
pub struct Running {
    /// Where it listens.
    pub addr: SocketAddr,
    /// Its state.
    pub state: Arc<AppState>,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<()>,
}

impl Running {
    /// Stops accepting, ends every session (closing and cataloguing its recording) and waits.
    pub async fn shutdown(mut self) {
        let ids: Vec<String> = self
            .state
            .sessions
            .read()
            .map(|s| s.iter().map(|s| s.id().to_owned()).collect())
            .unwrap_or_default();
        let state = Arc::clone(&self.state);
        let _ = tokio::task::spawn_blocking(move || {
            for id in ids {
                state.end_session(&id);
            }
        })
        .await;
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        let _ = self.task.await;
    }
}

/// Starts the boot sessions and the server (inside a tokio runtime).
pub async fn start(config: ServeConfig) -> Result<Running, ServeError> {
    config.check().map_err(ServeError::Config)?;
    let descriptors = listen::raise_descriptor_limit();
    let limits = listen::Limits::within_descriptors(
        config.max_connections,
        config.reserved_connections,
        std::time::Duration::from_secs_f64(config.read_timeout_s),
        descriptors,
    )
    .map_err(ServeError::Config)?;
    let server_id = format!("{}", catalog::now_ms());
    let (catalog, recordings, identified, link_keys) = match &config.data_dir {
        Some(dir) => {
            let path = dir.join("recordings");
            std::fs::create_dir_all(&path)?;
            let sets = dir.join("identified");
            std::fs::create_dir_all(&sets)?;
            (
                Catalog::open(&dir.join("hydrotwin.sqlite"))?,
                Some(path),
                Some(sets),
                Some(dir.join("link-keys")),
            )
        }
        None => (Catalog::in_memory()?, None, None, None),
    };
    let state = Arc::new(AppState {
        sessions: RwLock::new(Vec::new()),
        server_id,
        tokens: Tokens::new(config.tokens.clone()),
        anonymous_watch: config
            .anonymous_watch
            .unwrap_or(config.bind.ip().is_loopback()),
        catalog: Arc::new(catalog),
        recordings,
        identified,
        link_keys,
        starting: std::sync::Mutex::new(()),
        renders: Arc::new(tokio::sync::Semaphore::new(1)),
        next_session: AtomicU64::new(1),
        renderer: std::sync::OnceLock::new(),
        connections: listen::Gate::new(limits),
        site: config.site.clone().map(|s| {
            Arc::new(site::SiteLink::new(
                s,
                std::time::Duration::from_secs_f64(config.lease_timeout_s),
            ))
        }),
        alarms: alarms::Alarms::default(),
        refusals: Arc::default(),
        config: config.clone(),
    });
    // Joined first, so that the boot sessions' events reach the site too.
    if let Some(link) = &state.site {
        site::join(Arc::clone(&state), Arc::clone(link))
            .await
            .map_err(ServeError::Config)?;
    }
    for (i, spec) in config.sessions.iter().enumerate() {
        state
            .start_session(spec)
            .map_err(|source| ServeError::Session {
                index: i + 1,
                source,
            })?;
    }
    let listener = tokio::net::TcpListener::bind(config.bind).await?;
    let addr = listener.local_addr()?;
    let (tx, task) = serve_console(
        listener,
        Arc::clone(&state),
        api::router(),
        (config.web_dir.as_ref(), &config.allowed_hosts),
        Arc::clone(&state.connections),
    );
    tracing::info!(
        held = limits.held,
        reserved = limits.reserved,
        pending = limits.pending,
        descriptors,
        "connection limits"
    );
    tracing::info!(%addr, "serving");
    Ok(Running {
        addr,
        state,
        shutdown: Some(tx),
        task,
    })
}

/// Serves `routes` with the console's files around them (from `web_dir`, else built in) on
/// `listener` through `gate`, every request's `Host` checked against `allowed_hosts` and a
/// client whose token may e-stop given a reserved place: a server's and the hub's. Returns
/// the shutdown trigger and the serving task.
pub(crate) fn serve_console<S: api::Authority>(
    listener: tokio::net::TcpListener,
    state: Arc<S>,
    routes: axum::Router<Arc<S>>,
    (web_dir, allowed_hosts): (Option<&std::path::PathBuf>, &[String]),
    gate: Arc<listen::Gate>,
) -> (
    tokio::sync::oneshot::Sender<()>,
    tokio::task::JoinHandle<()>,
) {
    let app = routes
        .with_state(Arc::clone(&state))
        .merge(web::router(match web_dir {
            Some(dir) => web::WebFiles::Disk(dir.clone()),
            None => web::WebFiles::Embedded,
        }))
        .layer(axum::middleware::from_fn_with_state(
            Arc::new(allowed_hosts.to_vec()),
            host_is_this_server,
        ))
        .layer(axum::middleware::from_fn_with_state(
            Arc::clone(state.refusals()),
            metrics::count_refusals,
        ));
    let may_stop: listen::MayStop = Arc::new(move |request: &axum::http::request::Parts| {
        let query = api::query_of(request);
        state
            .principal(&request.headers, query.get("token").map(String::as_str))
            .is_ok_and(|p| allows(p.role, Action::EStop))
    });
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(listen::serve(listener, app, gate, may_stop, rx));
    (tx, task)
}

/// Refuses, before any route, a request whose `Host` is not this server ([`check_host`]).
async fn host_is_this_server(
    State(allowed_hosts): State<Arc<Vec<String>>>,
    request: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    match check_host(request.headers(), &allowed_hosts) {
        Ok(()) => next.run(request).await,
        Err(r) => api::ApiError::from(r).into_response(),
    }
}
