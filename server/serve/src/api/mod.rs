//! The REST side, by resource: `sessions` (and their snapshots and the `/ws` upgrade),
//! `recordings`, `training` (scenario runs and trainees' scores), `machines` (the twin's
//! model and the library), `account` (sign-in, who one is), `events`, `alarms` and `health`
//! (`/healthz`, `/readyz`, `/metrics`).
//!
//! A handler names who may call it with its guard, [`Allowed`]`<ToWatch | ToManage |
//! ToAudit>` (any caller: [`Caller`]), takes a JSON body as [`JsonBody`] and answers
//! `Result<_, ApiError>`: one error type, mapped to its response once
//! (`{"error": {"kind", "message"}}`).

pub(crate) mod account;
pub(crate) mod alarms;
mod events;
pub(crate) mod health;
pub(crate) mod machines;
pub mod openapi;
mod recordings;
mod sessions;
mod training;

use super::AppState;
use super::auth::{Action, AuthRefusal, Principal, Role, Tokens, allows};
use axum::Router;
use axum::extract::{FromRequest, FromRequestParts, Query, Request};
use axum::http::StatusCode;
use axum::http::request::Parts;
use axum::response::{IntoResponse, Response};
use std::collections::HashMap;
use std::sync::Arc;

/// Every REST route and `/ws`.
pub fn router() -> Router<Arc<AppState>> {
    Router::new()
        .merge(sessions::routes())
        .merge(recordings::routes())
        .merge(training::routes())
        .merge(machines::routes())
        .merge(account::routes())
        .merge(events::routes())
        .merge(alarms::routes())
        .merge(health::routes())
        .merge(openapi::routes())
}

/// What the REST guards and the account routes need of whoever serves them (a server's
/// [`AppState`], the site hub's state): who a request is, the tokens, the origins allowed,
/// where what callers did is logged, and what the console is talking to.
pub trait Authority: Send + Sync + 'static {
    /// Who a request is, or why it is refused (origin, token).
    fn principal(
        &self,
        headers: &axum::http::HeaderMap,
        query_token: Option<&str>,
    ) -> Result<Principal, AuthRefusal>;
    /// The tokens and their roles.
    fn tokens(&self) -> &Tokens;
    /// Browser origins allowed besides the server's own.
    fn allowed_origins(&self) -> &[String];
    /// Keeps what `who` did and how it went in the event log.
    fn log(
        &self,
        session: Option<&str>,
        who: &Principal,
        action: &str,
        detail: &str,
        outcome: &str,
    );
    /// What `GET /api/me` adds for the console: `{"kind": "server"}` or `{"kind": "hub",
    /// "site"}`.
    fn console(&self) -> serde_json::Value;
    /// Every alarm raised now, `(session, alarm)` (a session as the console names it).
    fn raised(&self) -> Vec<(String, crate::alarms::Alarm)>;
    /// The active alarms, kept here.
    fn alarms(&self) -> &crate::alarms::Alarms;
    /// Requests refused, by error kind (counted for `/metrics`).
    fn refusals(&self) -> &Arc<crate::metrics::Refusals>;
}

impl Authority for AppState {
    fn principal(
        &self,
        headers: &axum::http::HeaderMap,
        query_token: Option<&str>,
    ) -> Result<Principal, AuthRefusal> {
        AppState::principal(self, headers, query_token)
    }

    fn tokens(&self) -> &Tokens {
        &self.tokens
    }

    fn allowed_origins(&self) -> &[String] {
        &self.config.allowed_origins
    }

    fn log(
        &self,
        session: Option<&str>,
        who: &Principal,
        action: &str,
        detail: &str,
        outcome: &str,
    ) {
        AppState::log(self, session, who, action, detail, outcome);
    }

    fn console(&self) -> serde_json::Value {
        serde_json::json!({"kind": "server"})
    }

    fn raised(&self) -> Vec<(String, crate::alarms::Alarm)> {
        let now_ns = crate::catalog::now_ms().max(0) as u64 * 1_000_000;
        let sessions = self.sessions.read().map(|s| s.clone()).unwrap_or_default();
        sessions
            .iter()
            .flat_map(|s| {
                crate::alarms::raised(&s.describe(), now_ns)
                    .into_iter()
                    .map(|a| (s.id().to_owned(), a))
            })
            .collect()
    }

    fn alarms(&self) -> &crate::alarms::Alarms {
        &self.alarms
    }

    fn refusals(&self) -> &Arc<crate::metrics::Refusals> {
        &self.refusals
    }
}

/// Why a request failed: its status, a machine-readable kind and a sentence.
#[derive(Debug)]
pub struct ApiError {
    status: StatusCode,
    kind: &'static str,
    message: String,
}

impl ApiError {
    /// An error of `status` and `kind`.
    pub fn new(status: StatusCode, kind: &'static str, message: impl std::fmt::Display) -> Self {
        Self {
            status,
            kind,
            message: message.to_string(),
        }
    }

    /// The sentence.
    pub fn message(&self) -> &str {
        &self.message
    }

    /// 400 `invalid_input`.
    pub fn invalid(message: impl std::fmt::Display) -> Self {
        Self::new(StatusCode::BAD_REQUEST, "invalid_input", message)
    }

    /// 404 `not_found`.
    pub fn not_found(message: impl std::fmt::Display) -> Self {
        Self::new(StatusCode::NOT_FOUND, "not_found", message)
    }

    /// 500 of `kind` (the catalog, a task that died).
    pub fn internal(kind: &'static str, message: impl std::fmt::Display) -> Self {
        Self::new(StatusCode::INTERNAL_SERVER_ERROR, kind, message)
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        super::error(self.status, self.kind, self.message)
    }
}

impl From<AuthRefusal> for ApiError {
    /// 403 for a foreign origin or host, 401 otherwise.
    fn from(r: AuthRefusal) -> Self {
        let status = match r {
            AuthRefusal::Origin(_) | AuthRefusal::Host(_) => StatusCode::FORBIDDEN,
            _ => StatusCode::UNAUTHORIZED,
        };
        Self::new(status, "unauthorized", r)
    }
}

impl From<tokio::task::JoinError> for ApiError {
    fn from(e: tokio::task::JoinError) -> Self {
        Self::internal("internal", e)
    }
}

/// What a handler answers.
pub type ApiResult<T = Response> = Result<T, ApiError>;

/// Who is calling: the principal of the request's token (bearer, `?token=`, cookie), its
/// origin checked; anonymous without one where the server allows watching.
pub struct Caller(pub Principal);

impl Caller {
    /// The caller, if its role may do `action`: else 401 (anonymous) or 403 naming the role.
    pub fn may(&self, action: Action) -> ApiResult<&Principal> {
        let principal = &self.0;
        if allows(principal.role, action) {
            Ok(principal)
        } else if principal.role == Role::Anonymous {
            Err(AuthRefusal::TokenRequired.into())
        } else {
            Err(ApiError::new(
                StatusCode::FORBIDDEN,
                "forbidden",
                format!(
                    "{:?} {} may not do this ({action:?} needs another role)",
                    principal.role, principal.name
                ),
            ))
        }
    }
}

impl<S: Authority> FromRequestParts<Arc<S>> for Caller {
    type Rejection = ApiError;

    async fn from_request_parts(
        parts: &mut Parts,
        state: &Arc<S>,
    ) -> Result<Self, Self::Rejection> {
        let query = query_of(parts);
        Ok(Self(state.principal(
            &parts.headers,
            query.get("token").map(String::as_str),
        )?))
    }
}

/// An action a route needs of its caller ([`Allowed`]).
pub trait Permission {
    /// The action.
    const ACTION: Action;
}

/// Watching (anyone the server lets watch).
pub struct ToWatch;
/// Managing sessions, scenarios and faults (trainers).
pub struct ToManage;
/// Reading the event log and scores (anyone with a token).
pub struct ToAudit;
/// Acknowledging an alarm (supervisors and trainers).
pub struct ToAcknowledge;
/// Stopping a machine (e-stop or disable: anyone with a token).
pub struct ToStop;

impl Permission for ToWatch {
    const ACTION: Action = Action::Watch;
}
impl Permission for ToManage {
    const ACTION: Action = Action::Manage;
}
impl Permission for ToAudit {
    const ACTION: Action = Action::Audit;
}
impl Permission for ToAcknowledge {
    const ACTION: Action = Action::Acknowledge;
}
impl Permission for ToStop {
    const ACTION: Action = Action::EStop;
}

/// A caller allowed `P`: the route's guard, refused (401, 403) before its body is read.
pub struct Allowed<P>(pub Principal, pub std::marker::PhantomData<P>);

impl<P: Permission, S: Authority> FromRequestParts<Arc<S>> for Allowed<P> {
    type Rejection = ApiError;

    async fn from_request_parts(
        parts: &mut Parts,
        state: &Arc<S>,
    ) -> Result<Self, Self::Rejection> {
        let caller = Caller::from_request_parts(parts, state).await?;
        caller.may(P::ACTION)?;
        Ok(Self(caller.0, std::marker::PhantomData))
    }
}

/// The request's query parameters (none where it has no readable query).
pub fn query_of(parts: &Parts) -> HashMap<String, String> {
    Query::<HashMap<String, String>>::try_from_uri(&parts.uri)
        .map(|q| q.0)
        .unwrap_or_default()
}

/// A JSON body of `T`; an empty body is `T::default()`. A bad one is refused naming the field
/// at fault.
pub struct JsonBody<T>(pub T);

impl<T, S> FromRequest<S> for JsonBody<T>
where
    T: serde::de::DeserializeOwned + Default,
    S: Send + Sync,
{
    type Rejection = ApiError;

    async fn from_request(request: Request, state: &S) -> Result<Self, Self::Rejection> {
        let bytes = axum::body::Bytes::from_request(request, state)
            .await
            .map_err(|e| ApiError::invalid(format!("the body: {e}")))?;
        if bytes.iter().all(u8::is_ascii_whitespace) {
            return Ok(Self(T::default()));
        }
        let mut json = serde_json::Deserializer::from_slice(&bytes);
        serde_path_to_error::deserialize(&mut json)
            .map(Self)
            .map_err(|e| {
                let path = e.path().to_string();
                let at = if path == "." {
                    "the body".to_owned()
                } else {
                    path
                };
                ApiError::invalid(format!("{at}: {}", e.into_inner()))
            })
    }
}

/// `body` with a content type.
pub(crate) fn typed(body: Vec<u8>, content_type: &'static str) -> Response {
    let mut response = body.into_response();
    response.headers_mut().insert(
        axum::http::header::CONTENT_TYPE,
        axum::http::HeaderValue::from_static(content_type),
    );
    response
}

/// `value` as a JSON answer.
pub(crate) fn ok_json(value: serde_json::Value) -> Response {
    axum::Json(value).into_response()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_have_one_shape() {
        let r = ApiError::not_found("no session \"s9\"").into_response();
        assert_eq!(r.status(), StatusCode::NOT_FOUND);
        let r = ApiError::from(AuthRefusal::TokenRequired).into_response();
        assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
        let anonymous = Caller(Principal {
            role: Role::Anonymous,
            name: "anonymous".into(),
        });
        assert!(anonymous.may(Action::Watch).is_ok());
        assert_eq!(
            anonymous.may(Action::Manage).err().map(|e| e.status),
            Some(StatusCode::UNAUTHORIZED)
        );
        let supervisor = Caller(Principal {
            role: Role::Supervisor,
            name: "sam".into(),
        });
        let refused = supervisor.may(Action::Manage).err();
        assert_eq!(
            refused.as_ref().map(|e| e.status),
            Some(StatusCode::FORBIDDEN)
        );
        assert!(refused.is_some_and(|e| e.message.contains("Supervisor sam")));
    }
}
