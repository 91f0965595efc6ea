//! `hydrotwin serve`: the HTTP and WebSocket server around live sessions. `/api/sessions`
//! lists them; `/ws?session=ID` speaks `foxglove.websocket.v1` for one (the first by default).

pub mod auth;
pub mod live;
pub mod ws;

use crate::machines;
use crate::session::build::spawn_sim;
use auth::{Action, AuthRefusal, Principal, TokenEntry, Tokens, allows, check_origin, token_of};
use axum::Router;
use axum::extract::{Query, State, WebSocketUpgrade};
use axum::http::{HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use live::LiveSession;
use serde_json::json;
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::{Arc, RwLock};

/// Largest WebSocket message and frame a client may send, bytes.
pub const MAX_CLIENT_MESSAGE_BYTES: usize = 64 * 1024;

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
}

impl AppState {
    /// Who a request is, or why it is refused (origin, token).
    pub fn principal(
        &self,
        headers: &HeaderMap,
        query_token: Option<&str>,
    ) -> Result<Principal, AuthRefusal> {
        check_origin(headers)?;
        self.tokens
            .principal(token_of(headers, query_token), self.anonymous_watch)
    }
}

/// The refusal as an HTTP answer: 403 for a foreign origin, 401 otherwise.
fn refusal(r: &AuthRefusal) -> Response {
    let status = match r {
        AuthRefusal::Origin(_) => StatusCode::FORBIDDEN,
        _ => StatusCode::UNAUTHORIZED,
    };
    (
        status,
        axum::Json(json!({"error": {"kind": "unauthorized", "message": r.to_string()}})),
    )
        .into_response()
}

/// Settings of [`start`].
#[derive(Clone, Debug)]
pub struct ServeConfig {
    /// Where to listen.
    pub bind: SocketAddr,
    /// Machines of the sessions started at boot (simulated).
    pub boot_machines: Vec<String>,
    /// Control rate, Hz.
    pub control_rate_hz: f64,
    /// Streaming rate, Hz.
    pub stream_rate_hz: f64,
    /// The tokens and their roles.
    pub tokens: Vec<TokenEntry>,
    /// Clients without a token may watch (`None`: only when bound to loopback).
    pub anonymous_watch: Option<bool>,
    /// Record every session to `DIR/recordings/` (at 100 Hz).
    pub data_dir: Option<std::path::PathBuf>,
}

impl Default for ServeConfig {
    /// 127.0.0.1:8080, one simulated excavator, 1 kHz control, 50 Hz streaming, no tokens,
    /// anonymous watching on loopback only.
    fn default() -> Self {
        Self {
            bind: SocketAddr::from(([127, 0, 0, 1], 8080)),
            boot_machines: vec!["excavator-cat215".into()],
            control_rate_hz: 1000.0,
            stream_rate_hz: 50.0,
            tokens: Vec::new(),
            anonymous_watch: None,
            data_dir: None,
        }
    }
}

/// Why the server could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// A boot machine.
    #[error(transparent)]
    Machine(#[from] machines::MachineLoadError),
    /// A session.
    #[error(transparent)]
    Session(#[from] crate::session::build::StartError),
    /// The socket or a thread.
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
    /// Stops accepting, closes connections and waits.
    pub async fn shutdown(mut self) {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        let _ = self.task.await;
        if let Ok(mut sessions) = self.state.sessions.write() {
            sessions.clear();
        }
    }
}

/// Starts the boot sessions and the server (inside a tokio runtime).
pub async fn start(config: ServeConfig) -> Result<Running, ServeError> {
    let server_id = format!(
        "{}",
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_millis())
    );
    let recordings = match &config.data_dir {
        Some(dir) => {
            let path = dir.join("recordings");
            std::fs::create_dir_all(&path)?;
            Some(path)
        }
        None => None,
    };
    let mut sessions = Vec::new();
    for (i, id) in config.boot_machines.iter().enumerate() {
        let machine = machines::load(id)?;
        let handle = spawn_sim(&machine, config.control_rate_hz, i as u64 + 1)?;
        let every = (config.control_rate_hz / config.stream_rate_hz)
            .round()
            .max(1.0) as u64;
        let coordinates = machine
            .task_coordinates()
            .iter()
            .map(|c| c.name().to_owned())
            .collect();
        let session_id = format!("s{}", i + 1);
        let recording = match &recordings {
            Some(dir) => {
                let path = dir.join(format!("{server_id}-{session_id}.mcap"));
                let recorder = crate::record::Recorder::create(&path, 8192)
                    .map_err(|e| std::io::Error::other(e.to_string()))?;
                let record_every = (config.control_rate_hz / 100.0).round().max(1.0) as u64;
                Some((recorder, record_every))
            }
            None => None,
        };
        sessions.push(Arc::new(LiveSession::new(
            session_id,
            machine.id.clone(),
            "sim".into(),
            coordinates,
            handle,
            every,
            recording,
        )?));
    }
    let state = Arc::new(AppState {
        sessions: RwLock::new(sessions),
        server_id,
        tokens: Tokens::new(config.tokens.clone()),
        anonymous_watch: config
            .anonymous_watch
            .unwrap_or(config.bind.ip().is_loopback()),
    });
    let app = Router::new()
        .route("/api/sessions", get(list_sessions))
        .route("/ws", get(websocket))
        .with_state(Arc::clone(&state));
    let listener = tokio::net::TcpListener::bind(config.bind).await?;
    let addr = listener.local_addr()?;
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(async move {
        let _ = axum::serve(listener, app)
            .with_graceful_shutdown(async {
                let _ = rx.await;
            })
            .await;
    });
    Ok(Running {
        addr,
        state,
        shutdown: Some(tx),
        task,
    })
}

async fn list_sessions(
    State(state): State<Arc<AppState>>,
    Query(query): Query<HashMap<String, String>>,
    headers: HeaderMap,
) -> Response {
    match state.principal(&headers, query.get("token").map(String::as_str)) {
        Ok(p) if allows(p.role, Action::Watch) => {}
        Ok(_) => return refusal(&AuthRefusal::TokenRequired),
        Err(r) => return refusal(&r),
    }
    let sessions: Vec<serde_json::Value> = state
        .sessions
        .read()
        .map(|s| s.iter().map(|s| s.describe()).collect())
        .unwrap_or_default();
    axum::Json(json!({"sessions": sessions})).into_response()
}

async fn websocket(
    State(state): State<Arc<AppState>>,
    Query(query): Query<HashMap<String, String>>,
    headers: HeaderMap,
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
            .find(|s| wanted.is_none_or(|w| *w == s.id))
            .cloned()
    });
    let Some(session) = session else {
        return (StatusCode::NOT_FOUND, "no such session").into_response();
    };
    let upgrade = upgrade
        .protocols([crate::stream::foxglove::SUBPROTOCOL])
        .max_message_size(MAX_CLIENT_MESSAGE_BYTES)
        .max_frame_size(MAX_CLIENT_MESSAGE_BYTES);
    if upgrade.selected_protocol().is_none() {
        return (
            StatusCode::BAD_REQUEST,
            "the foxglove.websocket.v1 subprotocol is required",
        )
            .into_response();
    }
    let server_id = state.server_id.clone();
    upgrade.on_upgrade(move |socket| ws::serve(socket, session, server_id, principal))
}
