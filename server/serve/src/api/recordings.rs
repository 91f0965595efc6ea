//! `GET /api/recordings`, `GET /api/recordings/{id}`, `GET /api/recordings/{id}/file` and
//! `POST /api/recordings/{id}/replay`.

use super::openapi::{ErrorBody, Refused};
use super::{Allowed, ApiError, ApiResult, JsonBody, ToManage, ToWatch, ok_json};
use crate::AppState;
use crate::catalog::RecordingEntry;
use crate::spec::SessionSpec;
use axum::Router;
use axum::extract::{Path, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use serde_json::{Value, json};
use std::sync::Arc;

pub(super) fn routes() -> Router<Arc<AppState>> {
    Router::new()
        .route("/api/recordings", get(list))
        .route("/api/recordings/{id}", get(describe))
        .route("/api/recordings/{id}/file", get(download))
        .route("/api/recordings/{id}/replay", post(replay))
}

fn recording_json(r: &RecordingEntry) -> Value {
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

/// The catalog's entry for recording `id`.
fn entry(state: &AppState, id: &str) -> ApiResult<RecordingEntry> {
    let number: i64 = id
        .parse()
        .map_err(|_| ApiError::invalid(format!("recording id {id:?} is not a number")))?;
    state
        .catalog
        .recording(number)
        .map_err(|e| ApiError::internal("catalog", e))?
        .ok_or_else(|| ApiError::not_found(format!("no recording {number}")))
}

#[utoipa::path(
    get,
    path = "/api/recordings",
    tag = "recordings",
    responses(
        (status = 200, description = "The catalog's recordings, newest first", body = Object),
        (status = 500, description = "catalog: the catalog could not be read", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn list(State(state): State<Arc<AppState>>, _: Allowed<ToWatch>) -> ApiResult {
    let list = state
        .catalog
        .recordings()
        .map_err(|e| ApiError::internal("catalog", e))?;
    Ok(ok_json(
        json!({"recordings": list.iter().map(recording_json).collect::<Vec<_>>()}),
    ))
}

#[utoipa::path(
    get,
    path = "/api/recordings/{id}",
    tag = "recordings",
    params(
        ("id" = String, Path, description = "The recording's catalog id"),
    ),
    responses(
        (status = 200, description = "The recording", body = Object),
        (status = 400, description = "invalid_input: the id is not a number", body = ErrorBody),
        (status = 404, description = "not_found: no such recording", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn describe(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
    _: Allowed<ToWatch>,
) -> ApiResult {
    Ok(ok_json(recording_json(&entry(&state, &id)?)))
}

#[utoipa::path(
    get,
    path = "/api/recordings/{id}/file",
    tag = "recordings",
    params(
        ("id" = String, Path, description = "The recording's catalog id"),
    ),
    responses(
        (status = 200, description = "The MCAP file", content_type = "application/octet-stream"),
        (status = 400, description = "invalid_input: the id is not a number", body = ErrorBody),
        (status = 404, description = "not_found: no such recording", body = ErrorBody),
        (status = 410, description = "not_found: its file is gone", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn download(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
    _: Allowed<ToWatch>,
) -> ApiResult {
    let entry = entry(&state, &id)?;
    let bytes = tokio::fs::read(&entry.path).await.map_err(|e| {
        ApiError::new(
            StatusCode::GONE,
            "not_found",
            format!("{}: {e}", entry.path.display()),
        )
    })?;
    let name = entry.path.file_name().map_or_else(
        || "recording.mcap".into(),
        |f| f.to_string_lossy().into_owned(),
    );
    let mut response: Response = bytes.into_response();
    let h = response.headers_mut();
    h.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/octet-stream"),
    );
    if let Ok(v) = HeaderValue::from_str(&format!("attachment; filename=\"{name}\"")) {
        h.insert(header::CONTENT_DISPOSITION, v);
    }
    Ok(response)
}

/// `POST /api/recordings/{id}/replay` body.
#[derive(Default, serde::Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct ReplayBody {
    /// Playback speed (default 1).
    #[serde(default)]
    speed: Option<f64>,
}

#[utoipa::path(
    post,
    path = "/api/recordings/{id}/replay",
    tag = "recordings",
    params(
        ("id" = String, Path, description = "The recording's catalog id"),
    ),
    request_body = ReplayBody,
    responses(
        (status = 201, description = "The replay session started", body = Object),
        (status = 400, description = "invalid_input: the id, the speed, or it could not start", body = ErrorBody),
        (status = 404, description = "not_found: no such recording", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn replay(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
    Allowed(who, _): Allowed<ToManage>,
    JsonBody(replay): JsonBody<ReplayBody>,
) -> ApiResult {
    let entry = entry(&state, &id)?;
    let spec = SessionSpec::Replay {
        recording: entry.id,
        speed: replay.speed,
        machine: None,
        trainee: None,
    };
    let session = state.start_session(&spec).map_err(ApiError::invalid)?;
    state.log(
        Some(session.id()),
        &who,
        "POST /api/recordings/replay",
        &id,
        "ok: replaying",
    );
    Ok((StatusCode::CREATED, axum::Json(session.describe())).into_response())
}
