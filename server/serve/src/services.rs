//! The services a session offers over `foxglove.websocket.v1` (`/session/estop`, …): each
//! one's id, name, request type and schema, and what a call's request asks for — one enum,
//! [`SessionService`], in one place.

use super::auth::Action;
use crate::stream::foxglove::Service;
use control_core::controller::{ControlMode, ReflectionMode};
use control_core::dynamics::FreeMotion;
use hydrotwin_session::live::SessionCommand;
use serde_json::{Value, json};

/// The services a session offers; their ids are their places in [`SessionService::ALL`],
/// from 1.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum SessionService {
    EStop,
    Reset,
    Enable,
    Disable,
    SetMode,
    SetReflection,
    LeaseAcquire,
    LeaseRelease,
    InjectFault,
    Replay,
    SetLoadModel,
    LeaseRevoke,
    Head,
}

impl SessionService {
    /// Every service, in id order.
    pub(super) const ALL: [Self; 13] = [
        Self::EStop,
        Self::Reset,
        Self::Enable,
        Self::Disable,
        Self::SetMode,
        Self::SetReflection,
        Self::LeaseAcquire,
        Self::LeaseRelease,
        Self::InjectFault,
        Self::Replay,
        Self::SetLoadModel,
        Self::LeaseRevoke,
        Self::Head,
    ];

    /// Its id on the wire.
    pub(super) fn id(self) -> u32 {
        Self::ALL
            .iter()
            .position(|s| *s == self)
            .map_or(0, |i| i as u32 + 1)
    }

    /// The service with id `id`.
    pub(super) fn from_id(id: u32) -> Option<Self> {
        Self::ALL.get((id as usize).wrapping_sub(1)).copied()
    }

    /// Its name and request type.
    pub(super) fn name_and_type(self) -> (&'static str, &'static str) {
        match self {
            Self::EStop => ("/session/estop", "hydrotwin/Trigger"),
            Self::Reset => ("/session/reset", "hydrotwin/Trigger"),
            Self::Enable => ("/session/enable", "hydrotwin/Trigger"),
            Self::Disable => ("/session/disable", "hydrotwin/Trigger"),
            Self::SetMode => ("/session/set_mode", "hydrotwin/SetMode"),
            Self::SetReflection => ("/session/set_reflection", "hydrotwin/SetReflection"),
            Self::LeaseAcquire => ("/session/lease_acquire", "hydrotwin/Trigger"),
            Self::LeaseRelease => ("/session/lease_release", "hydrotwin/Trigger"),
            Self::InjectFault => ("/session/inject_fault", "hydrotwin/InjectFault"),
            Self::Replay => ("/session/replay", "hydrotwin/ReplayControl"),
            Self::SetLoadModel => ("/session/set_load_model", "hydrotwin/SetLoadModel"),
            Self::LeaseRevoke => ("/session/lease_revoke", "hydrotwin/Trigger"),
            Self::Head => ("/session/head", "hydrotwin/HeadAction"),
        }
    }

    /// The JSON Schema of its request.
    pub(super) fn request_schema(self) -> Value {
        let named = |field: &str, values: Vec<&str>| json!({"type": "object", "properties": {field: {"enum": values}}, "required": [field]});
        match self {
            Self::SetMode => named(
                "mode",
                vec![ControlMode::Rate.name(), ControlMode::Position.name()],
            ),
            Self::SetReflection => named("reflection", ReflectionMode::names().collect()),
            Self::SetLoadModel => named(
                "load_model",
                FreeMotion::ALL.iter().map(|(n, _)| *n).collect(),
            ),
            Self::InjectFault => json!({"type": "object", "properties": {
                    "channel": {"type": "string", "description": "joint:<i> or pressure:<i>:head|rod"},
                    "kind": {"enum": ["stuck", "nan", "dropout", "spike"]},
                    "amplitude": {"type": "number", "description": "spike size, rad or Pa"},
                    "duration_s": {"type": "number", "exclusiveMinimum": 0, "maximum": 600}},
                "required": ["channel", "kind", "duration_s"]}),
            Self::Replay => json!({"type": "object", "properties": {
                    "action": {"enum": ["play", "pause", "seek", "speed"]},
                    "t_s": {"type": "number", "minimum": 0},
                    "speed": {"type": "number", "minimum": 0.01, "maximum": 100}},
                "required": ["action"]}),
            Self::Head => named("action", vec!["grab", "saw_on", "saw_off", "release"]),
            _ => json!({"type": "object"}),
        }
    }

    /// What a call with `request` asks for on a machine of `dof` joints, or why it cannot
    /// be made.
    pub(super) fn request(self, request: &[u8], dof: usize) -> Result<Request, String> {
        let body: Value = if request.is_empty() {
            json!({})
        } else {
            serde_json::from_slice(request).map_err(|e| format!("the request is not JSON: {e}"))?
        };
        let field = |name: &str| {
            body.get(name)
                .and_then(Value::as_str)
                .unwrap_or_default()
                .to_owned()
        };
        /// `body[name]` as a `T`, or why not (naming the field and the values allowed).
        fn typed<T: serde::de::DeserializeOwned>(body: &Value, name: &str) -> Result<T, String> {
            T::deserialize(body.get(name).unwrap_or(&Value::Null))
                .map_err(|e| format!("{name}: {e}"))
        }
        let drive = |c| Request::Command(c, Action::Drive);
        Ok(match self {
            Self::EStop => Request::Command(SessionCommand::EStop, Action::EStop),
            Self::Reset => drive(SessionCommand::Reset),
            Self::Enable => drive(SessionCommand::Enable),
            Self::Disable => drive(SessionCommand::Disable),
            Self::SetMode => drive(SessionCommand::SetMode(typed(&body, "mode")?)),
            Self::SetReflection => {
                drive(SessionCommand::SetReflection(typed(&body, "reflection")?))
            }
            Self::LeaseAcquire => Request::Acquire,
            Self::LeaseRelease => Request::Release,
            Self::InjectFault => {
                let (channel, kind) = hydrotwin_sim::scenario::parse_fault(
                    &field("channel"),
                    typed(&body, "kind")?,
                    body.get("amplitude").and_then(Value::as_f64),
                    dof,
                )?;
                let duration_s = body
                    .get("duration_s")
                    .and_then(Value::as_f64)
                    .filter(|d| d.is_finite() && *d > 0.0 && *d <= 600.0)
                    .ok_or("duration_s: expected a number of seconds, above 0 and at most 600")?;
                Request::Command(
                    SessionCommand::InjectFault {
                        channel,
                        kind,
                        duration_s,
                    },
                    Action::Manage,
                )
            }
            Self::Replay => {
                use super::session::ReplayControl;
                let number = |name: &str| body.get(name).and_then(Value::as_f64);
                Request::Replay(match field("action").as_str() {
                    "play" => ReplayControl::Play,
                    "pause" => ReplayControl::Pause,
                    "seek" => ReplayControl::Seek {
                        t_s: number("t_s")
                            .filter(|t| t.is_finite() && *t >= 0.0)
                            .ok_or("t_s: expected seconds from the start, at least 0")?,
                    },
                    "speed" => ReplayControl::Speed(
                        number("speed")
                            .filter(|v| v.is_finite() && (0.01..=100.0).contains(v))
                            .ok_or("speed: expected 0.01 to 100")?,
                    ),
                    other => {
                        return Err(format!(
                            "action {other:?}: expected play, pause, seek or speed"
                        ));
                    }
                })
            }
            Self::SetLoadModel => Request::Command(
                SessionCommand::SetLoadModel(
                    FreeMotion::parse(&field("load_model"))
                        .map_err(|why| format!("load_model {why}"))?,
                ),
                Action::Manage,
            ),
            Self::LeaseRevoke => Request::Revoke,
            Self::Head => drive(SessionCommand::Head(typed(&body, "action")?)),
        })
    }
}

/// What a service call asks for.
pub(super) enum Request {
    /// A command for the loop, under this permission.
    Command(SessionCommand, Action),
    /// Take the operator lease.
    Acquire,
    /// Give it back.
    Release,
    /// Take it from its holder (supervisors and trainers).
    Revoke,
    /// Steer a replay.
    Replay(super::session::ReplayControl),
}

pub(super) fn services() -> Vec<Service> {
    let response_schema = json!({"type": "object", "properties": {"ok": {"type": "boolean"}, "message": {"type": "string"}}}).to_string();
    SessionService::ALL
        .iter()
        .map(|service| {
            let (name, type_name) = service.name_and_type();
            Service {
                id: service.id(),
                name: name.to_owned(),
                type_name: type_name.to_owned(),
                request_schema: service.request_schema().to_string(),
                response_schema: response_schema.clone(),
            }
        })
        .collect()
}

/// What a call to service `service_id` asks for, or why it cannot be made.
pub(super) fn service_request(
    service_id: u32,
    request: &[u8],
    dof: usize,
) -> Result<Request, String> {
    SessionService::from_id(service_id)
        .ok_or_else(|| format!("no service {service_id}"))?
        .request(request, dof)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_service_has_its_own_id_and_name() {
        let mut names = std::collections::BTreeSet::new();
        for (i, service) in SessionService::ALL.iter().enumerate() {
            assert_eq!(service.id(), i as u32 + 1);
            assert_eq!(SessionService::from_id(service.id()), Some(*service));
            assert!(names.insert(service.name_and_type().0));
        }
        assert_eq!(SessionService::from_id(0), None);
        let past = SessionService::ALL.len() as u32 + 1;
        assert_eq!(SessionService::from_id(past), None);
    }

    #[test]
    fn modes_are_named_alike_in_files_requests_and_schemas() {
        for (name, mode) in ReflectionMode::ALL {
            let parsed = serde_json::from_value::<ReflectionMode>(json!(name)).ok();
            assert_eq!(parsed, Some(mode), "{name}");
            assert_eq!(serde_json::to_value(mode).ok(), Some(json!(name)));
        }
        for mode in [ControlMode::Rate, ControlMode::Position] {
            assert_eq!(serde_json::to_value(mode).ok(), Some(json!(mode.name())));
        }
        let refused = SessionService::SetMode.request(br#"{"mode": "warp"}"#, 4);
        assert!(
            refused
                .as_ref()
                .err()
                .is_some_and(|e| e.starts_with("mode:")
                    && e.contains("warp")
                    && e.contains("rate")),
            "{:?}",
            refused.err()
        );
    }
}
