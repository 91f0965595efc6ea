//! `hydrotwin serve`: the HTTP and WebSocket server around live sessions.
//!
//! REST (JSON; errors are `{"error": {"kind", "message"}}`): `GET/POST /api/sessions`,
//! `GET/DELETE /api/sessions/{id}`, `GET /api/recordings`, `GET /api/recordings/{id}`,
//! `GET /api/recordings/{id}/file`, `POST /api/recordings/{id}/replay`, `GET /api/events`,
//! `POST /api/scenarios/{name}/run`, `GET /api/trainees/{name}/scores`,
//! `GET /api/machines/{id}/model.glb`, `GET /api/sessions/{id}/snapshot.png`,
//! `GET /api/me`, `GET /api/library` (machines and scenarios), `POST /api/sign-in`,
//! `POST /api/sign-out`. `/ws?session=ID` speaks `foxglove.websocket.v1` for one session
//! (the first by default). Everything else is the browser console ([`web`]).

pub mod auth;
pub mod lease;
pub mod listen;
pub mod live;
pub mod parameters;
pub mod spec;
pub mod web;
pub mod ws;

use crate::catalog::{Catalog, Score};
use auth::{
    Action, AuthRefusal, Principal, TokenEntry, Tokens, allows, check_host, check_origin, token_of,
};
use axum::Router;
use axum::extract::{Path, Query, State, WebSocketUpgrade};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use live::LiveSession;
use serde_json::{Value, json};
use spec::{Context, SessionSpec};
use std::collections::HashMap;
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
    renderer: std::sync::OnceLock<Result<crate::render::Renderer, String>>,
    /// The client connections, held and pending, and their limits.
    pub connections: Arc<listen::Gate>,
}

impl AppState {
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
        let role = format!("{:?}", who.role).to_lowercase();
        if let Err(e) = self.catalog.log_event(
            &self.server_id,
            session,
            (&role, &who.name),
            action,
            detail,
            outcome,
        ) {
            tracing::warn!("event not kept: {e}");
        }
    }
}

/// An error answer: `{"error": {"kind", "message"}}`.
fn error(status: StatusCode, kind: &str, message: impl std::fmt::Display) -> Response {
    (
        status,
        axum::Json(json!({"error": {"kind": kind, "message": message.to_string()}})),
    )
        .into_response()
}

/// The refusal as an HTTP answer: 403 for a foreign origin, 401 otherwise.
fn refusal(r: &AuthRefusal) -> Response {
    let status = match r {
        AuthRefusal::Origin(_) | AuthRefusal::Host(_) => StatusCode::FORBIDDEN,
        _ => StatusCode::UNAUTHORIZED,
    };
    error(status, "unauthorized", r)
}

/// The caller, if it may do `action`; otherwise the answer to send (401, or 403 naming the
/// role).
fn authorise(
    state: &AppState,
    headers: &HeaderMap,
    query: &HashMap<String, String>,
    action: Action,
) -> Result<Principal, Response> {
    let principal = state
        .principal(headers, query.get("token").map(String::as_str))
        .map_err(|r| refusal(&r))?;
    if allows(principal.role, action) {
        Ok(principal)
    } else if principal.role == auth::Role::Anonymous {
        Err(refusal(&AuthRefusal::TokenRequired))
    } else {
        Err(error(
            StatusCode::FORBIDDEN,
            "forbidden",
            format!(
                "{:?} {} may not do this ({action:?} needs another role)",
                principal.role, principal.name
            ),
        ))
    }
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
    Catalog(#[from] crate::catalog::CatalogError),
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
    let server_id = format!("{}", crate::catalog::now_ms());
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
        config: config.clone(),
    });
    for (i, spec) in config.sessions.iter().enumerate() {
        state
            .start_session(spec)
            .map_err(|source| ServeError::Session {
                index: i + 1,
                source,
            })?;
    }
    let app = Router::new()
        .route("/api/sessions", get(list_sessions).post(create_session))
        .route(
            "/api/sessions/{id}",
            get(get_session).delete(delete_session),
        )
        .route("/api/recordings", get(list_recordings))
        .route("/api/recordings/{id}", get(get_recording))
        .route("/api/recordings/{id}/file", get(download_recording))
        .route("/api/recordings/{id}/replay", post(replay_recording))
        .route("/api/events", get(list_events))
        .route("/api/scenarios/{name}/run", post(run_scenario))
        .route("/api/trainees/{name}/scores", get(trainee_scores))
        .route("/api/machines/{id}/model.glb", get(machine_model))
        .route("/api/sessions/{id}/snapshot.png", get(session_snapshot))
        .route("/api/me", get(me))
        .route("/api/library", get(library))
        .route("/api/sign-in", post(sign_in))
        .route("/api/sign-out", post(sign_out))
        .route("/ws", get(websocket))
        .with_state(Arc::clone(&state))
        .merge(web::router(match &config.web_dir {
            Some(dir) => web::WebFiles::Disk(dir.clone()),
            None => web::WebFiles::Embedded,
        }))
        .layer(axum::middleware::from_fn_with_state(
            Arc::new(config.allowed_hosts.clone()),
            host_is_this_server,
        ));
    let listener = tokio::net::TcpListener::bind(config.bind).await?;
    let addr = listener.local_addr()?;
    let may_stop: listen::MayStop = {
        let state = Arc::clone(&state);
        Arc::new(move |request: &axum::http::request::Parts| {
            let query = Query::<HashMap<String, String>>::try_from_uri(&request.uri)
                .map(|q| q.0)
                .unwrap_or_default();
            state
                .principal(&request.headers, query.get("token").map(String::as_str))
                .is_ok_and(|p| allows(p.role, Action::EStop))
        })
    };
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(listen::serve(
        listener,
        app,
        Arc::clone(&state.connections),
        may_stop,
        rx,
    ));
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

/// Refuses, before any route, a request whose `Host` is not this server ([`check_host`]).
async fn host_is_this_server(
    State(allowed_hosts): State<Arc<Vec<String>>>,
    request: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    match check_host(request.headers(), &allowed_hosts) {
        Ok(()) => next.run(request).await,
        Err(r) => refusal(&r),
    }
}

/// Largest snapshot, pixels.
const MAX_SNAPSHOT_WIDTH: u32 = 1920;
const MAX_SNAPSHOT_HEIGHT: u32 = 1080;
/// How long a snapshot request waits for the renderer.
const RENDER_WAIT: std::time::Duration = std::time::Duration::from_secs(10);

type Q = Query<HashMap<String, String>>;

/// A JSON body, or the answer saying why it is not one (naming the field at fault).
fn body<T: serde::de::DeserializeOwned + Default>(bytes: &[u8]) -> Result<T, Response> {
    if bytes.iter().all(u8::is_ascii_whitespace) {
        return Ok(T::default());
    }
    let mut json = serde_json::Deserializer::from_slice(bytes);
    serde_path_to_error::deserialize(&mut json).map_err(|e| {
        let path = e.path().to_string();
        let at = if path == "." {
            "the body".to_owned()
        } else {
            path
        };
        error(
            StatusCode::BAD_REQUEST,
            "invalid_input",
            format!("{at}: {}", e.into_inner()),
        )
    })
}

async fn list_sessions(
    State(state): State<Arc<AppState>>,
    Query(query): Q,
    headers: HeaderMap,
) -> Response {
    if let Err(r) = authorise(&state, &headers, &query, Action::Watch) {
        return r;
    }
    let sessions: Vec<Value> = state
        .sessions
        .read()
        .map(|s| s.iter().map(|s| s.describe()).collect())
        .unwrap_or_default();
    axum::Json(json!({"sessions": sessions})).into_response()
}

async fn get_session(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
    Query(query): Q,
    headers: HeaderMap,
) -> Response {
    if let Err(r) = authorise(&state, &headers, &query, Action::Watch) {
        return r;
    }
    match state.session(&id) {
        Some(s) => axum::Json(s.describe()).into_response(),
        None => error(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("no session {id:?}"),
        ),
    }
}

async fn create_session(
    State(state): State<Arc<AppState>>,
    Query(query): Q,
    headers: HeaderMap,
    bytes: axum::body::Bytes,
) -> Response {
    let who = match authorise(&state, &headers, &query, Action::Manage) {
        Ok(p) => p,
        Err(r) => return r,
    };
    let spec: SessionSpec = match body(&bytes) {
        Ok(s) => s,
        Err(r) => return r,
    };
    let detail = serde_json::to_string(&spec).unwrap_or_default();
    let started = {
        let state = Arc::clone(&state);
        let spec = spec.clone();
        tokio::task::spawn_blocking(move || state.start_session(&spec)).await
    };
    match started {
        Ok(Ok(session)) => {
            state.log(
                Some(session.id()),
                &who,
                "POST /api/sessions",
                &detail,
                "ok: started",
            );
            (StatusCode::CREATED, axum::Json(session.describe())).into_response()
        }
        Ok(Err(e)) => {
            state.log(
                None,
                &who,
                "POST /api/sessions",
                &detail,
                &format!("refused: {e}"),
            );
            let status = match e {
                spec::SpecError::Field { .. } => StatusCode::BAD_REQUEST,
                spec::SpecError::Start(_) => StatusCode::SERVICE_UNAVAILABLE,
            };
            error(status, "invalid_input", e)
        }
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, "internal", e),
    }
}

async fn delete_session(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
    Query(query): Q,
    headers: HeaderMap,
) -> Response {
    let who = match authorise(&state, &headers, &query, Action::Manage) {
        Ok(p) => p,
        Err(r) => return r,
    };
    let ended = {
        let (state, id) = (Arc::clone(&state), id.clone());
        tokio::task::spawn_blocking(move || state.end_session(&id)).await
    };
    match ended {
        Ok(Some(v)) => {
            state.log(Some(&id), &who, "DELETE /api/sessions", &id, "ok: ended");
            axum::Json(v).into_response()
        }
        Ok(None) => error(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("no session {id:?}"),
        ),
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, "internal", e),
    }
}

fn recording_json(r: &crate::catalog::RecordingEntry) -> Value {
    json!({
        "id": r.id,
        "server": r.server,
        "session": r.session_id,
        "machine": r.machine,
        "file": r.path.file_name().map(|f| f.to_string_lossy().into_owned()),
        "started_ms": r.started_ms,
        "ended_ms": r.ended_ms,
        "messages": r.messages,
        "bytes": std::fs::metadata(&r.path).map(|m| m.len()).ok(),
        "download": format!("/api/recordings/{}/file", r.id),
    })
}

async fn list_recordings(
    State(state): State<Arc<AppState>>,
    Query(query): Q,
    headers: HeaderMap,
) -> Response {
    if let Err(r) = authorise(&state, &headers, &query, Action::Watch) {
        return r;
    }
    match state.catalog.recordings() {
        Ok(list) => {
            axum::Json(json!({"recordings": list.iter().map(recording_json).collect::<Vec<_>>()}))
                .into_response()
        }
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, "catalog", e),
    }
}

fn recording_entry(state: &AppState, id: &str) -> Result<crate::catalog::RecordingEntry, Response> {
    let number: i64 = id.parse().map_err(|_| {
        error(
            StatusCode::BAD_REQUEST,
            "invalid_input",
            format!("recording id {id:?} is not a number"),
        )
    })?;
    match state.catalog.recording(number) {
        Ok(Some(r)) => Ok(r),
        Ok(None) => Err(error(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("no recording {number}"),
        )),
        Err(e) => Err(error(StatusCode::INTERNAL_SERVER_ERROR, "catalog", e)),
    }
}

async fn get_recording(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
    Query(query): Q,
    headers: HeaderMap,
) -> Response {
    if let Err(r) = authorise(&state, &headers, &query, Action::Watch) {
        return r;
    }
    match recording_entry(&state, &id) {
        Ok(r) => axum::Json(recording_json(&r)).into_response(),
        Err(r) => r,
    }
}

async fn download_recording(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
    Query(query): Q,
    headers: HeaderMap,
) -> Response {
    if let Err(r) = authorise(&state, &headers, &query, Action::Watch) {
        return r;
    }
    let entry = match recording_entry(&state, &id) {
        Ok(r) => r,
        Err(r) => return r,
    };
    match tokio::fs::read(&entry.path).await {
        Ok(bytes) => {
            let name = entry.path.file_name().map_or_else(
                || "recording.mcap".into(),
                |f| f.to_string_lossy().into_owned(),
            );
            let mut response = bytes.into_response();
            let h = response.headers_mut();
            h.insert(
                header::CONTENT_TYPE,
                HeaderValue::from_static("application/octet-stream"),
            );
            if let Ok(v) = HeaderValue::from_str(&format!("attachment; filename=\"{name}\"")) {
                h.insert(header::CONTENT_DISPOSITION, v);
            }
            response
        }
        Err(e) => error(
            StatusCode::GONE,
            "not_found",
            format!("{}: {e}", entry.path.display()),
        ),
    }
}

/// `POST /api/recordings/{id}/replay` body.
#[derive(Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ReplayBody {
    #[serde(default)]
    speed: Option<f64>,
}

async fn replay_recording(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
    Query(query): Q,
    headers: HeaderMap,
    bytes: axum::body::Bytes,
) -> Response {
    let who = match authorise(&state, &headers, &query, Action::Manage) {
        Ok(p) => p,
        Err(r) => return r,
    };
    let replay: ReplayBody = match body(&bytes) {
        Ok(b) => b,
        Err(r) => return r,
    };
    let entry = match recording_entry(&state, &id) {
        Ok(r) => r,
        Err(r) => return r,
    };
    let spec = SessionSpec {
        backend: spec::BackendKind::Replay,
        recording: Some(entry.id),
        speed: replay.speed,
        ..SessionSpec::default()
    };
    match state.start_session(&spec) {
        Ok(session) => {
            state.log(
                Some(session.id()),
                &who,
                "POST /api/recordings/replay",
                &id,
                "ok: replaying",
            );
            (StatusCode::CREATED, axum::Json(session.describe())).into_response()
        }
        Err(e) => error(StatusCode::BAD_REQUEST, "invalid_input", e),
    }
}

async fn list_events(
    State(state): State<Arc<AppState>>,
    Query(query): Q,
    headers: HeaderMap,
) -> Response {
    if let Err(r) = authorise(&state, &headers, &query, Action::Audit) {
        return r;
    }
    let limit = match query.get("limit").map(|l| l.parse::<usize>()) {
        None => 200,
        Some(Ok(l)) if (1..=10_000).contains(&l) => l,
        Some(_) => {
            return error(
                StatusCode::BAD_REQUEST,
                "invalid_input",
                "limit: expected 1 to 10000",
            );
        }
    };
    match state.catalog.events(
        &state.server_id,
        query.get("session").map(String::as_str),
        limit,
    ) {
        Ok(events) => axum::Json(json!({"events": events})).into_response(),
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, "catalog", e),
    }
}

/// `POST /api/scenarios/{name}/run` body.
#[derive(Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RunBody {
    #[serde(default)]
    trainee: Option<String>,
    #[serde(default)]
    seed: Option<u64>,
}

async fn run_scenario(
    State(state): State<Arc<AppState>>,
    Path(name): Path<String>,
    Query(query): Q,
    headers: HeaderMap,
    bytes: axum::body::Bytes,
) -> Response {
    let who = match authorise(&state, &headers, &query, Action::Manage) {
        Ok(p) => p,
        Err(r) => return r,
    };
    let run: RunBody = match body(&bytes) {
        Ok(b) => b,
        Err(r) => return r,
    };
    if !crate::scenario::BUILTIN.iter().any(|(n, _)| *n == name) {
        return error(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("no scenario {name:?}"),
        );
    }
    let scenario = match crate::scenario::load(&name) {
        Ok(s) => s,
        Err(e) => return error(StatusCode::INTERNAL_SERVER_ERROR, "scenario", e),
    };
    let options = crate::scenario::RunOptions {
        seed: run.seed,
        ..crate::scenario::RunOptions::default()
    };
    let result =
        tokio::task::spawn_blocking(move || crate::scenario::run(&scenario, &options)).await;
    let result = match result {
        Ok(Ok(r)) => r,
        Ok(Err(e)) => return error(StatusCode::UNPROCESSABLE_ENTITY, "simulation", e),
        Err(e) => return error(StatusCode::INTERNAL_SERVER_ERROR, "internal", e),
    };
    let scores: Vec<Score<'_>> = result
        .metrics
        .iter()
        .map(|m| Score {
            trainee: run.trainee.as_deref(),
            scenario: &name,
            metric: &m.name,
            value: Some(m.value).filter(|v| v.is_finite()),
            passed: m.passed,
        })
        .collect();
    if let Err(e) = state.catalog.add_scores(&scores) {
        return error(StatusCode::INTERNAL_SERVER_ERROR, "catalog", e);
    }
    let verdict = if result.passed() { "passed" } else { "failed" };
    state.log(
        None,
        &who,
        "POST /api/scenarios/run",
        &name,
        &format!("ok: {verdict}"),
    );
    axum::Json(result.to_json()).into_response()
}

async fn trainee_scores(
    State(state): State<Arc<AppState>>,
    Path(name): Path<String>,
    Query(query): Q,
    headers: HeaderMap,
) -> Response {
    if let Err(r) = authorise(&state, &headers, &query, Action::Audit) {
        return r;
    }
    match state.catalog.scores_of(&name) {
        Ok(scores) => axum::Json(json!({"trainee": name, "scores": scores})).into_response(),
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, "catalog", e),
    }
}

/// Who the request's token (or cookie) is: `{"role", "name"}` (401 where watching needs a
/// token and none was given).
async fn me(State(state): State<Arc<AppState>>, Query(query): Q, headers: HeaderMap) -> Response {
    match authorise(&state, &headers, &query, Action::Watch) {
        Ok(p) => axum::Json(json!({"role": p.role, "name": p.name})).into_response(),
        Err(r) => r,
    }
}

/// What sessions can be started with: the built-in machines and scenarios.
async fn library(
    State(state): State<Arc<AppState>>,
    Query(query): Q,
    headers: HeaderMap,
) -> Response {
    if let Err(r) = authorise(&state, &headers, &query, Action::Watch) {
        return r;
    }
    let machines: Vec<&str> = crate::machines::BUILTIN
        .iter()
        .map(|(id, _, _)| *id)
        .collect();
    let scenarios: Vec<Value> = crate::scenario::BUILTIN
        .iter()
        .filter_map(|(name, text)| crate::scenario::parse(name, text).ok())
        .map(|s| json!({"name": s.file.name, "title": s.file.title, "machine": s.file.machine, "control_mode": s.file.mode, "reflection": s.file.reflection}))
        .collect();
    axum::Json(json!({"machines": machines, "scenarios": scenarios})).into_response()
}

/// The machine's twin as binary glTF (joint nodes named after the joints), with the world
/// of `?scenario=NAME` (default: flat soil) as meshes in the scene frame.
async fn machine_model(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
    Query(query): Q,
    headers: HeaderMap,
) -> Response {
    if let Err(r) = authorise(&state, &headers, &query, Action::Watch) {
        return r;
    }
    if !crate::machines::BUILTIN.iter().any(|(n, _, _)| *n == id) {
        return error(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("no machine {id:?}"),
        );
    }
    let machine = match crate::machines::load(&id) {
        Ok(m) => m,
        Err(e) => return error(StatusCode::INTERNAL_SERVER_ERROR, "machine", e),
    };
    // The world around it: a scenario's (`?scenario=`), else the default flat soil.
    let world = match query.get("scenario") {
        Some(name) => match crate::scenario::load(name) {
            Ok(s) => s.world(&machine),
            Err(e) => return error(StatusCode::NOT_FOUND, "not_found", e),
        },
        None => crate::session::build::soil(&machine),
    };
    let environment = crate::scene::environment(&world, machine.undercarriage.base_height_m, 25.0);
    let model = crate::scene::Model::build(&machine);
    let bytes = crate::scene::gltf::glb(&model, &machine, &environment);
    let mut response = bytes.into_response();
    response.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("model/gltf-binary"),
    );
    response
}

/// A PNG of a session's latest state: `?w=&h=` (default 640×360) and `?camera=` (`side`,
/// `top`, `operator`, `iso`: default). 503 when there is no graphics adapter.
async fn session_snapshot(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
    Query(query): Q,
    headers: HeaderMap,
) -> Response {
    if let Err(r) = authorise(&state, &headers, &query, Action::Watch) {
        return r;
    }
    let Some(session) = state.session(&id) else {
        return error(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("no session {id:?}"),
        );
    };
    let size = |key: &str, default: u32| -> Result<u32, Response> {
        match query.get(key) {
            None => Ok(default),
            Some(v) => v.parse().map_err(|_| {
                error(
                    StatusCode::BAD_REQUEST,
                    "invalid_input",
                    format!("{key}={v:?}: expected pixels"),
                )
            }),
        }
    };
    let (width, height) = match (size("w", 640), size("h", 360)) {
        (Ok(w), Ok(h)) => (w, h),
        (Err(r), _) | (_, Err(r)) => return r,
    };
    if !(1..=MAX_SNAPSHOT_WIDTH).contains(&width) || !(1..=MAX_SNAPSHOT_HEIGHT).contains(&height) {
        return error(
            StatusCode::BAD_REQUEST,
            "invalid_input",
            format!(
                "{width}×{height}: a snapshot is 1 to {MAX_SNAPSHOT_WIDTH} × 1 to {MAX_SNAPSHOT_HEIGHT} pixels"
            ),
        );
    }
    // One render at a time (each holds its frame's memory and a core): a queue of requests
    // waits its turn for a while, then is told the renderer is busy.
    let Ok(Ok(_turn)) =
        tokio::time::timeout(RENDER_WAIT, Arc::clone(&state.renders).acquire_owned()).await
    else {
        return error(
            StatusCode::SERVICE_UNAVAILABLE,
            "busy",
            "the renderer is busy: try again",
        );
    };
    let camera_name = query.get("camera").map_or("iso", String::as_str);
    let Some(camera) = crate::render::Camera::from_name(camera_name) else {
        return error(
            StatusCode::BAD_REQUEST,
            "invalid_input",
            format!("camera={camera_name:?}: expected side, top, operator or iso"),
        );
    };
    let rendered = tokio::task::spawn_blocking(move || {
        render_session(&state, &session, camera, width, height)
    })
    .await;
    match rendered {
        Ok(Ok(bytes)) => {
            let mut response = bytes.into_response();
            response
                .headers_mut()
                .insert(header::CONTENT_TYPE, HeaderValue::from_static("image/png"));
            response
        }
        Ok(Err(r)) => r,
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, "internal", e),
    }
}

fn render_session(
    state: &AppState,
    session: &LiveSession,
    camera: crate::render::Camera,
    width: u32,
    height: u32,
) -> Result<Vec<u8>, Response> {
    let renderer = state
        .renderer
        .get_or_init(|| crate::render::Renderer::new().map_err(|e| e.to_string()))
        .as_ref()
        .map_err(|e| error(StatusCode::SERVICE_UNAVAILABLE, "no_renderer", e))?;
    let machine = crate::machines::load(&session.info.machine)
        .map_err(|e| error(StatusCode::INTERNAL_SERVER_ERROR, "machine", e))?;
    let frame = session.latest_frame();
    let streamed = crate::render::StreamedState::from_latest(|topic| {
        let frame = frame.as_ref()?;
        let (_, payload) = frame.messages.iter().find(|(t, _)| *t == topic)?;
        serde_json::from_slice(payload).ok()
    });
    let model = crate::scene::Model::build(&machine);
    let joints = if streamed.joints_rad.len() == machine.joints.len() {
        streamed.joints_rad.clone()
    } else {
        model.home_rad.clone()
    };
    let world = match &session.info.scenario {
        Some(name) => crate::scenario::load(name).ok().map(|s| s.world(&machine)),
        None => Some(crate::session::build::soil(&machine)),
    };
    let view = crate::render::View {
        model: &model,
        base_height_m: machine.undercarriage.base_height_m,
        joints_rad: &joints,
        world: world.as_ref(),
        camera,
        overlays: streamed.overlays(&machine),
    };
    let pixels = renderer.render(&view, width, height).map_err(|e| match e {
        crate::render::RenderError::Size { .. } => {
            error(StatusCode::BAD_REQUEST, "invalid_input", e)
        }
        other => error(StatusCode::SERVICE_UNAVAILABLE, "no_renderer", other),
    })?;
    crate::render::png(&pixels, width, height)
        .map_err(|e| error(StatusCode::INTERNAL_SERVER_ERROR, "render", e))
}

/// `POST /api/sign-in` body.
#[derive(Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct SignIn {
    #[serde(default)]
    token: String,
}

/// Checks a token and sets it as the `hydrotwin_token` cookie (HttpOnly, SameSite=Strict).
async fn sign_in(
    State(state): State<Arc<AppState>>,
    headers: HeaderMap,
    bytes: axum::body::Bytes,
) -> Response {
    if let Err(r) = check_origin(&headers, &state.config.allowed_origins) {
        return refusal(&r);
    }
    let sign: SignIn = match body(&bytes) {
        Ok(b) => b,
        Err(r) => return r,
    };
    let anonymous = Principal {
        role: auth::Role::Anonymous,
        name: "anonymous".into(),
    };
    let principal = match state.tokens.principal(Some(sign.token.as_str()), false) {
        Ok(p) => p,
        Err(r) => {
            state.log(
                None,
                &anonymous,
                "POST /api/sign-in",
                "",
                &format!("refused: {r}"),
            );
            return refusal(&r);
        }
    };
    state.log(None, &principal, "POST /api/sign-in", "", "ok: signed in");
    let mut response =
        axum::Json(json!({"role": principal.role, "name": principal.name})).into_response();
    match HeaderValue::from_str(&format!(
        "hydrotwin_token={}; HttpOnly; SameSite=Strict; Path=/",
        sign.token
    )) {
        Ok(cookie) => {
            response.headers_mut().insert(header::SET_COOKIE, cookie);
            response
        }
        Err(_) => error(
            StatusCode::BAD_REQUEST,
            "invalid_input",
            "the token cannot be a cookie",
        ),
    }
}

async fn sign_out() -> Response {
    let mut response = axum::Json(json!({"signed_out": true})).into_response();
    response.headers_mut().insert(
        header::SET_COOKIE,
        HeaderValue::from_static("hydrotwin_token=; HttpOnly; SameSite=Strict; Path=/; Max-Age=0"),
    );
    response
}

async fn websocket(
    State(state): State<Arc<AppState>>,
    Query(query): Q,
    headers: HeaderMap,
    axum::Extension(held): axum::Extension<listen::HeldSlot>,
    upgrade: WebSocketUpgrade,
) -> Response {
    let principal = match state.principal(&headers, query.get("token").map(String::as_str)) {
        Ok(p) => p,
        Err(r) => return refusal(&r),
    };
    let wanted = query.get("session");
    let session = state.sessions.read().ok().and_then(|sessions| {
        sessions
            .iter()
            .find(|s| wanted.is_none_or(|w| w == s.id()))
            .cloned()
    });
    let Some(session) = session else {
        return error(StatusCode::NOT_FOUND, "not_found", "no such session");
    };
    let upgrade = upgrade
        .protocols([crate::stream::foxglove::SUBPROTOCOL])
        .max_message_size(MAX_CLIENT_MESSAGE_BYTES)
        .max_frame_size(MAX_CLIENT_MESSAGE_BYTES);
    if upgrade.selected_protocol().is_none() {
        return error(
            StatusCode::BAD_REQUEST,
            "invalid_input",
            "the foxglove.websocket.v1 subprotocol is required",
        );
    }
    // The connection's place is held for as long as the WebSocket lives.
    upgrade.on_upgrade(move |socket| async move {
        ws::serve(socket, session, state, principal).await;
        drop(held);
    })
}
