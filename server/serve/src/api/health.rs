//! `GET /healthz` (the process answers), `GET /metrics` (its figures, for a scraper) and
//! `GET /readyz` (it can do its work: the catalog
//! takes a write, the recordings directory takes a file, every live session's loop is
//! ticking, the site's bus is connected where one is configured; at the hub its catalog and
//! the bus), for a supervisor of the service (systemd, a load balancer, Kubernetes). No
//! token: they say nothing a watcher may not see. `/readyz` answers 200 when every check
//! passes, else 503, with each check's outcome in words.

use super::openapi::Refused;
use super::{ApiResult, ok_json};
use crate::AppState;
use axum::Router;
use axum::extract::State;
use axum::http::StatusCode;
use axum::response::IntoResponse;
use axum::routing::get;
use serde_json::{Value, json};
use std::sync::Arc;

pub(crate) fn routes() -> Router<Arc<AppState>> {
    Router::new()
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
        .route("/metrics", get(metrics))
}

/// The server in the Prometheus text format ([`crate::metrics`]), for whoever may watch
/// (anonymous on loopback by default; else a token, as a scraper's `authorization`).
#[utoipa::path(
    get,
    path = "/metrics",
    tag = "health",
    responses(
        (status = 200, description = "The Prometheus text format (0.0.4)", content_type = "text/plain; version=0.0.4"),
        Refused,
    ),
)]
pub(crate) async fn metrics(
    State(state): State<Arc<AppState>>,
    _: super::Allowed<super::ToWatch>,
) -> ApiResult {
    let sessions = state.sessions.read().map(|s| s.clone()).unwrap_or_default();
    let text = crate::metrics::render(&sessions, state.connections.counts(), &state.refusals)
        .map_err(|e| super::ApiError::internal("metrics", e))?;
    Ok(super::typed(
        text.into_bytes(),
        "text/plain; version=0.0.4; charset=utf-8",
    ))
}

/// The process answers: its version, server id and how many sessions it runs.
#[utoipa::path(
    get,
    path = "/healthz",
    tag = "health",
    responses(
        (status = 200, description = "The process answers: status, version, server, sessions", body = Object),
    ),
)]
pub(crate) async fn healthz(State(state): State<Arc<AppState>>) -> ApiResult {
    let sessions = state.sessions.read().map_or(0, |s| s.len());
    Ok(ok_json(json!({
        "status": "ok",
        "version": env!("CARGO_PKG_VERSION"),
        "server": state.server_id,
        "sessions": sessions,
    })))
}

/// One check's outcome: `{"ok": true}` or `{"ok": false, "error": why}` (with `detail`).
fn outcome(result: Result<Value, String>) -> Value {
    match result {
        Ok(Value::Null) => json!({"ok": true}),
        Ok(detail) => json!({"ok": true, "detail": detail}),
        Err(error) => json!({"ok": false, "error": error}),
    }
}

/// `catalog` takes a write (rolled back), off the async threads.
pub(crate) async fn catalog_writable(
    catalog: Arc<crate::catalog::Catalog>,
) -> Result<Value, String> {
    tokio::task::spawn_blocking(move || catalog.check_writable().map_err(|e| e.to_string()))
        .await
        .unwrap_or_else(|e| Err(e.to_string()))
        .map(|()| Value::Null)
}

/// The site's bus is connected (where a site is configured).
pub(crate) fn site_connected(link: Option<&crate::site::SiteLink>) -> Result<Value, String> {
    match link {
        None => Ok(json!("no site configured")),
        Some(link) if link.state() == "connected" => Ok(Value::Null),
        Some(_) => Err("the site's bus is not connected (it keeps trying)".to_owned()),
    }
}

/// `{"ready", "checks"}` of named outcomes: 200 when every one passed, else 503.
pub(crate) fn ready(checks: Vec<(&str, Result<Value, String>)>) -> axum::response::Response {
    let ready = checks.iter().all(|(_, c)| c.is_ok());
    let checks: serde_json::Map<String, Value> = checks
        .into_iter()
        .map(|(name, c)| (name.to_owned(), outcome(c)))
        .collect();
    let status = if ready {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    (
        status,
        axum::Json(json!({"ready": ready, "checks": checks})),
    )
        .into_response()
}

/// Every check, each in words; 503 when one fails.
#[utoipa::path(
    get,
    path = "/readyz",
    tag = "health",
    responses(
        (status = 200, description = "Ready: every check passed", body = Object),
        (status = 503, description = "Not ready: each check in words", body = Object),
    ),
)]
pub(crate) async fn readyz(State(state): State<Arc<AppState>>) -> ApiResult {
    let catalog = catalog_writable(Arc::clone(&state.catalog)).await;
    let recordings = match state.recordings_dir() {
        None => Ok(json!("no data directory: sessions are not recorded")),
        Some(dir) => {
            let dir = dir.to_path_buf();
            tokio::task::spawn_blocking(move || writable(&dir))
                .await
                .unwrap_or_else(|e| Err(e.to_string()))
                .map(|()| Value::Null)
        }
    };
    let now_ns = hydrotwin_record::unix_now_ns();
    let described: Vec<Value> = state
        .sessions
        .read()
        .map(|s| s.iter().map(|s| s.describe()).collect())
        .unwrap_or_default();
    let sessions = loops_ticking(&described, now_ns);
    let site = site_connected(state.site.as_deref());
    Ok(ready(vec![
        ("catalog", catalog),
        ("recordings", recordings),
        ("sessions", sessions),
        ("site", site),
    ]))
}

/// `dir` takes a file: one is made, written and removed.
fn writable(dir: &std::path::Path) -> Result<(), String> {
    let probe = dir.join(format!(".readyz-{}", std::process::id()));
    std::fs::write(&probe, b"readyz")
        .and_then(|()| std::fs::remove_file(&probe))
        .map_err(|e| format!("{}: {e}", dir.display()))
}

/// Every live session's loop has ticked within [`crate::alarms::STALE_AFTER_NS`] of
/// `now_ns` (a replay has no loop); the count, or which have not.
fn loops_ticking(described: &[Value], now_ns: u64) -> Result<Value, String> {
    let mut stalled = Vec::new();
    let mut live = 0;
    for d in described.iter().filter(|d| d["backend"] != "replay") {
        live += 1;
        let at = d["status"]["unix_time_ns"].as_u64();
        let fresh = at.is_some_and(|at| now_ns.saturating_sub(at) <= crate::alarms::STALE_AFTER_NS);
        if !fresh {
            stalled.push(d["id"].as_str().unwrap_or("?").to_owned());
        }
    }
    if stalled.is_empty() {
        Ok(json!(format!("{live} live session loops ticking")))
    } else {
        Err(format!(
            "no tick for over {} s from: {}",
            crate::alarms::STALE_AFTER_NS / 1_000_000_000,
            stalled.join(", ")
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_loop_is_ticking_while_its_status_is_fresh_and_a_replay_has_none() {
        let now = 50_000_000_000;
        let session = |id: &str, backend: &str, at: Option<u64>| json!({"id": id, "backend": backend, "status": {"unix_time_ns": at}});
        assert!(loops_ticking(&[session("s1", "sim", Some(now - 100_000_000))], now).is_ok());
        let stalled = loops_ticking(
            &[
                session("s1", "sim", Some(now - 100_000_000)),
                session("s2", "hardware", Some(now - 3_000_000_000)),
                session("s3", "sim", None),
                session("s4", "replay", None),
            ],
            now,
        );
        assert_eq!(stalled, Err("no tick for over 1 s from: s2, s3".to_owned()));
        assert!(loops_ticking(&[], now).is_ok());
    }

    #[test]
    fn a_directory_that_is_gone_is_not_writable() {
        let dir = std::env::temp_dir().join(format!("hydrotwin-readyz-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        assert!(writable(&dir).is_ok());
        std::fs::remove_dir_all(&dir).unwrap();
        let error = writable(&dir).unwrap_err();
        assert!(error.contains("hydrotwin-readyz"), "{error}");
    }
}
