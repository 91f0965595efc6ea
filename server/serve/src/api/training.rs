//! `POST /api/scenarios/{name}/run` (a scripted run, its scores kept for the trainee),
//! `GET /api/trainees/{name}/scores`, and a driven attempt at a scenario as kept:
//! `GET /api/attempts/{id}` (its score, incidents and recording) and
//! `GET /api/attempts/{id}/rescore` (its input log replayed through the same loop) and
//! `GET /api/attempts/{id}/comparison` (it beside the scenario's reference run).

use super::openapi::{ErrorBody, Refused};
use super::{Allowed, ApiError, ApiResult, JsonBody, ToAudit, ToManage, ok_json};
use crate::AppState;
use crate::catalog::Score;
use axum::Router;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::routing::{get, post, put};
use serde_json::json;
use std::sync::Arc;

pub(super) fn routes() -> Router<Arc<AppState>> {
    Router::new()
        .route("/api/scenarios/{name}/run", post(run_scenario))
        .route("/api/trainees/{name}/scores", get(trainee_scores))
        .route("/api/trainees/{name}", get(trainee))
        .route("/api/trainees/{name}/report", get(trainee_report))
        .route("/api/trainees/{name}/curriculum", put(assign_curriculum))
        .route("/api/curricula", get(curricula))
        .route("/api/curricula/{name}", put(put_curriculum))
        .route("/api/class", get(class))
        .route("/api/attempts/{id}", get(attempt))
        .route("/api/attempts/{id}/notes", post(note_attempt))
        .route("/api/sessions/{id}/attempt", post(instruct_attempt))
        .route("/api/attempts/{id}/rescore", get(rescore_attempt))
        .route("/api/attempts/{id}/comparison", get(compare_attempt))
}

/// `POST /api/scenarios/{name}/run` body.
#[derive(Default, serde::Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct RunBody {
    /// Whose scores these are.
    #[serde(default)]
    trainee: Option<String>,
    /// The sensor-noise seed (default the scenario's).
    #[serde(default)]
    seed: Option<u64>,
}

#[utoipa::path(
    post,
    path = "/api/scenarios/{name}/run",
    tag = "training",
    params(
        ("name" = String, Path, description = "A built-in scenario"),
    ),
    request_body = RunBody,
    responses(
        (status = 200, description = "The run's metrics and score, kept in the catalog", body = Object),
        (status = 400, description = "invalid_input: a field at fault", body = ErrorBody),
        (status = 404, description = "not_found: no such scenario", body = ErrorBody),
        (status = 422, description = "simulation: the run could not go on", body = ErrorBody),
        (status = 500, description = "catalog: the score could not be kept", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn run_scenario(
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

#[utoipa::path(
    get,
    path = "/api/trainees/{name}/scores",
    tag = "training",
    params(
        ("name" = String, Path, description = "The trainee"),
    ),
    responses(
        (status = 200, description = "The trainee's last 20 scores", body = Object),
        (status = 500, description = "catalog: the catalog could not be read", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn trainee_scores(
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

/// The kept attempt `id`, or why there is none.
fn kept_attempt(state: &AppState, id: i64) -> ApiResult<crate::catalog::AttemptRecord> {
    state
        .catalog
        .attempt(id)
        .map_err(|e| ApiError::internal("catalog", e))?
        .ok_or_else(|| ApiError::not_found(format!("no attempt {id}")))
}

#[utoipa::path(
    get,
    path = "/api/attempts/{id}",
    tag = "training",
    params(("id" = i64, Path, description = "The attempt's catalog id")),
    responses(
        (status = 200, description = "The attempt: trainee, scenario, when, how long, completed, passed, each metric, its incidents, its recording, what its session was started from", body = Object),
        (status = 404, description = "not_found: no such attempt", body = ErrorBody),
        (status = 500, description = "catalog: the catalog could not be read", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn attempt(
    State(state): State<Arc<AppState>>,
    Path(id): Path<i64>,
    _: Allowed<ToAudit>,
) -> ApiResult {
    let record = kept_attempt(&state, id)?;
    Ok(ok_json(json!(record)))
}

#[utoipa::path(
    get,
    path = "/api/attempts/{id}/rescore",
    tag = "training",
    params(("id" = i64, Path, description = "The attempt's catalog id")),
    responses(
        (status = 200, description = "The attempt scored again from its input log: `{metrics, incidents, elapsed_s, completed, passed, same}` (`same`: every metric and incident as kept)", body = Object),
        (status = 404, description = "not_found: no such attempt", body = ErrorBody),
        (status = 409, description = "no_input_log: the attempt kept none (a joystick gateway drove it, or the loop dropped ticks)", body = ErrorBody),
        (status = 422, description = "rescore: its setup or log could not be replayed", body = ErrorBody),
        (status = 500, description = "catalog: the catalog could not be read", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn rescore_attempt(
    State(state): State<Arc<AppState>>,
    Path(id): Path<i64>,
    _: Allowed<ToAudit>,
) -> ApiResult {
    let (record, setup, log) = kept_inputs(&state, id)?;
    let scored = tokio::task::spawn_blocking(move || crate::attempt::rescore(&setup, &log))
        .await?
        .map_err(|e| ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "rescore", e.to_string()))?;
    let metrics = scored.metrics_json();
    let incidents = json!(scored.incidents);
    let same = metrics == record.metrics && incidents == record.incidents;
    Ok(ok_json(json!({
        "attempt": id,
        "metrics": metrics,
        "incidents": incidents,
        "elapsed_s": scored.elapsed_s,
        "completed": scored.completed,
        "passed": scored.passed(),
        "same": same,
    })))
}

/// The kept attempt `id` with what replays it: its setup and its input log, or why they
/// cannot be had (none kept: 409; not readable: 422).
fn kept_inputs(
    state: &AppState,
    id: i64,
) -> ApiResult<(
    crate::catalog::AttemptRecord,
    crate::attempt::AttemptSetup,
    crate::attempt::InputLog,
)> {
    let record = kept_attempt(state, id)?;
    let inputs = state
        .catalog
        .attempt_inputs(id)
        .map_err(|e| ApiError::internal("catalog", e))?
        .ok_or_else(|| {
            ApiError::new(
                StatusCode::CONFLICT,
                "no_input_log",
                format!("attempt {id} kept no input log (a joystick gateway drove it, or its loop dropped ticks)"),
            )
        })?;
    let unprocessable =
        |why: String| ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "rescore", why);
    let setup =
        crate::attempt::AttemptSetup::from_description(&record.setup).map_err(unprocessable)?;
    let log = crate::attempt::InputLog::decode(&inputs).map_err(unprocessable)?;
    Ok((record, setup, log))
}

#[utoipa::path(
    get,
    path = "/api/attempts/{id}/comparison",
    tag = "training",
    params(("id" = i64, Path, description = "The attempt's catalog id")),
    responses(
        (status = 200, description = "The attempt beside its scenario's reference run (the scripted operator's, same machine, seed and free-motion model), on one 50 Hz grid: `{attempt, trainee, scenario, comparison: {duration_s, attempt_s, reference_s, path: {attempt, reference, attempt_line, reference_line} ([r, z] m), plots: [{title, unit, signal, t_s, attempt, reference, desired, limit}]}, metrics: [{name, kind, min, max, attempt: {value, passed}, reference: {value, passed}}]}`", body = Object),
        (status = 404, description = "not_found: no such attempt", body = ErrorBody),
        (status = 409, description = "no_input_log: the attempt kept none (a joystick gateway drove it, or the loop dropped ticks)", body = ErrorBody),
        (status = 422, description = "rescore: its setup or log could not be replayed, or the reference run failed", body = ErrorBody),
        (status = 500, description = "catalog: the catalog could not be read", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn compare_attempt(
    State(state): State<Arc<AppState>>,
    Path(id): Path<i64>,
    _: Allowed<ToAudit>,
) -> ApiResult {
    let (record, setup, log) = kept_inputs(&state, id)?;
    let (comparison, reference) =
        tokio::task::spawn_blocking(move || crate::attempt::compared(&setup, &log))
            .await?
            .map_err(|e| {
                ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "rescore", e.to_string())
            })?;
    // Each metric of the scenario, in its order: the attempt's as kept (none where it is
    // not scored live) beside the reference run's.
    let metrics: Vec<serde_json::Value> = reference
        .iter()
        .map(|m| {
            let (kept, run) = (&record.metrics[&m.name], m.to_json());
            json!({
                "name": m.name,
                "kind": run["kind"],
                "min": run["min"],
                "max": run["max"],
                "attempt": (!kept.is_null()).then(|| json!({"value": kept["value"], "passed": kept["passed"]})),
                "reference": {"value": run["value"], "passed": run["passed"]},
            })
        })
        .collect();
    Ok(ok_json(json!({
        "attempt": id,
        "trainee": record.trainee,
        "scenario": record.scenario,
        "score": record.score(),
        "passed": record.passed,
        "comparison": comparison,
        "metrics": metrics,
    })))
}

#[utoipa::path(
    get,
    path = "/api/trainees/{name}",
    tag = "training",
    params(("name" = String, Path, description = "The trainee")),
    responses(
        (status = 200, description = "The trainee's record: every attempt (scenario, when, how long, score, metrics, incidents, recording), oldest first; per scenario the attempts, the passes, the best and the latest attempt and the trend", body = Object),
        (status = 404, description = "not_found: no such trainee", body = ErrorBody),
        (status = 500, description = "catalog: the catalog could not be read", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn trainee(
    State(state): State<Arc<AppState>>,
    Path(name): Path<String>,
    _: Allowed<ToAudit>,
) -> ApiResult {
    let catalog = |e| ApiError::internal("catalog", e);
    if !state.catalog.trainee_known(&name).map_err(catalog)? {
        return Err(ApiError::not_found(format!("no trainee {name:?}")));
    }
    let attempts = state.catalog.attempts_of(&name).map_err(catalog)?;
    let scenarios: serde_json::Map<String, serde_json::Value> =
        crate::record::by_scenario(&attempts)
            .into_iter()
            .map(|r| (r.scenario.clone(), json!(r)))
            .collect();
    let attempts: Vec<serde_json::Value> = attempts
        .iter()
        .map(|a| {
            json!({
                "id": a.id,
                "scenario": a.scenario,
                "session": a.session,
                "started_ms": a.started_ms,
                "ended_ms": a.ended_ms,
                "elapsed_s": a.elapsed_s,
                "completed": a.completed,
                "passed": a.passed,
                "score": a.score(),
                "metrics": a.metrics,
                "incidents": a.incidents,
                "recording": a.recording,
                "replayable": a.input_bytes > 0,
            })
        })
        .collect();
    let curriculum = crate::curriculum::standing(&state.catalog, &name)
        .map_err(catalog)?
        .map(|(name, _, progress)| json!({"name": name, "progress": progress}));
    Ok(ok_json(json!({
        "trainee": name,
        "attempts": attempts,
        "scenarios": scenarios,
        "curriculum": curriculum,
    })))
}

#[utoipa::path(
    put,
    path = "/api/curricula/{name}",
    tag = "training",
    params(("name" = String, Path, description = "The curriculum's name")),
    request_body = crate::curriculum::Curriculum,
    responses(
        (status = 200, description = "Kept (replacing one of that name)", body = Object),
        (status = 400, description = "invalid_input: a step at fault, named", body = ErrorBody),
        (status = 500, description = "catalog: it could not be kept", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn put_curriculum(
    State(state): State<Arc<AppState>>,
    Path(name): Path<String>,
    Allowed(who, _): Allowed<ToManage>,
    JsonBody(curriculum): JsonBody<crate::curriculum::Curriculum>,
) -> ApiResult {
    let plain = |c: char| c.is_ascii_alphanumeric() || c == '-' || c == '_';
    if name.is_empty() || name.len() > 64 || !name.chars().all(plain) {
        return Err(ApiError::invalid("name: 1 to 64 letters, digits, - or _"));
    }
    curriculum.check().map_err(ApiError::invalid)?;
    let steps = serde_json::to_value(&curriculum.steps).unwrap_or_default();
    state
        .catalog
        .put_curriculum(&name, &curriculum.title, &steps)
        .map_err(|e| ApiError::internal("catalog", e))?;
    state.log(None, &who, "PUT /api/curricula", &name, "ok");
    Ok(ok_json(
        json!({"name": name, "title": curriculum.title, "steps": curriculum.steps}),
    ))
}

#[utoipa::path(
    get,
    path = "/api/curricula",
    tag = "training",
    responses(
        (status = 200, description = "Every curriculum: name, title, steps", body = Object),
        (status = 500, description = "catalog: the catalog could not be read", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn curricula(
    State(state): State<Arc<AppState>>,
    _: Allowed<ToAudit>,
) -> ApiResult {
    let all = state
        .catalog
        .curricula()
        .map_err(|e| ApiError::internal("catalog", e))?;
    let list: Vec<serde_json::Value> = all
        .into_iter()
        .map(|(name, title, steps)| json!({"name": name, "title": title, "steps": steps}))
        .collect();
    Ok(ok_json(json!({"curricula": list})))
}

/// `PUT /api/trainees/{name}/curriculum` body.
#[derive(Default, serde::Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct AssignBody {
    /// The curriculum's name.
    curriculum: String,
}

#[utoipa::path(
    put,
    path = "/api/trainees/{name}/curriculum",
    tag = "training",
    params(("name" = String, Path, description = "The trainee (created on first use)")),
    request_body = AssignBody,
    responses(
        (status = 200, description = "Assigned: where the trainee stands in it", body = Object),
        (status = 404, description = "not_found: no such curriculum", body = ErrorBody),
        (status = 500, description = "catalog: it could not be kept", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn assign_curriculum(
    State(state): State<Arc<AppState>>,
    Path(name): Path<String>,
    Allowed(who, _): Allowed<ToManage>,
    JsonBody(body): JsonBody<AssignBody>,
) -> ApiResult {
    let catalog = |e| ApiError::internal("catalog", e);
    if !state
        .catalog
        .assign(&name, &body.curriculum)
        .map_err(catalog)?
    {
        return Err(ApiError::not_found(format!(
            "no curriculum {:?}",
            body.curriculum
        )));
    }
    let detail = format!("{name}: {}", body.curriculum);
    state.log(None, &who, "PUT /api/trainees/curriculum", &detail, "ok");
    let progress = crate::curriculum::standing(&state.catalog, &name)
        .map_err(catalog)?
        .map(|(_, _, p)| p);
    Ok(ok_json(
        json!({"trainee": name, "curriculum": body.curriculum, "progress": progress}),
    ))
}

#[utoipa::path(
    get,
    path = "/api/class",
    tag = "training",
    responses(
        (status = 200, description = "Every trainee: their curriculum, where they are in it, whether they are stuck, their attempts and latest", body = Object),
        (status = 500, description = "catalog: the catalog could not be read", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn class(State(state): State<Arc<AppState>>, _: Allowed<ToAudit>) -> ApiResult {
    let catalog = |e| ApiError::internal("catalog", e);
    let mut trainees = Vec::new();
    for name in state.catalog.trainees().map_err(catalog)? {
        let attempts = state.catalog.attempts_of(&name).map_err(catalog)?;
        let standing = crate::curriculum::standing(&state.catalog, &name).map_err(catalog)?;
        let latest = attempts.last().map(|a| {
            json!({"attempt": a.id, "scenario": a.scenario, "score": a.score(), "passed": a.passed, "started_ms": a.started_ms})
        });
        let progress = standing.as_ref().map(|(_, _, p)| p);
        trainees.push(json!({
            "trainee": name,
            "attempts": attempts.len(),
            "latest": latest,
            "curriculum": standing.as_ref().map(|(n, _, _)| n),
            "next": progress.map(|p| p["next"].clone()),
            "done": progress.map(|p| p["done"].clone()),
            "stuck": progress.is_some_and(|p| p["stuck"] == true),
        }));
    }
    Ok(ok_json(
        json!({"trainees": trainees, "stuck_after": crate::curriculum::STUCK_AFTER}),
    ))
}

/// `POST /api/sessions/{id}/attempt` body: what an instructor does to the live attempt.
#[derive(Default, serde::Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct InstructBody {
    /// `pause` (the machine halts and holds, the attempt's clock stops), `resume` (the
    /// clock goes on once the operator enables), `end` (scored now, not completed),
    /// `restart` (the scenario from its start: an attempt under way ended, a new one
    /// waiting) or `note`.
    action: String,
    /// The note's text (`note` only).
    #[serde(default)]
    text: Option<String>,
}

/// The longest note kept, in characters.
const MAX_NOTE_CHARS: usize = 2000;

fn note_text(text: Option<String>) -> Result<String, ApiError> {
    let text = text.unwrap_or_default();
    let text = text.trim();
    if text.is_empty() || text.chars().count() > MAX_NOTE_CHARS {
        return Err(ApiError::invalid(format!(
            "text: a note of 1 to {MAX_NOTE_CHARS} characters"
        )));
    }
    Ok(text.to_owned())
}

#[utoipa::path(
    post,
    path = "/api/sessions/{id}/attempt",
    tag = "training",
    params(("id" = String, Path, description = "A scenario session, e.g. s2")),
    request_body = InstructBody,
    responses(
        (status = 200, description = "Given to the attempt (it takes it before its next tick)", body = Object),
        (status = 400, description = "invalid_input: an unknown action, or a note without text", body = ErrorBody),
        (status = 404, description = "not_found: no such session", body = ErrorBody),
        (status = 409, description = "no_attempt: the session is no attempt at a scenario, or has stopped", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn instruct_attempt(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
    Allowed(who, _): Allowed<ToManage>,
    JsonBody(body): JsonBody<InstructBody>,
) -> ApiResult {
    use crate::attempt::{AttemptControl, Instruction};
    let session = state
        .session(&id)
        .ok_or_else(|| ApiError::not_found(format!("no session {id:?}")))?;
    let instruction = match body.action.as_str() {
        "pause" => Instruction::Control(AttemptControl::Pause),
        "resume" => Instruction::Control(AttemptControl::Resume),
        "end" => Instruction::Control(AttemptControl::End),
        "restart" => Instruction::Control(AttemptControl::Restart),
        "note" => Instruction::Note(note_text(body.text)?),
        other => {
            return Err(ApiError::invalid(format!(
                "action: {other:?} is not pause, resume, end, restart or note"
            )));
        }
    };
    session
        .instruct(instruction, &who.name)
        .map_err(|why| ApiError::new(StatusCode::CONFLICT, "no_attempt", why))?;
    state.log(Some(&id), &who, "attempt", &body.action, "ok");
    Ok(ok_json(json!({"ok": true, "action": body.action})))
}

/// `POST /api/attempts/{id}/notes` body.
#[derive(Default, serde::Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct NoteBody {
    /// The note.
    text: String,
}

#[utoipa::path(
    post,
    path = "/api/attempts/{id}/notes",
    tag = "training",
    params(("id" = i64, Path, description = "The attempt's catalog id")),
    request_body = NoteBody,
    responses(
        (status = 200, description = "The note, kept with the attempt", body = Object),
        (status = 400, description = "invalid_input: an empty or too long note", body = ErrorBody),
        (status = 404, description = "not_found: no such attempt", body = ErrorBody),
        (status = 500, description = "catalog: the note could not be kept", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn note_attempt(
    State(state): State<Arc<AppState>>,
    Path(id): Path<i64>,
    Allowed(who, _): Allowed<ToManage>,
    JsonBody(body): JsonBody<NoteBody>,
) -> ApiResult {
    let note = crate::attempt::Note {
        t_s: None,
        at_ms: crate::catalog::now_ms(),
        by: who.name.clone(),
        text: note_text(Some(body.text))?,
    };
    let kept = state
        .catalog
        .add_attempt_note(id, &json!(note))
        .map_err(|e| ApiError::internal("catalog", e))?;
    if !kept {
        return Err(ApiError::not_found(format!("no attempt {id}")));
    }
    state.log(None, &who, "attempt note", &format!("attempt {id}"), "ok");
    Ok(ok_json(json!({"ok": true, "note": note})))
}

#[utoipa::path(
    get,
    path = "/api/trainees/{name}/report",
    tag = "training",
    params(("name" = String, Path, description = "The trainee")),
    responses(
        (status = 200, description = "The trainee's report: a PDF, a page per section (the attempt history, then each scenario's latest attempt and its key plots)", content_type = "application/pdf"),
        (status = 404, description = "not_found: no such trainee", body = ErrorBody),
        (status = 500, description = "report: the catalog could not be read, or the report drawn", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn trainee_report(
    State(state): State<Arc<AppState>>,
    Path(name): Path<String>,
    _: Allowed<ToAudit>,
) -> ApiResult {
    use axum::http::{HeaderValue, header};
    use axum::response::IntoResponse;
    let catalog = Arc::clone(&state.catalog);
    let who = name.clone();
    let pdf = tokio::task::spawn_blocking(move || crate::report::trainee_report(&catalog, &who))
        .await?
        .map_err(|e| match e {
            crate::report::ReportError::NoTrainee(_) => ApiError::not_found(e),
            other => ApiError::internal("report", other),
        })?;
    let mut response = pdf.into_response();
    let h = response.headers_mut();
    h.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/pdf"),
    );
    let file: String = name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    if let Ok(v) = HeaderValue::from_str(&format!("attachment; filename=\"report-{file}.pdf\"")) {
        h.insert(header::CONTENT_DISPOSITION, v);
    }
    Ok(response)
}
