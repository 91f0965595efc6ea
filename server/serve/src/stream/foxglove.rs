//! The `foxglove.websocket.v1` protocol (github.com/foxglove/ws-protocol, docs/spec.md):
//! the server's JSON and binary messages, and the client's, parsed with errors that say what
//! is wrong. Pure: no sockets.

use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

/// The WebSocket subprotocol.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";
/// The subprotocols accepted, the server's preference first: the protocol's first name and
/// the one current Foxglove clients (the SDK's) also offer.
pub const SUBPROTOCOLS: [&str; 2] = [SUBPROTOCOL, "foxglove.sdk.v1"];

/// Binary opcodes the server sends.
pub mod server_opcode {
    /// Message data.
    pub const MESSAGE_DATA: u8 = 0x01;
    /// Time.
    pub const TIME: u8 = 0x02;
    /// Service call response.
    pub const SERVICE_CALL_RESPONSE: u8 = 0x03;
}

/// Binary opcodes the client sends.
pub mod client_opcode {
    /// Client message data.
    pub const MESSAGE_DATA: u8 = 0x01;
    /// Service call request.
    pub const SERVICE_CALL_REQUEST: u8 = 0x02;
}

/// A channel the server advertises.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "camelCase")]
pub struct Channel {
    /// Channel id.
    pub id: u32,
    /// Topic, e.g. `/machine/joints`.
    pub topic: String,
    /// Message encoding (`json`).
    pub encoding: String,
    /// Schema name.
    pub schema_name: String,
    /// The schema text.
    pub schema: String,
    /// Schema encoding (`jsonschema`).
    pub schema_encoding: String,
}

/// A service the server advertises.
#[derive(Clone, Debug, PartialEq)]
pub struct Service {
    /// Service id.
    pub id: u32,
    /// Name, e.g. `/session/estop`.
    pub name: String,
    /// Type name.
    pub type_name: String,
    /// JSON schema of the request.
    pub request_schema: String,
    /// JSON schema of the response.
    pub response_schema: String,
}

/// `serverInfo`; `start_unix_ns` (in `metadata`): the session's time 0, so that a client can
/// turn the messages' Unix timestamps back into session time.
pub fn server_info(
    name: &str,
    session_id: &str,
    capabilities: &[&str],
    start_unix_ns: u64,
) -> String {
    json!({
        "op": "serverInfo",
        "name": name,
        "capabilities": capabilities,
        "supportedEncodings": ["json"],
        "metadata": {"start_unix_ns": start_unix_ns.to_string()},
        "sessionId": session_id,
    })
    .to_string()
}

/// `status`: level 0 info, 1 warning, 2 error.
pub fn status(level: u8, message: &str) -> String {
    json!({"op": "status", "level": level, "message": message}).to_string()
}

/// `advertise`.
pub fn advertise(channels: &[Channel]) -> String {
    json!({"op": "advertise", "channels": channels}).to_string()
}

/// `advertiseServices`, with both the older schema strings and the newer request/response
/// objects, so clients of either revision understand it.
pub fn advertise_services(services: &[Service]) -> String {
    let services: Vec<Value> = services
        .iter()
        .map(|s| {
            let part = |schema: &str, suffix: &str| {
                json!({"encoding": "json", "schemaName": format!("{}{suffix}", s.type_name), "schemaEncoding": "jsonschema", "schema": schema})
            };
            json!({
                "id": s.id,
                "name": s.name,
                "type": s.type_name,
                "requestSchema": s.request_schema,
                "responseSchema": s.response_schema,
                "request": part(&s.request_schema, "_Request"),
                "response": part(&s.response_schema, "_Response"),
            })
        })
        .collect();
    json!({"op": "advertiseServices", "services": services}).to_string()
}

/// `parameterValues` (`id` echoes the request's).
pub fn parameter_values(parameters: &[(String, Value)], id: Option<&str>) -> String {
    let parameters: Vec<Value> = parameters
        .iter()
        .map(|(name, value)| json!({"name": name, "value": value}))
        .collect();
    let mut message = json!({"op": "parameterValues", "parameters": parameters});
    if let Some(id) = id {
        message["id"] = json!(id);
    }
    message.to_string()
}

/// `serviceCallFailure`.
pub fn service_call_failure(service_id: u32, call_id: u32, message: &str) -> String {
    json!({"op": "serviceCallFailure", "serviceId": service_id, "callId": call_id, "message": message})
        .to_string()
}

/// Binary message data: opcode, subscription id, receive time (ns), payload.
pub fn message_data(subscription_id: u32, timestamp_ns: u64, payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(13 + payload.len());
    out.push(server_opcode::MESSAGE_DATA);
    out.extend_from_slice(&subscription_id.to_le_bytes());
    out.extend_from_slice(&timestamp_ns.to_le_bytes());
    out.extend_from_slice(payload);
    out
}

/// Binary time.
pub fn time(timestamp_ns: u64) -> Vec<u8> {
    let mut out = Vec::with_capacity(9);
    out.push(server_opcode::TIME);
    out.extend_from_slice(&timestamp_ns.to_le_bytes());
    out
}

/// Binary service call response.
pub fn service_call_response(service_id: u32, call_id: u32, payload: &[u8]) -> Vec<u8> {
    let encoding = b"json";
    let mut out = Vec::with_capacity(17 + payload.len());
    out.push(server_opcode::SERVICE_CALL_RESPONSE);
    out.extend_from_slice(&service_id.to_le_bytes());
    out.extend_from_slice(&call_id.to_le_bytes());
    out.extend_from_slice(&(encoding.len() as u32).to_le_bytes());
    out.extend_from_slice(encoding);
    out.extend_from_slice(payload);
    out
}

/// A subscription a client asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "camelCase", deny_unknown_fields)]
pub struct Subscription {
    /// The client's id for it.
    pub id: u32,
    /// The channel.
    pub channel_id: u32,
}

/// A channel a client advertises for publishing.
#[derive(Clone, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct ClientChannel {
    /// The client's id for it.
    pub id: u32,
    /// Topic.
    pub topic: String,
    /// Encoding (`json` only here).
    pub encoding: String,
    /// Schema name.
    pub schema_name: String,
}

/// A parameter a client sets.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct ParameterSetting {
    /// Name.
    pub name: String,
    /// The value (absent: unset).
    #[serde(default)]
    pub value: Option<Value>,
}

/// A text message from a client.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(tag = "op", rename_all = "camelCase")]
pub enum ClientText {
    /// Start streaming channels.
    Subscribe {
        /// What to subscribe.
        subscriptions: Vec<Subscription>,
    },
    /// Stop streaming.
    Unsubscribe {
        /// Subscription ids.
        #[serde(rename = "subscriptionIds")]
        subscription_ids: Vec<u32>,
    },
    /// Advertise client channels.
    Advertise {
        /// The channels.
        channels: Vec<ClientChannel>,
    },
    /// Withdraw client channels.
    Unadvertise {
        /// Their ids.
        #[serde(rename = "channelIds")]
        channel_ids: Vec<u32>,
    },
    /// Read parameters (empty: all).
    GetParameters {
        /// Names.
        #[serde(rename = "parameterNames", default)]
        parameter_names: Vec<String>,
        /// Echoed in the reply.
        #[serde(default)]
        id: Option<String>,
    },
    /// Set parameters.
    SetParameters {
        /// The settings.
        parameters: Vec<ParameterSetting>,
        /// Echoed in the reply.
        #[serde(default)]
        id: Option<String>,
    },
    /// Follow parameter changes.
    SubscribeParameterUpdates {
        /// Names (empty: all).
        #[serde(rename = "parameterNames", default)]
        parameter_names: Vec<String>,
    },
    /// Stop following them.
    UnsubscribeParameterUpdates {
        /// Names (empty: all).
        #[serde(rename = "parameterNames", default)]
        parameter_names: Vec<String>,
    },
}

/// A binary message from a client.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ClientBinary<'a> {
    /// Data on a client channel.
    MessageData {
        /// The client channel.
        channel_id: u32,
        /// The payload.
        payload: &'a [u8],
    },
    /// A service call.
    ServiceCall {
        /// The service.
        service_id: u32,
        /// The client's call id.
        call_id: u32,
        /// Request encoding.
        encoding: &'a str,
        /// The request.
        payload: &'a [u8],
    },
}

/// Why a client message is not understood.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ProtocolError {
    /// Text that is not a known op with the right fields.
    #[error("bad message: {0}")]
    Text(String),
    /// Binary too short or with an unknown opcode.
    #[error("bad binary message: {0}")]
    Binary(&'static str),
}

/// Parses a client text message.
pub fn parse_text(text: &str) -> Result<ClientText, ProtocolError> {
    let value: Value =
        serde_json::from_str(text).map_err(|e| ProtocolError::Text(format!("not JSON: {e}")))?;
    let Some(op) = value.get("op").and_then(Value::as_str) else {
        return Err(ProtocolError::Text(
            "a message needs its \"op\" (subscribe, advertise, getParameters, …)".into(),
        ));
    };
    if !CLIENT_OPS.contains(&op) {
        return Err(ProtocolError::Text(format!(
            "unknown op {op:?}: this server takes {}",
            CLIENT_OPS.join(", ")
        )));
    }
    let op = op.to_owned();
    serde_json::from_value(value).map_err(|e| ProtocolError::Text(format!("{op}: {e}")))
}

/// The client text ops the server takes.
pub const CLIENT_OPS: [&str; 8] = [
    "subscribe",
    "unsubscribe",
    "advertise",
    "unadvertise",
    "getParameters",
    "setParameters",
    "subscribeParameterUpdates",
    "unsubscribeParameterUpdates",
];

fn u32_at(bytes: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(bytes.get(at..at + 4)?.try_into().ok()?))
}

/// Parses a client binary message.
pub fn parse_binary(bytes: &[u8]) -> Result<ClientBinary<'_>, ProtocolError> {
    match bytes.first() {
        Some(&client_opcode::MESSAGE_DATA) => {
            let channel_id = u32_at(bytes, 1).ok_or(ProtocolError::Binary("short message data"))?;
            Ok(ClientBinary::MessageData {
                channel_id,
                payload: &bytes[5..],
            })
        }
        Some(&client_opcode::SERVICE_CALL_REQUEST) => {
            let short = ProtocolError::Binary("short service call");
            let service_id = u32_at(bytes, 1).ok_or(short.clone())?;
            let call_id = u32_at(bytes, 5).ok_or(short.clone())?;
            let length = u32_at(bytes, 9).ok_or(short.clone())? as usize;
            let encoding = bytes.get(13..13 + length).ok_or(short).and_then(|e| {
                std::str::from_utf8(e).map_err(|_| ProtocolError::Binary("encoding is not UTF-8"))
            })?;
            Ok(ClientBinary::ServiceCall {
                service_id,
                call_id,
                encoding,
                payload: &bytes[13 + length..],
            })
        }
        Some(_) => Err(ProtocolError::Binary("unknown opcode")),
        None => Err(ProtocolError::Binary("empty")),
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "test code")]
    use super::*;

    /// The ops named to a client are exactly those `ClientText` takes: serde's own list of
    /// the enum's variants (its error for an unknown one) names each, and no other.
    #[test]
    fn the_ops_named_are_the_ops_taken() {
        let serde_says = serde_json::from_str::<ClientText>(r#"{"op":"dance"}"#)
            .unwrap_err()
            .to_string();
        let taken: Vec<&str> = serde_says.split('`').skip(3).step_by(2).collect();
        let mut named = CLIENT_OPS.to_vec();
        let mut taken_sorted = taken.clone();
        named.sort_unstable();
        taken_sorted.sort_unstable();
        assert_eq!(named, taken_sorted, "{serde_says}");
    }

    #[test]
    fn client_messages_parse() {
        let s =
            parse_text(r#"{"op":"subscribe","subscriptions":[{"id":0,"channelId":3}]}"#).unwrap();
        assert_eq!(
            s,
            ClientText::Subscribe {
                subscriptions: vec![Subscription {
                    id: 0,
                    channel_id: 3
                }]
            }
        );
        assert!(parse_text(r#"{"op":"subscribe"}"#).is_err());
        assert!(parse_text(r#"{"op":"explode"}"#).is_err());
        let mut call = vec![client_opcode::SERVICE_CALL_REQUEST];
        call.extend_from_slice(&7u32.to_le_bytes());
        call.extend_from_slice(&9u32.to_le_bytes());
        call.extend_from_slice(&4u32.to_le_bytes());
        call.extend_from_slice(b"json{}");
        assert_eq!(
            parse_binary(&call).unwrap(),
            ClientBinary::ServiceCall {
                service_id: 7,
                call_id: 9,
                encoding: "json",
                payload: b"{}"
            }
        );
        assert!(parse_binary(&call[..10]).is_err());
        assert!(parse_binary(&[9]).is_err());
    }

    #[test]
    fn server_binary_layouts() {
        let m = message_data(5, 0x0102_0304_0506_0708, b"xy");
        assert_eq!(m[0], 1);
        assert_eq!(u32::from_le_bytes(m[1..5].try_into().unwrap()), 5);
        assert_eq!(
            u64::from_le_bytes(m[5..13].try_into().unwrap()),
            0x0102_0304_0506_0708
        );
        assert_eq!(&m[13..], b"xy");
        let r = service_call_response(2, 3, b"{}");
        assert_eq!((r[0], &r[13..17], &r[17..]), (3, &b"json"[..], &b"{}"[..]));
    }
}
