//! The hub's REST routes and `/ws` (see [`super`]); `/api/me`, sign-in and the machines'
//! models are a server's own ([`crate::api`]).

use super::HubState;
use super::roster::split_id;
use crate::api::openapi::{ErrorBody, Refused};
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
        .route("/api/openapi.json", get(openapi))
        .merge(crate::api::account::routes())
        .merge(crate::api::machines::routes())
        .merge(crate::api::alarms::routes())
}

/// The hub's process answers: its version and how many sessions of the site it knows.
#[utoipa::path(
    get,
    path = "/healthz",
    tag = "hub",
    responses(
        (status = 200, description = "The hub's process answers: version, sessions", body = Object),
    ),
)]
pub(crate) async fn healthz(State(hub): State<Arc<HubState>>) -> ApiResult {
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
#[utoipa::path(
    get,
    path = "/readyz",
    tag = "hub",
    responses(
        (status = 200, description = "Ready: the catalog takes a write, the bus is connected", body = Object),
        (status = 503, description = "Not ready: which check failed", body = Object),
    ),
)]
pub(crate) async fn readyz(State(hub): State<Arc<HubState>>) -> ApiResult {
    use crate::api::health;
    let catalog = health::catalog_writable(hub.catalog()).await;
    let site = health::site_connected(Some(&hub.link));
    Ok(health::ready(vec![("catalog", catalog), ("site", site)]))
}

/// Every session of the site (`id` `<server>.<session>`, `server`, `state` `live`|`lost`,
/// `alerts`, and what its server says of it), the servers and the site's alerts.
#[utoipa::path(
    get,
    path = "/api/sessions",
    tag = "hub",
    responses(
        (status = 200, description = "Every session of the site, the servers and the site's alerts", body = Object),
        Refused,
    ),
)]
pub(crate) async fn sessions(State(hub): State<Arc<HubState>>, _: Allowed<ToWatch>) -> ApiResult {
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

#[utoipa::path(
    get,
    path = "/api/sessions/{id}",
    tag = "hub",
    params(
        ("id" = String, Path, description = "<server>.<session>"),
    ),
    responses(
        (status = 200, description = "The session as its server last said", body = Object),
        (status = 404, description = "not_found: no such session on the site", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn session(
    State(hub): State<Arc<HubState>>,
    Path(id): Path<String>,
    _: Allowed<ToWatch>,
) -> ApiResult {
    hub.with_roster(|r, now| r.session(&id, now))
        .map(ok_json)
        .ok_or_else(|| ApiError::not_found(format!("no session {id:?} on the site")))
}

#[utoipa::path(
    post,
    path = "/api/sessions/{id}/estop",
    tag = "hub",
    params(
        ("id" = String, Path, description = "<server>.<session>"),
    ),
    responses(
        (status = 200, description = "Its server e-stopped it: the reply and how long it took", body = Object),
        (status = 404, description = "site: no such session on the site", body = ErrorBody),
        (status = 502, description = "site: the server answered otherwise", body = ErrorBody),
        (status = 503, description = "site: the bus is not joined", body = ErrorBody),
        (status = 504, description = "site: the server did not answer in time", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn estop(
    State(hub): State<Arc<HubState>>,
    Path(id): Path<String>,
    Allowed(who, _): Allowed<ToStop>,
) -> ApiResult {
    stopped(&hub, &who, &id, "estop").await
}

#[utoipa::path(
    post,
    path = "/api/sessions/{id}/disable",
    tag = "hub",
    params(
        ("id" = String, Path, description = "<server>.<session>"),
    ),
    responses(
        (status = 200, description = "Its server disabled it: the reply and how long it took", body = Object),
        (status = 404, description = "site: no such session on the site", body = ErrorBody),
        (status = 502, description = "site: the server answered otherwise", body = ErrorBody),
        (status = 503, description = "site: the bus is not joined", body = ErrorBody),
        (status = 504, description = "site: the server did not answer in time", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn disable(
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
#[utoipa::path(
    get,
    path = "/api/events",
    tag = "hub",
    params(
        ("session" = Option<String>, Query, description = "<server>.<session>"),
        ("server" = Option<String>, Query, description = "A server's name"),
        ("limit" = Option<u32>, Query, description = "How many (200; 1 to 10000)"),
    ),
    responses(
        (status = 200, description = "The site's event log, oldest first", body = Object),
        (status = 400, description = "invalid_input: limit beyond 1 to 10000", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn events(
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
#[utoipa::path(
    get,
    path = "/api/scores",
    tag = "hub",
    params(
        ("trainee" = Option<String>, Query, description = "Only this trainee's"),
        ("limit" = Option<u32>, Query, description = "How many (200)"),
    ),
    responses(
        (status = 200, description = "The site's score sets, oldest first", body = Object),
        (status = 400, description = "invalid_input: limit beyond 1 to 10000", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn scores(
    State(hub): State<Arc<HubState>>,
    Query(query): Query<HashMap<String, String>>,
    _: Allowed<ToAudit>,
) -> ApiResult {
    let limit = limit_of(&query, 200)?;
    scored(&hub, query.get("trainee").map(String::as_str), limit).await
}

/// One trainee's score sets, site-wide.
#[utoipa::path(
    get,
    path = "/api/trainees/{name}/scores",
    tag = "hub",
    params(
        ("name" = String, Path, description = "The trainee"),
        ("limit" = Option<u32>, Query, description = "How many (200)"),
    ),
    responses(
        (status = 200, description = "The trainee's score sets, site-wide", body = Object),
        (status = 400, description = "invalid_input: limit beyond 1 to 10000", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn trainee_scores(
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
#[utoipa::path(
    get,
    path = "/ws",
    tag = "hub",
    params(
        ("session" = String, Query, description = "<server>.<session>"),
        ("token" = Option<String>, Query, description = "A token, for clients that cannot send headers"),
    ),
    responses(
        (status = 101, description = "Switching to foxglove.websocket.v1: the session's telemetry relayed from the bus"),
        (status = 400, description = "invalid_input: no ?session=, not an upgrade, or no Foxglove subprotocol", body = ErrorBody),
        (status = 404, description = "not_found: no such session on the site", body = ErrorBody),
        (status = 503, description = "site: the bus is not joined", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn websocket(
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

/// The hub's API as OpenAPI 3.1 ([`HubApiDoc`]).
#[utoipa::path(get, path = "/api/openapi.json", tag = "hub",
    responses((status = 200, description = "The hub's REST API as OpenAPI 3.1", body = Object)))]
pub(crate) async fn openapi() -> ApiResult {
    use utoipa::OpenApi;
    let text = HubApiDoc::openapi()
        .to_json()
        .map_err(|e| ApiError::internal("internal", e))?;
    Ok(crate::api::typed(text.into_bytes(), "application/json"))
}

/// The hub's REST API: its own routes and those it shares with a server (account,
/// machines, alarms), from their handlers' annotations.
#[derive(utoipa::OpenApi)]
#[openapi(
    info(
        title = "hydrotwin hub",
        description = "The site console: every server and session of a site on its NATS bus, their telemetry relayed at /ws, e-stops over the bus."
    ),
    paths(
        healthz,
        readyz,
        sessions,
        session,
        estop,
        disable,
        events,
        scores,
        trainee_scores,
        websocket,
        openapi,
        crate::api::account::me,
        crate::api::account::sign_in,
        crate::api::account::sign_out,
        crate::api::machines::library,
        crate::api::machines::machine_model,
        crate::api::machines::robot_description,
        crate::api::machines::robot_mesh,
        crate::api::alarms::list,
        crate::api::alarms::acknowledge,
    ),
    components(schemas(ErrorBody, crate::api::openapi::ErrorDetail))
)]
pub struct HubApiDoc;
