//! `GET /api/events?session=&limit=`: the event log (supervisors, operators, trainers).

use super::openapi::{ErrorBody, Refused};
use super::{Allowed, ApiError, ApiResult, ToAudit, ok_json};
use crate::AppState;
use axum::Router;
use axum::extract::{Query, State};
use axum::routing::get;
use serde_json::json;
use std::collections::HashMap;
use std::sync::Arc;

pub(super) fn routes() -> Router<Arc<AppState>> {
    Router::new().route("/api/events", get(list))
}

#[utoipa::path(
    get,
    path = "/api/events",
    tag = "events",
    params(
        ("limit" = Option<u32>, Query, description = "How many (1 to 10000)"),
        ("session" = Option<String>, Query, description = "Only this session's"),
    ),
    responses(
        (status = 200, description = "The event log, newest first", body = Object),
        (status = 400, description = "invalid_input: limit beyond 1 to 10000", body = ErrorBody),
        (status = 500, description = "catalog: the catalog could not be read", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn list(
    State(state): State<Arc<AppState>>,
    Query(query): Query<HashMap<String, String>>,
    _: Allowed<ToAudit>,
) -> ApiResult {
    let limit = match query.get("limit").map(|l| l.parse::<usize>()) {
        None => 200,
        Some(Ok(l)) if (1..=10_000).contains(&l) => l,
        Some(_) => return Err(ApiError::invalid("limit: expected 1 to 10000")),
    };
    let events = state
        .catalog
        .events(
            &state.server_id,
            query.get("session").map(String::as_str),
            limit,
        )
        .map_err(|e| ApiError::internal("catalog", e))?;
    Ok(ok_json(json!({"events": events})))
}
