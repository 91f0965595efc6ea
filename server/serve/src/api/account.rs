//! `GET /api/me` (who the request is), `POST /api/sign-in` (`{"token"}`: the
//! `hydrotwin_token` cookie, HttpOnly, SameSite=Strict) and `POST /api/sign-out`.

use super::openapi::{ErrorBody, Refused};
use super::{ApiError, ApiResult, Authority, Caller, JsonBody, ok_json};
use crate::auth::{Action, Principal, Role, check_origin};
use axum::Router;
use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, header};
use axum::response::Response;
use axum::routing::{get, post};
use serde_json::json;
use std::sync::Arc;

pub(crate) fn routes<S: Authority>() -> Router<Arc<S>> {
    Router::new()
        .route("/api/me", get(me::<S>))
        .route("/api/sign-in", post(sign_in::<S>))
        .route("/api/sign-out", post(sign_out))
}

/// Who the request's token (or cookie) is: `{"role", "name", "kind"}` (`kind`: `server`, or
/// `hub` with its `site`; 401 where watching needs a token and none was given).
#[utoipa::path(
    get,
    path = "/api/me",
    tag = "account",
    responses(
        (status = 200, description = "Who the token is: role, name and what the console talks to", body = Object),
        Refused,
    ),
)]
pub(crate) async fn me<S: Authority>(State(state): State<Arc<S>>, caller: Caller) -> ApiResult {
    let p = caller.may(Action::Watch)?;
    let mut answer = state.console();
    if let Some(o) = answer.as_object_mut() {
        o.insert("role".into(), json!(p.role));
        o.insert("name".into(), json!(p.name));
    }
    Ok(ok_json(answer))
}

/// `POST /api/sign-in` body.
#[derive(Default, serde::Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct SignIn {
    /// The token.
    #[serde(default)]
    token: String,
}

/// Checks a token and sets it as the `hydrotwin_token` cookie (HttpOnly, SameSite=Strict);
/// answers as `GET /api/me` does.
#[utoipa::path(
    post,
    path = "/api/sign-in",
    tag = "account",
    request_body = SignIn,
    responses(
        (status = 200, description = "Signed in: the hydrotwin_token cookie is set", body = Object),
        (status = 400, description = "invalid_input: no token, or one that cannot be a cookie", body = ErrorBody),
        Refused,
    ),
)]
pub(crate) async fn sign_in<S: Authority>(
    State(state): State<Arc<S>>,
    headers: HeaderMap,
    JsonBody(sign): JsonBody<SignIn>,
) -> ApiResult {
    check_origin(&headers, state.allowed_origins())?;
    let principal = state
        .tokens()
        .principal(Some(sign.token.as_str()), false)
        .map_err(|r| {
            let anonymous = Principal {
                role: Role::Anonymous,
                name: "anonymous".into(),
            };
            state.log(
                None,
                &anonymous,
                "POST /api/sign-in",
                "",
                &format!("refused: {r}"),
            );
            ApiError::from(r)
        })?;
    state.log(None, &principal, "POST /api/sign-in", "", "ok: signed in");
    let cookie = HeaderValue::from_str(&format!(
        "hydrotwin_token={}; HttpOnly; SameSite=Strict; Path=/",
        sign.token
    ))
    .map_err(|_| ApiError::invalid("the token cannot be a cookie"))?;
    let mut answer = state.console();
    if let Some(o) = answer.as_object_mut() {
        o.insert("role".into(), json!(principal.role));
        o.insert("name".into(), json!(principal.name));
    }
    let mut response = ok_json(answer);
    response.headers_mut().insert(header::SET_COOKIE, cookie);
    Ok(response)
}

#[utoipa::path(
    post,
    path = "/api/sign-out",
    tag = "account",
    responses(
        (status = 204, description = "Signed out: the cookie is cleared"),
    ),
)]
pub(crate) async fn sign_out() -> Response {
    let mut response = ok_json(json!({"signed_out": true}));
    response.headers_mut().insert(
        header::SET_COOKIE,
        HeaderValue::from_static("hydrotwin_token=; HttpOnly; SameSite=Strict; Path=/; Max-Age=0"),
    );
    response
}
