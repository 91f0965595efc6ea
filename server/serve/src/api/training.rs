//! `POST /api/scenarios/{name}/run` (a scripted run, its scores kept for the trainee) and
//! `GET /api/trainees/{name}/scores`.

use super::{Allowed, ApiError, ApiResult, JsonBody, ToAudit, ToManage, ok_json};
use crate::AppState;
use crate::catalog::Score;
use axum::Router;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::routing::{get, post};
use serde_json::json;
use std::sync::Arc;

pub(super) fn routes() -> Router<Arc<AppState>> {
    Router::new()
        .route("/api/scenarios/{name}/run", post(run_scenario))
        .route("/api/trainees/{name}/scores", get(trainee_scores))
}

/// `POST /api/scenarios/{name}/run` body.
#[derive(Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RunBody {
    /// Whose scores these are.
    #[serde(default)]
    trainee: Option<String>,
    /// The sensor-noise seed (default the scenario's).
    #[serde(default)]
    seed: Option<u64>,
}

async fn run_scenario(
    State(state): State<Arc<AppState>>,
    Path(name): Path<String>,
    Allowed(who, _): Allowed<ToManage>,
    JsonBody(run): JsonBody<RunBody>,
) -> ApiResult {
    if !hydrotwin_sim::scenario::BUILTIN
        .iter()
        .any(|(n, _)| *n == name)
    {
        return Err(ApiError::not_found(format!("no scenario {name:?}")));
    }
    let scenario =
        hydrotwin_sim::scenario::load(&name).map_err(|e| ApiError::internal("scenario", e))?;
    let options = hydrotwin_sim::scenario::RunOptions {
        seed: run.seed,
        ..hydrotwin_sim::scenario::RunOptions::default()
    };
    let result =
        tokio::task::spawn_blocking(move || hydrotwin_sim::scenario::run(&scenario, &options))
            .await?
            .map_err(|e| ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "simulation", e))?;
    let scores: Vec<Score<'_>> = result
        .metrics
        .iter()
        .map(|m| Score {
            trainee: run.trainee.as_deref(),
            scenario: &name,
            metric: &m.name,
            value: Some(m.value).filter(|v| v.is_finite()),
            passed: m.passed,
        })
        .collect();
    state
        .catalog
        .add_scores(&scores)
        .map_err(|e| ApiError::internal("catalog", e))?;
    let verdict = if result.passed() { "passed" } else { "failed" };
    state.log(
        None,
        &who,
        "POST /api/scenarios/run",
        &name,
        &format!("ok: {verdict}"),
    );
    Ok(ok_json(result.to_json()))
}

async fn trainee_scores(
    State(state): State<Arc<AppState>>,
    Path(name): Path<String>,
    _: Allowed<ToAudit>,
) -> ApiResult {
    let scores = state
        .catalog
        .scores_of(&name)
        .map_err(|e| ApiError::internal("catalog", e))?;
    Ok(ok_json(json!({"trainee": name, "scores": scores})))
}
