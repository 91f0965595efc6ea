//! `GET /api/events?session=&limit=`: the event log (supervisors, operators, trainers).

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

async fn list(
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
