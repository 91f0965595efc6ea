//! `GET /api/recordings`, `GET /api/recordings/{id}`, `GET /api/recordings/{id}/file` and
//! `POST /api/recordings/{id}/replay`.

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

async fn list(State(state): State<Arc<AppState>>, _: Allowed<ToWatch>) -> ApiResult {
    let list = state
        .catalog
        .recordings()
        .map_err(|e| ApiError::internal("catalog", e))?;
    Ok(ok_json(
        json!({"recordings": list.iter().map(recording_json).collect::<Vec<_>>()}),
    ))
}

async fn describe(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
    _: Allowed<ToWatch>,
) -> ApiResult {
    Ok(ok_json(recording_json(&entry(&state, &id)?)))
}

async fn download(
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
#[derive(Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ReplayBody {
    /// Playback speed (default 1).
    #[serde(default)]
    speed: Option<f64>,
}

async fn replay(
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
