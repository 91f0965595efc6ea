//! `GET /api/library` (the built-in machines and scenarios) and
//! `GET /api/machines/{id}/model.glb?scenario=` (the twin).

use super::{Allowed, ApiError, ApiResult, ToWatch, ok_json, typed};
use crate::AppState;
use axum::Router;
use axum::extract::{Path, Query};
use axum::routing::get;
use serde_json::{Value, json};
use std::collections::HashMap;
use std::sync::Arc;

pub(super) fn routes() -> Router<Arc<AppState>> {
    Router::new()
        .route("/api/library", get(library))
        .route("/api/machines/{id}/model.glb", get(machine_model))
}

/// What sessions can be started with: the built-in machines and scenarios.
async fn library(_: Allowed<ToWatch>) -> ApiResult {
    let machines: Vec<&str> = hydrotwin_sim::machines::BUILTIN
        .iter()
        .map(|(id, _, _)| *id)
        .collect();
    let scenarios: Vec<Value> = hydrotwin_sim::scenario::BUILTIN
        .iter()
        .filter_map(|(name, text)| hydrotwin_sim::scenario::parse(name, text).ok())
        .map(|s| json!({"name": s.file.name, "title": s.file.title, "machine": s.file.machine, "control_mode": s.file.mode, "reflection": s.file.reflection}))
        .collect();
    Ok(ok_json(
        json!({"machines": machines, "scenarios": scenarios}),
    ))
}

/// The machine's twin as binary glTF (joint nodes named after the joints), with the world
/// of `?scenario=NAME` (default: flat soil) as meshes in the scene frame.
async fn machine_model(
    Path(id): Path<String>,
    Query(query): Query<HashMap<String, String>>,
    _: Allowed<ToWatch>,
) -> ApiResult {
    if !hydrotwin_sim::machines::BUILTIN
        .iter()
        .any(|(n, _, _)| *n == id)
    {
        return Err(ApiError::not_found(format!("no machine {id:?}")));
    }
    let machine =
        hydrotwin_sim::machines::load(&id).map_err(|e| ApiError::internal("machine", e))?;
    // The world around it: a scenario's (`?scenario=`), else the default flat soil.
    let world = match query.get("scenario") {
        Some(name) => hydrotwin_sim::scenario::load(name)
            .map_err(ApiError::not_found)?
            .world(&machine),
        None => crate::launch::soil(&machine),
    };
    let environment =
        hydrotwin_render::scene::environment(&world, machine.undercarriage.base_height_m, 25.0);
    let model = hydrotwin_render::scene::Model::build(&machine);
    let bytes = hydrotwin_render::scene::gltf::glb(&model, &machine, &environment);
    Ok(typed(bytes, "model/gltf-binary"))
}
