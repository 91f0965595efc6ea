//! The hub's REST routes and `/ws` (see [`super`]); `/api/me`, sign-in and the machines'
//! models are a server's own ([`crate::api`]).

use super::HubState;
use super::roster::split_id;
use crate::api::{Allowed, ApiError, ApiResult, Caller, ToAudit, ToStop, ToWatch, ok_json};
use crate::auth::Action;
use axum::Router;
use axum::extract::{Path, Query, State, WebSocketUpgrade};
use axum::response::Response;
use axum::routing::{get, post};
use serde_json::{Value, json};
use std::collections::HashMap;
use std::sync::Arc;

/// Every route of the hub.
pub fn router() -> Router<Arc<HubState>> {
    Router::new()
        .route("/api/sessions", get(sessions))
        .route("/api/sessions/{id}", get(session))
        .route("/api/sessions/{id}/estop", post(estop))
        .route("/api/sessions/{id}/disable", post(disable))
        .route("/api/events", get(events))
        .route("/api/scores", get(scores))
        .route("/api/trainees/{name}/scores", get(trainee_scores))
        .route("/ws", get(websocket))
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
        .merge(crate::api::account::routes())
        .merge(crate::api::machines::routes())
        .merge(crate::api::alarms::routes())
}

/// The hub's process answers: its version and how many sessions of the site it knows.
async fn healthz(State(hub): State<Arc<HubState>>) -> ApiResult {
    let sessions = hub.with_roster(|r, now| r.sessions(now).len());
    Ok(ok_json(json!({
        "status": "ok",
        "version": env!("CARGO_PKG_VERSION"),
        "hub": hub.run_id,
        "sessions": sessions,
    })))
}

/// Ready: the hub's catalog takes a write and the site's bus is connected; 503 with which
/// is not.
async fn readyz(State(hub): State<Arc<HubState>>) -> ApiResult {
    use crate::api::health;
    let catalog = health::catalog_writable(hub.catalog()).await;
    let site = health::site_connected(Some(&hub.link));
    Ok(health::ready(vec![("catalog", catalog), ("site", site)]))
}

/// Every session of the site (`id` `<server>.<session>`, `server`, `state` `live`|`lost`,
/// `alerts`, and what its server says of it), the servers and the site's alerts.
async fn sessions(State(hub): State<Arc<HubState>>, _: Allowed<ToWatch>) -> ApiResult {
    let (sessions, servers, alerts) =
        hub.with_roster(|r, now| (r.sessions(now), r.servers(now), r.alerts(now)));
    Ok(ok_json(json!({
        "site": hub.link.config.site,
        "bus": hub.link.state(),
        "sessions": sessions,
        "servers": servers,
        "alerts": alerts,
    })))
}

async fn session(
    State(hub): State<Arc<HubState>>,
    Path(id): Path<String>,
    _: Allowed<ToWatch>,
) -> ApiResult {
    hub.with_roster(|r, now| r.session(&id, now))
        .map(ok_json)
        .ok_or_else(|| ApiError::not_found(format!("no session {id:?} on the site")))
}

async fn estop(
    State(hub): State<Arc<HubState>>,
    Path(id): Path<String>,
    Allowed(who, _): Allowed<ToStop>,
) -> ApiResult {
    stopped(&hub, &who, &id, "estop").await
}

async fn disable(
    State(hub): State<Arc<HubState>>,
    Path(id): Path<String>,
    Allowed(who, _): Allowed<ToStop>,
) -> ApiResult {
    stopped(&hub, &who, &id, "disable").await
}

async fn stopped(
    hub: &HubState,
    who: &crate::auth::Principal,
    id: &str,
    command: &str,
) -> ApiResult {
    let asked = std::time::Instant::now();
    let reply = hub.stop(who, id, command).await?;
    Ok(ok_json(json!({
        "ok": true, "session": id, "command": command,
        "answered_ms": asked.elapsed().as_secs_f64() * 1e3, "reply": reply,
    })))
}

/// `?limit=` (1 to 10 000, default `default`).
fn limit_of(query: &HashMap<String, String>, default: usize) -> Result<usize, ApiError> {
    match query.get("limit").map(|l| l.parse::<usize>()) {
        None => Ok(default),
        Some(Ok(l)) if (1..=10_000).contains(&l) => Ok(l),
        Some(_) => Err(ApiError::invalid("limit: expected 1 to 10000")),
    }
}

/// The site's event log from its JetStream stream (as [`super::book`] holds it), oldest first: `?session=<server>.<session>`,
/// `?server=`, `?limit=` (200). Each event as its server kept it, with `session_id` the hub's
/// id, `server` the server's name and `seq` its place in the stream.
async fn events(
    State(hub): State<Arc<HubState>>,
    Query(query): Query<HashMap<String, String>>,
    _: Allowed<ToAudit>,
) -> ApiResult {
    let limit = limit_of(&query, 200)?;
    let session = query.get("session").map(|s| split_id(s).unwrap_or((s, "")));
    let server = query.get("server");
    let keep = |e: &Value| {
        let from = e["server_name"].as_str().unwrap_or("");
        server.is_none_or(|s| s == from)
            && session.is_none_or(|(s, id)| s == from && e["session"] == id)
    };
    let mut events = hub.events.newest(keep, limit);
    for e in &mut events {
        let (server, session) = (e["server_name"].clone(), e["session"].clone());
        if let Some(o) = e.as_object_mut() {
            o.insert("server".into(), server.clone());
            o.insert(
                "session_id".into(),
                match (server.as_str(), session.as_str()) {
                    (Some(s), Some(id)) => json!(super::roster::hub_id(s, id)),
                    _ => Value::Null,
                },
            );
        }
    }
    Ok(ok_json(json!({"events": events})))
}

/// The site's score book from its JetStream stream, oldest first: `?trainee=`, `?limit=`
/// (200 score sets).
async fn scores(
    State(hub): State<Arc<HubState>>,
    Query(query): Query<HashMap<String, String>>,
    _: Allowed<ToAudit>,
) -> ApiResult {
    let limit = limit_of(&query, 200)?;
    scored(&hub, query.get("trainee").map(String::as_str), limit).await
}

/// One trainee's score sets, site-wide.
async fn trainee_scores(
    State(hub): State<Arc<HubState>>,
    Path(name): Path<String>,
    Query(query): Query<HashMap<String, String>>,
    _: Allowed<ToAudit>,
) -> ApiResult {
    let limit = limit_of(&query, 200)?;
    scored(&hub, Some(&name), limit).await
}

async fn scored(hub: &HubState, trainee: Option<&str>, limit: usize) -> ApiResult {
    let keep = |s: &Value| trainee.is_none_or(|t| s["trainee"] == t);
    let sets = hub.scores.newest(keep, limit);
    Ok(ok_json(json!({"scores": sets})))
}

/// `/ws?session=<server>.<session>`: the session's telemetry relayed from the bus
/// ([`super::relay`]), `foxglove.websocket.v1` or `foxglove.sdk.v1` required.
async fn websocket(
    State(hub): State<Arc<HubState>>,
    Query(query): Query<HashMap<String, String>>,
    caller: Caller,
    axum::Extension(held): axum::Extension<crate::listen::HeldSlot>,
    upgrade: WebSocketUpgrade,
) -> Result<Response, ApiError> {
    let who = caller.may(Action::Watch)?.clone();
    let id = query
        .get("session")
        .ok_or_else(|| ApiError::invalid("?session=<server>.<session> is required at the hub"))?
        .clone();
    let described = hub
        .with_roster(|r, now| r.session(&id, now))
        .ok_or_else(|| ApiError::not_found(format!("no session {id:?} on the site")))?;
    if hub.link.client().is_none() {
        return Err(ApiError::new(
            axum::http::StatusCode::SERVICE_UNAVAILABLE,
            "site",
            "the site bus is not joined",
        ));
    }
    let upgrade = crate::ws::foxglove_upgrade(upgrade)?;
    // The connection's place is held for as long as the WebSocket lives.
    Ok(upgrade.on_upgrade(move |socket| async move {
        super::relay::serve(socket, hub, who, id, described).await;
        drop(held);
    }))
}
