//! `GET /api/alarms` (the active alarms, each with its session, kind, cause, since when and
//! who acknowledged it) and `POST /api/alarms/ack` (`{"session", "kind"}`: supervisors and
//! trainers; logged). The same at a server and at the site hub.

use super::openapi::{ErrorBody, Refused};
use super::{Allowed, ApiError, ApiResult, Authority, JsonBody, ToAcknowledge, ToWatch, ok_json};
use axum::Router;
use axum::extract::State;
use axum::routing::{get, post};
use serde_json::json;
use std::sync::Arc;

pub(crate) fn routes<S: Authority>() -> Router<Arc<S>> {
    Router::new()
        .route("/api/alarms", get(list::<S>))
        .route("/api/alarms/ack", post(acknowledge::<S>))
}

/// The active alarms, oldest first.
#[utoipa::path(
    get,
    path = "/api/alarms",
    tag = "alarms",
    responses(
        (status = 200, description = "The active alarms, oldest first", body = Object),
        Refused,
    ),
)]
pub(crate) async fn list<S: Authority>(
    State(state): State<Arc<S>>,
    _: Allowed<ToWatch>,
) -> ApiResult {
    let alarms = state
        .alarms()
        .update(state.raised(), crate::catalog::now_ms());
    Ok(ok_json(json!({"alarms": alarms})))
}

/// `POST /api/alarms/ack` body.
#[derive(Default, serde::Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct Acknowledgement {
    /// The session (as `GET /api/alarms` names it).
    #[serde(default)]
    session: String,
    /// The alarm's kind.
    #[serde(default)]
    kind: String,
}

#[utoipa::path(
    post,
    path = "/api/alarms/ack",
    tag = "alarms",
    request_body = Acknowledgement,
    responses(
        (status = 200, description = "Acknowledged (logged)", body = Object),
        (status = 400, description = "invalid_input: the body", body = ErrorBody),
        (status = 404, description = "not_found: no such alarm", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn acknowledge<S: Authority>(
    State(state): State<Arc<S>>,
    Allowed(who, _): Allowed<ToAcknowledge>,
    JsonBody(ack): JsonBody<Acknowledgement>,
) -> ApiResult {
    state
        .alarms()
        .update(state.raised(), crate::catalog::now_ms());
    let done = state
        .alarms()
        .acknowledge(&ack.session, &ack.kind, &who.name);
    let outcome = match &done {
        Ok(()) => "ok: acknowledged".to_owned(),
        Err(e) => format!("refused: {e}"),
    };
    state.log(
        Some(&ack.session),
        &who,
        "POST /api/alarms/ack",
        &ack.kind,
        &outcome,
    );
    done.map_err(ApiError::not_found)?;
    Ok(ok_json(
        json!({"acknowledged": {"session": ack.session, "kind": ack.kind, "by": who.name}}),
    ))
}
