//! `GET /api/library` (the built-in machines and scenarios),
//! `GET /api/machines/{id}/model.glb?scenario=` (the twin), and
//! `GET /api/machines/{id}/robot.urdf` with its meshes at `GET /api/machines/{id}/meshes/{file}`
//! (the URDF names them relative to itself).

use super::openapi::{ErrorBody, Refused};
use super::{Allowed, ApiError, ApiResult, Authority, ToWatch, ok_json, typed};
use axum::Router;
use axum::extract::{Path, Query};
use axum::routing::get;
use serde_json::{Value, json};
use std::collections::HashMap;
use std::sync::Arc;

pub(crate) fn routes<S: Authority>() -> Router<Arc<S>> {
    Router::new()
        .route("/api/library", get(library))
        .route("/api/machines/{id}/model.glb", get(machine_model))
        .route("/api/machines/{id}/robot.urdf", get(robot_description))
        .route("/api/machines/{id}/meshes/{file}", get(robot_mesh))
}

/// What sessions can be started with: the built-in machines and scenarios.
#[utoipa::path(
    get,
    path = "/api/library",
    tag = "machines",
    responses(
        (status = 200, description = "The built-in machines and scenarios", body = Object),
        Refused,
    ),
)]
pub(crate) async fn library(_: Allowed<ToWatch>) -> ApiResult {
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
#[utoipa::path(
    get,
    path = "/api/machines/{id}/model.glb",
    tag = "machines",
    params(
        ("id" = String, Path, description = "A built-in machine: excavator-cat215, feller-buncher-cat325"),
        ("scenario" = Option<String>, Query, description = "Its world as meshes (flat soil by default)"),
    ),
    responses(
        (status = 200, description = "The twin as binary glTF", content_type = "model/gltf-binary"),
        (status = 404, description = "not_found: no such machine or scenario", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn machine_model(
    Path(id): Path<String>,
    Query(query): Query<HashMap<String, String>>,
    _: Allowed<ToWatch>,
) -> ApiResult {
    let machine = builtin(&id)?;
    // The world around it: a scenario's (`?scenario=`), else the default flat soil.
    let world = crate::launch::world_of(&machine, query.get("scenario").map(String::as_str))
        .map_err(ApiError::not_found)?;
    let environment =
        hydrotwin_scene::environment(&world, machine.undercarriage.base_height_m, 25.0);
    let model = hydrotwin_scene::Model::build(&machine);
    let bytes = hydrotwin_scene::gltf::glb(&model, &machine, &environment);
    Ok(typed(bytes, "model/gltf-binary"))
}

/// The built-in machine `id` (a client names no file on the server).
pub(crate) fn builtin(id: &str) -> Result<control_core::machine::Machine, ApiError> {
    if !hydrotwin_sim::machines::BUILTIN
        .iter()
        .any(|(n, _, _)| *n == id)
    {
        return Err(ApiError::not_found(format!("no machine {id:?}")));
    }
    hydrotwin_sim::machines::load(id).map_err(|e| ApiError::internal("machine", e))
}

/// The machine's URDF (`hydrotwin_scene::urdf`), its meshes named `meshes/<link>.glb`.
fn described(id: &str) -> Result<hydrotwin_scene::urdf::Urdf, ApiError> {
    let machine = builtin(id)?;
    let model = hydrotwin_scene::Model::build(&machine);
    Ok(hydrotwin_scene::urdf::urdf(&machine, &model, "meshes/"))
}

/// The machine's robot description, URDF.
#[utoipa::path(
    get,
    path = "/api/machines/{id}/robot.urdf",
    tag = "machines",
    params(
        ("id" = String, Path, description = "A built-in machine: excavator-cat215, feller-buncher-cat325"),
    ),
    responses(
        (status = 200, description = "The machine's URDF", content_type = "application/xml"),
        (status = 404, description = "not_found: no such machine", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn robot_description(Path(id): Path<String>, _: Allowed<ToWatch>) -> ApiResult {
    Ok(typed(described(&id)?.xml.into_bytes(), "application/xml"))
}

/// One of the meshes its URDF names (by name only: anything else is not found).
#[utoipa::path(
    get,
    path = "/api/machines/{id}/meshes/{file}",
    tag = "machines",
    params(
        ("id" = String, Path, description = "A built-in machine: excavator-cat215, feller-buncher-cat325"),
        ("file" = String, Path, description = "<link>.glb"),
    ),
    responses(
        (status = 200, description = "A mesh its URDF names", content_type = "model/gltf-binary"),
        (status = 404, description = "not_found: no such machine or mesh", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn robot_mesh(
    Path((id, file)): Path<(String, String)>,
    _: Allowed<ToWatch>,
) -> ApiResult {
    let described = described(&id)?;
    let (_, glb) = described
        .meshes
        .into_iter()
        .find(|(name, _)| *name == file)
        .ok_or_else(|| ApiError::not_found(format!("{id} has no mesh {file:?}")))?;
    Ok(typed(glb, "model/gltf-binary"))
}
