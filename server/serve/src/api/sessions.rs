//! `GET/POST /api/sessions`, `GET/DELETE /api/sessions/{id}`,
//! `GET /api/sessions/{id}/snapshot.png` and `/ws?session=ID` (`foxglove.websocket.v1`).

use super::openapi::{ErrorBody, Refused};
use super::{Allowed, ApiError, ApiResult, Caller, JsonBody, ToManage, ToWatch, ok_json, typed};
use crate::spec::{SessionRequest, SessionSpec, SpecError};
use crate::{AppState, listen, ws};
use axum::Router;
use axum::extract::{Path, Query, State, WebSocketUpgrade};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use serde_json::json;
use std::collections::HashMap;
use std::sync::Arc;

/// Largest snapshot, pixels.
const MAX_SNAPSHOT_WIDTH: u32 = 1920;
const MAX_SNAPSHOT_HEIGHT: u32 = 1080;
/// How long a snapshot request waits for the renderer.
const RENDER_WAIT: std::time::Duration = std::time::Duration::from_secs(10);

pub(super) fn routes() -> Router<Arc<AppState>> {
    Router::new()
        .route("/api/sessions", get(list).post(create))
        .route("/api/sessions/{id}", get(describe).delete(end))
        .route("/api/sessions/{id}/snapshot.png", get(snapshot))
        .route("/ws", get(websocket))
}

#[utoipa::path(
    get,
    path = "/api/sessions",
    tag = "sessions",
    responses(
        (status = 200, description = "Every session with its modes, operator and latest status", body = Object),
        Refused,
    ),
)]
pub(crate) async fn list(State(state): State<Arc<AppState>>, _: Allowed<ToWatch>) -> ApiResult {
    let sessions: Vec<serde_json::Value> = state
        .sessions
        .read()
        .map(|s| s.iter().map(|s| described(&state, s)).collect())
        .unwrap_or_default();
    Ok(ok_json(json!({"sessions": sessions})))
}

/// A session as the API describes it: [`LiveSession::describe`] and, where the server has
/// joined a site, where it stands with it ([`crate::site::SiteLink::annotate`]).
fn described(state: &AppState, session: &crate::session::LiveSession) -> serde_json::Value {
    let mut v = session.describe();
    if let Some(link) = &state.site {
        link.annotate(&mut v);
    }
    v
}

#[utoipa::path(
    get,
    path = "/api/sessions/{id}",
    tag = "sessions",
    params(
        ("id" = String, Path, description = "The session, e.g. s1"),
    ),
    responses(
        (status = 200, description = "The session", body = Object),
        (status = 404, description = "not_found: no such session", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn describe(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
    _: Allowed<ToWatch>,
) -> ApiResult {
    let session = state
        .session(&id)
        .ok_or_else(|| ApiError::not_found(format!("no session {id:?}")))?;
    Ok(ok_json(described(&state, &session)))
}

#[utoipa::path(
    post,
    path = "/api/sessions",
    tag = "sessions",
    request_body(content = Object, description = "machine, backend (sim, hardware with address, replay with recording and speed), scenario, control_mode, reflection, trainee, seed, joystick, gain_profile, load_model, force_uncertified: all optional"),
    responses(
        (status = 201, description = "The session started", body = Object),
        (status = 400, description = "invalid_input: a field at fault, named", body = ErrorBody),
        (status = 409, description = "locked: the scenario is a later step of the trainee's curriculum", body = ErrorBody),
        (status = 503, description = "invalid_input: it could not start (too many sessions, the machine link)", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn create(
    State(state): State<Arc<AppState>>,
    Allowed(who, _): Allowed<ToManage>,
    JsonBody(request): JsonBody<SessionRequest>,
) -> ApiResult {
    let detail = serde_json::to_string(&request).unwrap_or_default();
    // A trainee's curriculum unlocks its scenarios one after the other.
    if let (Some(trainee), Some(scenario)) = (&request.trainee, &request.scenario)
        && let Some(why) = crate::curriculum::locked(&state.catalog, trainee, scenario)
            .map_err(|e| ApiError::internal("catalog", e))?
    {
        state.log(
            None,
            &who,
            "POST /api/sessions",
            &detail,
            &format!("refused: {why}"),
        );
        return Err(ApiError::new(StatusCode::CONFLICT, "locked", why));
    }
    let started = match SessionSpec::try_from(request) {
        Ok(spec) => {
            let state = Arc::clone(&state);
            tokio::task::spawn_blocking(move || state.start_session(&spec)).await?
        }
        Err(refused) => Err(refused),
    };
    match started {
        Ok(session) => {
            state.log(
                Some(session.id()),
                &who,
                "POST /api/sessions",
                &detail,
                "ok: started",
            );
            Ok((StatusCode::CREATED, axum::Json(session.describe())).into_response())
        }
        Err(e) => {
            state.log(
                None,
                &who,
                "POST /api/sessions",
                &detail,
                &format!("refused: {e}"),
            );
            let status = match e {
                SpecError::Field { .. } => StatusCode::BAD_REQUEST,
                SpecError::Start(_) => StatusCode::SERVICE_UNAVAILABLE,
            };
            Err(ApiError::new(status, "invalid_input", e))
        }
    }
}

#[utoipa::path(
    delete,
    path = "/api/sessions/{id}",
    tag = "sessions",
    params(
        ("id" = String, Path, description = "The session, e.g. s1"),
    ),
    responses(
        (status = 200, description = "The session ended: what its recording holds", body = Object),
        (status = 404, description = "not_found: no such session", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn end(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
    Allowed(who, _): Allowed<ToManage>,
) -> ApiResult {
    let ended = {
        let (state, id) = (Arc::clone(&state), id.clone());
        tokio::task::spawn_blocking(move || state.end_session(&id)).await?
    };
    let ended = ended.ok_or_else(|| ApiError::not_found(format!("no session {id:?}")))?;
    state.log(Some(&id), &who, "DELETE /api/sessions", &id, "ok: ended");
    Ok(ok_json(ended))
}

/// A PNG of a session's latest state: `?w=&h=` (default 640×360) and `?camera=` (`side`,
/// `top`, `operator`, `iso`: default). 503 when there is no graphics adapter.
#[utoipa::path(
    get,
    path = "/api/sessions/{id}/snapshot.png",
    tag = "sessions",
    params(
        ("id" = String, Path, description = "The session, e.g. s1"),
        ("w" = Option<u32>, Query, description = "Width, px (640)"),
        ("h" = Option<u32>, Query, description = "Height, px (360)"),
        ("camera" = Option<String>, Query, description = "iso, side, top, operator"),
    ),
    responses(
        (status = 200, description = "A PNG of its latest state", content_type = "image/png"),
        (status = 400, description = "invalid_input: a size beyond the largest", body = ErrorBody),
        (status = 404, description = "not_found: no such session", body = ErrorBody),
        (status = 503, description = "no_renderer: no graphics adapter, or the renderer is busy", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn snapshot(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
    Query(query): Query<HashMap<String, String>>,
    _: Allowed<ToWatch>,
) -> ApiResult {
    let session = state
        .session(&id)
        .ok_or_else(|| ApiError::not_found(format!("no session {id:?}")))?;
    let size = |key: &str, default: u32| -> ApiResult<u32> {
        match query.get(key) {
            None => Ok(default),
            Some(v) => v
                .parse()
                .map_err(|_| ApiError::invalid(format!("{key}={v:?}: expected pixels"))),
        }
    };
    let (width, height) = (size("w", 640)?, size("h", 360)?);
    if !(1..=MAX_SNAPSHOT_WIDTH).contains(&width) || !(1..=MAX_SNAPSHOT_HEIGHT).contains(&height) {
        return Err(ApiError::invalid(format!(
            "{width}×{height}: a snapshot is 1 to {MAX_SNAPSHOT_WIDTH} × 1 to {MAX_SNAPSHOT_HEIGHT} pixels"
        )));
    }
    // One render at a time (each holds its frame's memory and a core): a queue of requests
    // waits its turn for a while, then is told the renderer is busy.
    let Ok(Ok(_turn)) =
        tokio::time::timeout(RENDER_WAIT, Arc::clone(&state.renders).acquire_owned()).await
    else {
        return Err(ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "busy",
            "the renderer is busy: try again",
        ));
    };
    let camera_name = query.get("camera").map_or("iso", String::as_str);
    let camera = hydrotwin_render::Camera::from_name(camera_name).ok_or_else(|| {
        ApiError::invalid(format!(
            "camera={camera_name:?}: expected side, top, operator or iso"
        ))
    })?;
    let png = tokio::task::spawn_blocking(move || {
        let renderer = state
            .renderer
            .get_or_init(|| hydrotwin_render::Renderer::new().map_err(|e| e.to_string()))
            .as_ref()
            .map_err(|e| ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "no_renderer", e))?;
        let machine = hydrotwin_sim::machines::load(&session.info.machine)
            .map_err(|e| ApiError::internal("machine", e))?;
        let frame = session.latest_frame();
        let streamed = hydrotwin_render::StreamedState::from_latest(|topic| {
            let frame = frame.as_ref()?;
            let (_, payload) = frame.messages.iter().find(|(t, _)| *t == topic)?;
            serde_json::from_slice(payload).ok()
        });
        let world = match &session.info.scenario {
            Some(name) => hydrotwin_sim::scenario::load(name)
                .ok()
                .map(|s| s.world(&machine)),
            None => Some(crate::launch::soil(&machine)),
        };
        hydrotwin_render::snapshot(
            renderer,
            &machine,
            &streamed.joints_rad,
            streamed.overlays(&machine),
            world.as_ref(),
            camera,
            (width, height),
        )
        .map_err(|e| match e {
            hydrotwin_render::RenderError::Size { .. } => ApiError::invalid(e),
            hydrotwin_render::RenderError::Readback(_) => ApiError::internal("render", e),
            other => ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "no_renderer", other),
        })
    })
    .await??;
    Ok(typed(png, "image/png"))
}

/// `/ws?session=ID` (the first session by default), `foxglove.websocket.v1` or
/// `foxglove.sdk.v1` required.
#[utoipa::path(
    get,
    path = "/ws",
    tag = "sessions",
    params(
        ("session" = Option<String>, Query, description = "The session (the first by default)"),
        ("token" = Option<String>, Query, description = "A token, for clients that cannot send headers"),
    ),
    responses(
        (status = 101, description = "Switching to foxglove.websocket.v1 (or foxglove.sdk.v1)", body = Object),
        (status = 400, description = "invalid_input: not a WebSocket upgrade, or no Foxglove subprotocol offered", body = ErrorBody),
        (status = 404, description = "not_found: no such session", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn websocket(
    State(state): State<Arc<AppState>>,
    Query(query): Query<HashMap<String, String>>,
    caller: Caller,
    axum::Extension(held): axum::Extension<listen::HeldSlot>,
    headers: axum::http::HeaderMap,
    upgrade: WebSocketUpgrade,
) -> Result<Response, ApiError> {
    // Where this client reached the server (its `Host`, checked before any route): the
    // robot description's mesh URLs name it.
    let origin = headers
        .get(axum::http::header::HOST)
        .and_then(|h| h.to_str().ok())
        .map_or_else(String::new, |host| format!("http://{host}"));
    let principal = caller.0;
    let wanted = query.get("session");
    let session = state
        .sessions
        .read()
        .ok()
        .and_then(|sessions| {
            sessions
                .iter()
                .find(|s| wanted.is_none_or(|w| w == s.id()))
                .cloned()
        })
        .ok_or_else(|| ApiError::not_found("no such session"))?;
    let upgrade = ws::foxglove_upgrade(upgrade)?;
    // The connection's place is held for as long as the WebSocket lives.
    Ok(upgrade.on_upgrade(move |socket| async move {
        ws::serve(socket, session, state, (principal, origin)).await;
        drop(held);
    }))
}
