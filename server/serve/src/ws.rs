//! `/ws`: one `foxglove.websocket.v1` connection to a session. On connect: `serverInfo`,
//! `advertise` (the session's topics with the recorder's JSON schemas) and
//! `advertiseServices`; then subscriptions stream binary message data, client publishing on
//! `/joystick/input` drives the session's joystick, and services reach its safety functions.
//! A client that falls more than the queue behind is closed with code 4001.

use super::AppState;
use super::auth::{Action, Principal, allows};
use super::lease::Acquired;
use super::services::{Request, SessionService, service_request, services};
use super::session::{Frame, LiveSession, STREAMED};
use crate::stream::foxglove::{self, Channel, ClientBinary, ClientText};
use axum::extract::ws::{CloseFrame, Message, Utf8Bytes, WebSocket};
use futures_util::SinkExt;
use hydrotwin_record::Topic;
use hydrotwin_session::live::SessionCommand;
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use tokio::sync::broadcast::error::RecvError;

/// Numbers connections (the lease names its holder by it).
static CONNECTIONS: AtomicU64 = AtomicU64::new(1);

/// Close code for a client that could not keep up.
pub const CLOSE_TOO_SLOW: u16 = 4001;
/// Longest a frame may take to go out to one client before the client is dropped.
pub const SEND_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(1);
/// Close code when the session is deleted or its replay is over (1001, going away).
pub const CLOSE_SESSION_ENDED: u16 = 1001;
/// The topic clients publish the joystick on.
pub const JOYSTICK_INPUT_TOPIC: &str = "/joystick/input";
/// Close code for a client that answered nothing, not even a ping, for [`SILENT_AFTER`].
pub const CLOSE_SILENT: u16 = 4002;
/// How often the server pings each client.
pub const PING_EVERY: std::time::Duration = std::time::Duration::from_secs(2);
/// A client that sends nothing, pongs included, for this long is closed.
pub const SILENT_AFTER: std::time::Duration = std::time::Duration::from_secs(8);
/// Client channels one connection may advertise (all of them `/joystick/input`).
const MAX_CLIENT_CHANNELS: usize = 4;

/// How much a connection reads from its client at a time, bytes. tungstenite zero-fills
/// this much of its read buffer before every read, and a connection tries a read after each
/// frame it sends: at the default 128 KiB, 500 clients at 60 Hz spent a fifth of the fan-out's
/// CPU in that `memset` (issue 25 item 4). A client's longer messages arrive in several reads.
const CLIENT_READ_BUFFER_BYTES: usize = 4096;

/// `upgrade` speaking `foxglove.websocket.v1` (or `foxglove.sdk.v1`) with the client's
/// message limits and read buffer; refused when the client asked for neither.
pub(crate) fn foxglove_upgrade(
    upgrade: axum::extract::WebSocketUpgrade,
) -> Result<axum::extract::WebSocketUpgrade, crate::api::ApiError> {
    let upgrade = upgrade
        .protocols(foxglove::SUBPROTOCOLS)
        .max_message_size(crate::MAX_CLIENT_MESSAGE_BYTES)
        .max_frame_size(crate::MAX_CLIENT_MESSAGE_BYTES)
        .read_buffer_size(CLIENT_READ_BUFFER_BYTES);
    if upgrade.selected_protocol().is_none() {
        return Err(crate::api::ApiError::invalid(
            "a foxglove.websocket.v1 or foxglove.sdk.v1 subprotocol is required",
        ));
    }
    Ok(upgrade)
}

/// The channel id of a streamed topic (its place in [`STREAMED`] + 1).
pub fn channel_id(topic: Topic) -> Option<u32> {
    STREAMED
        .iter()
        .position(|t| *t == topic)
        .map(|i| i as u32 + 1)
}

pub(crate) fn channels() -> Vec<Channel> {
    STREAMED
        .iter()
        .filter_map(|topic| {
            Some(Channel {
                id: channel_id(*topic)?,
                topic: topic.name().to_owned(),
                encoding: "json".into(),
                schema_name: topic.schema_name(),
                schema: topic.schema_json().to_owned(),
                schema_encoding: "jsonschema".into(),
            })
        })
        .collect()
}

/// The joystick command in a `/joystick/input` message: `{"pose":[6],"velocity":[6],"deadman":bool}`.
/// Every parser a client's bytes reach before a session sees them — the protocol's text and
/// binary messages, `/joystick/input` payloads, service requests — on `bytes`, for fuzzing
/// (`hydrotwin::fuzzing`): `true` when some parser accepted them. Never panics.
pub fn parse_client_bytes(bytes: &[u8], dof: usize) -> bool {
    let mut accepted = false;
    if let Ok(text) = std::str::from_utf8(bytes) {
        accepted |= foxglove::parse_text(text).is_ok();
    }
    if let Ok(message) = foxglove::parse_binary(bytes) {
        accepted = true;
        match message {
            ClientBinary::MessageData { payload, .. } => {
                let _ = joystick_command(payload);
            }
            ClientBinary::ServiceCall {
                service_id,
                payload,
                ..
            } => {
                let _ = service_request(service_id, payload, dof);
            }
        }
    }
    accepted |= joystick_command(bytes).is_ok();
    for service in SessionService::ALL {
        accepted |= service.request(bytes, dof).is_ok();
    }
    accepted
}

fn joystick_command(payload: &[u8]) -> Result<SessionCommand, String> {
    let v: Value = serde_json::from_slice(payload).map_err(|e| format!("not JSON: {e}"))?;
    let six = |name: &str, required: bool| -> Result<[f64; 6], String> {
        match v.get(name) {
            None if !required => Ok([0.0; 6]),
            None => Err(format!("no {name}")),
            Some(a) => {
                let values: Vec<f64> = a
                    .as_array()
                    .ok_or(format!("{name} is not an array"))?
                    .iter()
                    .map(|x| x.as_f64().filter(|x| x.is_finite()))
                    .collect::<Option<Vec<f64>>>()
                    .ok_or(format!("{name} holds a non-number"))?;
                values
                    .try_into()
                    .map_err(|_| format!("{name} needs six numbers"))
            }
        }
    };
    Ok(SessionCommand::Joystick {
        pose: six("pose", true)?,
        velocity: six("velocity", false)?,
        deadman: v.get("deadman").and_then(Value::as_bool).unwrap_or(false),
    })
}

async fn send_text(socket: &mut WebSocket, text: String) -> bool {
    socket
        .send(Message::Text(Utf8Bytes::from(text)))
        .await
        .is_ok()
}

/// One connection's identity and rights.
struct Client {
    id: u64,
    principal: Principal,
    /// Where it reached the server (`http://HOST`).
    origin: String,
    state: Arc<AppState>,
    /// Its refusals in the current window, for the event log's bound.
    refusals: std::sync::Mutex<Refusals>,
}

/// Refusals logged per connection and window; the rest, and each repeat of the last one,
/// are only counted, and the count is logged when the window closes.
const REFUSALS_PER_WINDOW: u32 = 10;
/// The refusals' window.
const REFUSAL_WINDOW: std::time::Duration = std::time::Duration::from_secs(10);
/// The longest request detail an event keeps, bytes.
const MAX_EVENT_DETAIL_BYTES: usize = 256;

/// A connection's refusals in the current window.
#[derive(Debug)]
struct Refusals {
    since: std::time::Instant,
    logged: u32,
    /// The last refusal logged: action and outcome.
    last: Option<(String, String)>,
    /// Refusals only counted since the window began.
    counted: u64,
}

impl Default for Refusals {
    fn default() -> Self {
        Self {
            since: std::time::Instant::now(),
            logged: 0,
            last: None,
            counted: 0,
        }
    }
}

impl Refusals {
    /// Whether the refusal `(action, outcome)` is logged: not a repeat of the last one and
    /// within the window's allowance. Returns what the closed window had only counted.
    fn admit(&mut self, action: &str, outcome: &str) -> (bool, u64) {
        let mut closed = 0;
        if self.since.elapsed() >= REFUSAL_WINDOW {
            closed = std::mem::take(&mut self.counted);
            self.since = std::time::Instant::now();
            self.logged = 0;
        }
        let repeat = self
            .last
            .as_ref()
            .is_some_and(|(a, o)| a == action && o == outcome);
        if repeat || self.logged >= REFUSALS_PER_WINDOW {
            self.counted += 1;
            return (false, closed);
        }
        self.logged += 1;
        self.last = Some((action.to_owned(), outcome.to_owned()));
        (true, closed)
    }
}

/// `text` cut to at most `max` bytes at a character boundary, with "…" where it was cut.
fn cut(text: &str, max: usize) -> std::borrow::Cow<'_, str> {
    if text.len() <= max {
        return text.into();
    }
    let mut end = max;
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    format!("{}… ({} bytes)", &text[..end], text.len()).into()
}

impl Client {
    /// Whether this client holds `session`'s lease (and, if so, that it is active).
    fn holds_lease(&self, session: &LiveSession) -> bool {
        session.lease.held_by(self.id)
    }

    /// Logs what this client asked of `session` and what came of it.
    fn log(
        &self,
        session: &LiveSession,
        action: &str,
        detail: &str,
        outcome: &Result<String, String>,
    ) {
        let outcome = match outcome {
            Ok(m) => format!("ok: {m}"),
            Err(e) => format!("refused: {e}"),
        };
        if outcome.starts_with("refused") {
            self.state.refusals.count("websocket");
            let (logged, closed) = self
                .refusals
                .lock()
                .map_or((true, 0), |mut r| r.admit(action, &outcome));
            self.log_counted(session, closed);
            if !logged {
                return;
            }
        }
        self.write_event(
            session,
            action,
            &cut(detail, MAX_EVENT_DETAIL_BYTES),
            &outcome,
        );
    }

    /// Logs that `count` refusals were only counted (nothing when 0).
    fn log_counted(&self, session: &LiveSession, count: u64) {
        if count > 0 {
            self.write_event(
                session,
                "refusals_counted",
                "repeats of the last refusal, or beyond 10 in 10 s",
                &format!("refused: {count} more, not logged one by one"),
            );
        }
    }

    /// Logs the refusals the current window has only counted (at disconnect).
    fn flush_refusals(&self, session: &LiveSession) {
        let counted = self
            .refusals
            .lock()
            .map_or(0, |mut r| std::mem::take(&mut r.counted));
        self.log_counted(session, counted);
    }

    fn write_event(&self, session: &LiveSession, action: &str, detail: &str, outcome: &str) {
        let role = format!("{:?}", self.principal.role).to_lowercase();
        if let Err(e) = self.state.catalog.log_event(
            &self.state.server_id,
            Some(session.id()),
            (&role, &self.principal.name),
            action,
            detail,
            outcome,
        ) {
            tracing::warn!("event not kept: {e}");
        }
    }
}

/// Serves one connection until either side closes; gives back its lease when it goes.
pub async fn serve(
    socket: WebSocket,
    session: Arc<LiveSession>,
    state: Arc<AppState>,
    (principal, origin): (Principal, String),
) {
    let client = Client {
        id: CONNECTIONS.fetch_add(1, Ordering::Relaxed),
        principal,
        origin,
        state,
        refusals: std::sync::Mutex::new(Refusals::default()),
    };
    client.log(
        &session,
        "connect",
        "/ws",
        &Ok(format!("connection {}", client.id)),
    );
    let counted = session.clients.join(client.principal.role);
    run(socket, &session, &client).await;
    drop(counted);
    client.flush_refusals(&session);
    if session.lease.release(client.id) {
        client.log(
            &session,
            "lease_release",
            "disconnect",
            &Ok("lease given back".into()),
        );
    }
}

/// What the server offers a session's clients: publishing, services and parameters; and for
/// a `replay`, `time`, the playback time it sends before each frame.
fn capabilities(replay: bool) -> &'static [&'static str] {
    if replay {
        &[
            "clientPublish",
            "services",
            "parameters",
            "parametersSubscribe",
            "time",
        ]
    } else {
        &[
            "clientPublish",
            "services",
            "parameters",
            "parametersSubscribe",
        ]
    }
}

async fn run(mut socket: WebSocket, session: &LiveSession, client: &Client) {
    let Some(mut frames) = session.subscribe() else {
        let _ = socket
            .send(Message::Close(Some(CloseFrame {
                code: CLOSE_SESSION_ENDED,
                reason: Utf8Bytes::from_static("the session has ended"),
            })))
            .await;
        return;
    };
    let server_id = client.state.server_id.clone();
    let replay = session.info.backend == "replay";
    let hello = [
        foxglove::server_info(
            &format!(
                "hydrotwin {} — session {}",
                env!("CARGO_PKG_VERSION"),
                session.id()
            ),
            &server_id,
            capabilities(replay),
            session.info.start_unix_ns,
        ),
        foxglove::advertise(&channels()),
        foxglove::advertise_services(&services()),
    ];
    for text in hello {
        if !send_text(&mut socket, text).await {
            return;
        }
    }
    // channel id → subscription id, and the client's publishing channels.
    let mut subscribed: BTreeMap<u32, u32> = BTreeMap::new();
    let mut client_channels: BTreeMap<u32, String> = BTreeMap::new();
    // The parameters this client follows (`Some(empty)`: all).
    let mut followed: Option<Vec<String>> = None;
    let mut gains = session
        .parameters
        .as_ref()
        .map(super::parameters::Parameters::subscribe);
    let mut pings = tokio::time::interval(PING_EVERY);
    pings.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut heard = tokio::time::Instant::now();
    loop {
        let changed = async {
            match &mut gains {
                Some(g) => g.changed().await.is_ok(),
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            ok = changed => {
                if !ok {
                    gains = None;
                    continue;
                }
                if let (Some(names), Some(p)) = (&followed, &session.parameters) {
                    let values = p.values(names);
                    if !values.is_empty()
                        && !send_text(&mut socket, foxglove::parameter_values(&values, None)).await
                    {
                        return;
                    }
                }
            }
            _ = pings.tick() => {
                if heard.elapsed() > SILENT_AFTER {
                    let reason = format!("silent: nothing, not even a pong, for {} s", SILENT_AFTER.as_secs());
                    client.log(session, "disconnect", "/ws", &Err(reason.clone()));
                    let _ = tokio::time::timeout(SEND_TIMEOUT, socket.send(Message::Close(Some(CloseFrame { code: CLOSE_SILENT, reason: Utf8Bytes::from(reason) })))).await;
                    return;
                }
                if tokio::time::timeout(SEND_TIMEOUT, socket.send(Message::Ping(axum::body::Bytes::new()))).await.map_or(true, |r| r.is_err()) {
                    return;
                }
            }
            incoming = socket.recv() => {
                let Some(Ok(message)) = incoming else { return };
                heard = tokio::time::Instant::now();
                let replies = match message {
                    Message::Text(text) => on_text(text.as_str(), session, client, &mut subscribed, &mut client_channels, &mut followed),
                    Message::Binary(bytes) => on_binary(&bytes, session, client, &client_channels).await,
                    Message::Close(_) => {
                        // Answered, so the client sees its own close code (RFC 6455 §5.5.1).
                        let _ = tokio::time::timeout(SEND_TIMEOUT, socket.flush()).await;
                        return;
                    }
                    Message::Ping(_) | Message::Pong(_) => Vec::new(),
                };
                for reply in replies {
                    if socket.send(reply).await.is_err() {
                        return;
                    }
                }
            }
            frame = frames.recv() => match frame {
                Ok(frame) => {
                    // A client that stops reading fills the socket; past the timeout it is
                    // dropped (a close frame could not reach it either).
                    let sent = tokio::time::timeout(SEND_TIMEOUT, send_frame(&mut socket, &frame, (session.info.start_unix_ns, replay), &subscribed)).await;
                    if !matches!(sent, Ok(true)) {
                        if sent.is_err() {
                            client.log(session, "disconnect", "/ws", &Err(format!("stopped reading: a frame took over {} s to send", SEND_TIMEOUT.as_secs_f64())));
                        }
                        return;
                    }
                }
                Err(RecvError::Lagged(missed)) => {
                    let reason = format!("too slow: {missed} frames behind");
                    client.log(session, "disconnect", "/ws", &Err(reason.clone()));
                    let _ = tokio::time::timeout(SEND_TIMEOUT, socket.send(Message::Close(Some(CloseFrame { code: CLOSE_TOO_SLOW, reason: Utf8Bytes::from(reason) })))).await;
                    return;
                }
                Err(RecvError::Closed) => {
                    let _ = socket.send(Message::Close(Some(CloseFrame { code: CLOSE_SESSION_ENDED, reason: Utf8Bytes::from_static("the session has ended") }))).await;
                    return;
                }
            },
        }
    }
}

/// Sends `frame`'s subscribed messages, stamped in Unix time (`clock.0`, the session's time
/// 0, plus the frame's time in it); for a replay (`clock.1`) the playback time first.
async fn send_frame(
    socket: &mut WebSocket,
    frame: &Frame,
    clock: (u64, bool),
    subscribed: &BTreeMap<u32, u32>,
) -> bool {
    let (start_unix_ns, replay) = clock;
    let timestamp_ns = start_unix_ns.saturating_add(frame.timestamp_ns);
    if replay
        && socket
            .feed(Message::Binary(foxglove::time(timestamp_ns).into()))
            .await
            .is_err()
    {
        return false;
    }
    for (topic, payload) in &frame.messages {
        let Some(subscription) = channel_id(*topic).and_then(|c| subscribed.get(&c)) else {
            continue;
        };
        let data = foxglove::message_data(*subscription, timestamp_ns, payload);
        // Queued, not written: the whole frame goes out in one flush (one write, not seven).
        if socket.feed(Message::Binary(data.into())).await.is_err() {
            return false;
        }
    }
    socket.flush().await.is_ok()
}

fn status(level: u8, message: &str) -> Message {
    Message::Text(Utf8Bytes::from(foxglove::status(level, message)))
}

#[allow(
    clippy::too_many_lines,
    reason = "one arm per client op of foxglove.websocket.v1, each short, in the spec's order"
)]
fn on_text(
    text: &str,
    session: &LiveSession,
    client: &Client,
    subscribed: &mut BTreeMap<u32, u32>,
    client_channels: &mut BTreeMap<u32, String>,
    followed: &mut Option<Vec<String>>,
) -> Vec<Message> {
    let op = match foxglove::parse_text(text) {
        Ok(op) => op,
        Err(e) => return vec![status(2, &e.to_string())],
    };
    let mut replies = Vec::new();
    match op {
        ClientText::Subscribe { subscriptions } => {
            for s in subscriptions {
                if !STREAMED
                    .iter()
                    .any(|t| channel_id(*t) == Some(s.channel_id))
                {
                    replies.push(status(1, &format!("no channel {}", s.channel_id)));
                } else if subscribed.values().any(|id| *id == s.id) {
                    replies.push(status(1, &format!("subscription id {} is in use", s.id)));
                } else {
                    subscribed.insert(s.channel_id, s.id);
                    // `/scene`: the machine and its world first, then what moves with
                    // every frame.
                    if Some(s.channel_id) == channel_id(Topic::Scene)
                        && let Some(fixed) = session.fixed_scene()
                    {
                        let at_ns = session
                            .info
                            .start_unix_ns
                            .saturating_add(session.latest_frame().map_or(0, |f| f.timestamp_ns));
                        let data = foxglove::message_data(s.id, at_ns, &fixed);
                        replies.push(Message::Binary(data.into()));
                    }
                }
            }
        }
        ClientText::Unsubscribe { subscription_ids } => {
            subscribed.retain(|_, id| !subscription_ids.contains(id));
        }
        ClientText::Advertise { channels } => {
            for c in channels {
                if !allows(client.principal.role, Action::Drive) {
                    let refusal = format!(
                        "{:?} {} may not publish: only an operator drives",
                        client.principal.role, client.principal.name
                    );
                    client.log(session, "advertise", &c.topic, &Err(refusal.clone()));
                    replies.push(status(2, &refusal));
                } else if c.topic != JOYSTICK_INPUT_TOPIC || c.encoding != "json" {
                    replies.push(status(
                        1,
                        &format!(
                            "only json on {JOYSTICK_INPUT_TOPIC} is accepted, not {} on {}",
                            c.encoding, c.topic
                        ),
                    ));
                } else if client_channels.len() >= MAX_CLIENT_CHANNELS
                    && !client_channels.contains_key(&c.id)
                {
                    replies.push(status(
                        1,
                        &format!("at most {MAX_CLIENT_CHANNELS} client channels"),
                    ));
                } else {
                    client_channels.insert(c.id, c.topic);
                }
            }
        }
        ClientText::Unadvertise { channel_ids } => {
            client_channels.retain(|id, _| !channel_ids.contains(id));
        }
        ClientText::GetParameters {
            parameter_names,
            id,
        } => {
            let mut values = session
                .parameters
                .as_ref()
                .map(|p| p.values(&parameter_names))
                .unwrap_or_default();
            if parameter_names.is_empty() || parameter_names.iter().any(|n| n == ROBOT_DESCRIPTION)
            {
                values.extend(robot_description(session, &client.origin));
            }
            let known = super::parameters::Parameters::names();
            let unknown: Vec<&str> = parameter_names
                .iter()
                .filter(|n| !known.contains(n) && *n != ROBOT_DESCRIPTION)
                .map(String::as_str)
                .collect();
            if !unknown.is_empty() {
                replies.push(status(
                    2,
                    &format!("no such parameter: {}", unknown.join(", ")),
                ));
            }
            replies.push(Message::Text(Utf8Bytes::from(foxglove::parameter_values(
                &values,
                id.as_deref(),
            ))));
        }
        ClientText::SetParameters { parameters, id } => {
            let names: Vec<String> = parameters.iter().map(|p| p.name.clone()).collect();
            let detail = names.join(", ");
            let outcome = set_parameters(session, client, &parameters);
            client.log(session, "setParameters", &detail, &outcome);
            if let Err(e) = &outcome {
                replies.push(status(2, e));
            }
            if id.is_some() {
                let values = session
                    .parameters
                    .as_ref()
                    .map(|p| p.values(&names))
                    .unwrap_or_default();
                replies.push(Message::Text(Utf8Bytes::from(foxglove::parameter_values(
                    &values,
                    id.as_deref(),
                ))));
            }
        }
        ClientText::SubscribeParameterUpdates { parameter_names } => {
            // An empty list follows every parameter, and stays so. Only the session's own
            // names are kept, each once: what a client may make the server hold is bounded
            // by the few dozen parameters there are (it once kept every name it was sent).
            if parameter_names.is_empty() || followed.as_ref().is_some_and(Vec::is_empty) {
                *followed = Some(Vec::new());
            } else {
                let known = super::parameters::Parameters::names();
                let list = followed.get_or_insert_with(Vec::new);
                let mut unknown = 0usize;
                for name in parameter_names {
                    if !known.contains(&name) && name != ROBOT_DESCRIPTION {
                        unknown += 1;
                    } else if !list.contains(&name) {
                        list.push(name);
                    }
                }
                if unknown > 0 {
                    replies.push(status(
                        1,
                        &format!("{unknown} parameter names are not this session's: not followed"),
                    ));
                }
                if list.is_empty() {
                    *followed = None;
                }
            }
        }
        ClientText::UnsubscribeParameterUpdates { parameter_names } => {
            if parameter_names.is_empty() {
                *followed = None;
            } else if let Some(list) = followed {
                list.retain(|n| !parameter_names.contains(n));
                if list.is_empty() {
                    *followed = None;
                }
            }
        }
    }
    replies
}

/// A simulated feller-buncher whose world has trees: what `/session/head` works on (the
/// loop refuses it elsewhere too).
fn has_felling_head(session: &LiveSession) -> bool {
    let info = &session.info;
    info.backend == "sim"
        && info.machine.starts_with("feller-buncher")
        && info
            .scenario
            .as_deref()
            .and_then(|name| hydrotwin_sim::scenario::load(name).ok())
            .is_some_and(|s| !s.file.environment.trees.is_empty())
}

/// The read-only parameter that holds the session's machine as URDF, where Foxglove's 3D
/// panel and ROS tools look for a robot description.
pub const ROBOT_DESCRIPTION: &str = "/robot_description";

/// [`ROBOT_DESCRIPTION`] and its value: the URDF of the session's machine, its meshes at
/// `origin`'s `/api/machines/{id}/meshes/` (a client that may watch may fetch them); none
/// when the machine cannot be read.
fn robot_description(session: &LiveSession, origin: &str) -> Option<(String, Value)> {
    let id = &session.info.machine;
    let machine = hydrotwin_sim::machines::load(id).ok()?;
    let model = hydrotwin_scene::Model::build(&machine);
    let meshes = format!("{origin}/api/machines/{id}/meshes/");
    let urdf = hydrotwin_scene::urdf::urdf(&machine, &model, &meshes);
    Some((ROBOT_DESCRIPTION.to_owned(), Value::String(urdf.xml)))
}

/// Applies parameter settings: trainers only; gains checked against the certificate; the
/// robot description is read-only.
fn set_parameters(
    session: &LiveSession,
    client: &Client,
    settings: &[foxglove::ParameterSetting],
) -> Result<String, String> {
    if settings.iter().any(|s| s.name == ROBOT_DESCRIPTION) {
        return Err(format!(
            "{ROBOT_DESCRIPTION} is read-only: the machine's URDF"
        ));
    }
    if !allows(client.principal.role, Action::Manage) {
        return Err(format!(
            "{:?} {} may not set parameters: a trainer tunes the gains",
            client.principal.role, client.principal.name
        ));
    }
    let Some(parameters) = &session.parameters else {
        return Err("a replay has no parameters to set".into());
    };
    let settled = parameters.set(settings);
    for (axis, gains) in &settled.accepted {
        send(
            session,
            SessionCommand::SetGains {
                axis: *axis,
                gains: *gains,
                force: settled.forced,
            },
        )?;
    }
    let set = format!(
        "{} axis gains set{}",
        settled.accepted.len(),
        if settled.forced {
            ", forced: uncertified under (4.14)"
        } else {
            ""
        }
    );
    if settled.refused.is_empty() {
        Ok(set)
    } else if settled.accepted.is_empty() {
        Err(settled.refused.join("; "))
    } else {
        Err(format!("{set}; {}", settled.refused.join("; ")))
    }
}

async fn on_binary(
    bytes: &[u8],
    session: &LiveSession,
    client: &Client,
    client_channels: &BTreeMap<u32, String>,
) -> Vec<Message> {
    match foxglove::parse_binary(bytes) {
        Err(e) => vec![status(2, &e.to_string())],
        Ok(ClientBinary::MessageData {
            channel_id,
            payload,
        }) => {
            if !client_channels.contains_key(&channel_id) {
                return vec![status(
                    1,
                    &format!("client channel {channel_id} was not advertised"),
                )];
            }
            if !client.holds_lease(session) {
                return vec![status(
                    2,
                    "joystick input needs the session's operator lease (/session/lease_acquire)",
                )];
            }
            if let Some(gateway) = &session.info.joystick {
                return vec![status(
                    2,
                    &format!("this session's joystick is the gateway at {gateway}"),
                )];
            }
            match joystick_command(payload).and_then(|c| send(session, c)) {
                Ok(()) => Vec::new(),
                Err(e) => vec![status(1, &format!("{JOYSTICK_INPUT_TOPIC}: {e}"))],
            }
        }
        Ok(ClientBinary::ServiceCall {
            service_id,
            call_id,
            encoding,
            payload,
        }) => {
            if encoding != "json" {
                return vec![Message::Text(Utf8Bytes::from(
                    foxglove::service_call_failure(service_id, call_id, "only json requests"),
                ))];
            }
            let name = SessionService::from_id(service_id)
                .map_or("unknown service", |s| s.name_and_type().0);
            let outcome = match service_request(service_id, payload, session.info.coordinates.len())
            {
                Ok(r) => authorise_and_act(r, session, client).await,
                Err(e) => Err(e),
            };
            client.log(
                session,
                &format!("service {name}"),
                &String::from_utf8_lossy(payload),
                &outcome,
            );
            match outcome {
                Ok(message) => {
                    let response = json!({"ok": true, "message": message});
                    vec![Message::Binary(
                        foxglove::service_call_response(
                            service_id,
                            call_id,
                            response.to_string().as_bytes(),
                        )
                        .into(),
                    )]
                }
                Err(e) => vec![Message::Text(Utf8Bytes::from(
                    foxglove::service_call_failure(service_id, call_id, &e),
                ))],
            }
        }
    }
}

/// Queues `command` for the session's loop.
fn send(session: &LiveSession, command: SessionCommand) -> Result<(), String> {
    match &session.commander {
        Some(c) => c.send(command).map_err(|e| e.to_string()),
        None => Err("a replay cannot be driven".into()),
    }
}

/// What a lease acquired locally (`acquired`) comes to: a renewal, or a new holder who finds
/// the session disabled (enabling is its own act: the disable is queued ahead of the enable
/// it sends next).
fn acquired_lease(
    acquired: Acquired,
    session: &LiveSession,
    client: &Client,
) -> Result<String, String> {
    match acquired {
        Acquired::Renewed => Ok("lease held (renewed)".into()),
        Acquired::New { expired } => {
            let queued = session.commander.as_ref().map_or(Ok(()), |c| {
                c.queue(SessionCommand::Disable).map_err(|e| e.to_string())
            });
            if let Err(e) = queued {
                session.lease.release(client.id);
                return Err(e);
            }
            Ok(match expired {
                Some(name) => format!(
                    "lease held (operator {name}'s had expired); the session is disabled: enable to drive"
                ),
                None => "lease held; the session is disabled: enable to drive".into(),
            })
        }
    }
}

/// Checks the client's right to `request` and carries it out; `Ok` says what happened.
async fn authorise_and_act(
    request: Request,
    session: &LiveSession,
    client: &Client,
) -> Result<String, String> {
    let who = format!("{:?} {}", client.principal.role, client.principal.name);
    let action = match &request {
        Request::Command(_, action) => *action,
        Request::Acquire | Request::Release => Action::Lease,
        Request::Revoke => Action::Revoke,
        Request::Replay(_) => Action::Manage,
    };
    if !allows(client.principal.role, action) {
        return Err(format!("{who} may not do that"));
    }
    match request {
        Request::Command(command, action) => {
            if action == Action::Drive && !client.holds_lease(session) {
                return Err(
                    "this needs the session's operator lease (/session/lease_acquire)".into(),
                );
            }
            if matches!(command, SessionCommand::InjectFault { .. })
                && session.info.backend != "sim"
            {
                return Err(format!(
                    "faults are injected into simulated sessions; this one is {}",
                    session.info.backend
                ));
            }
            if matches!(command, SessionCommand::Head(_)) && !has_felling_head(session) {
                return Err(format!(
                    "this session has no felling head among trees: the head is worked on a simulated feller-buncher in a world with trees (this one: {} on {}, {})",
                    session.info.machine,
                    session.info.backend,
                    session.info.scenario.as_deref().unwrap_or("flat soil")
                ));
            }
            send(session, command)?;
            if let Ok(mut modes) = session.modes.lock() {
                match command {
                    SessionCommand::SetMode(mode) => {
                        modes.control_mode = mode.name().into();
                    }
                    SessionCommand::SetReflection(mode) => {
                        modes.reflection = mode.name().into();
                    }
                    SessionCommand::SetLoadModel(kind) => {
                        modes.load_model = kind.name().into();
                    }
                    _ => {}
                }
            }
            Ok("queued for the next control tick".into())
        }
        Request::Acquire => {
            let acquired = session.lease.acquire(client.id, &client.principal.name)?;
            // A new holder on a server of a site holds the machine site-wide, or not at all.
            if matches!(acquired, Acquired::New { .. })
                && let Some(site) = &client.state.site
                && let Err(e) = site.claim(session, &client.principal.name).await
            {
                session.lease.release(client.id);
                return Err(e);
            }
            acquired_lease(acquired, session, client)
        }
        Request::Release => {
            session.lease.release(client.id);
            Ok("lease released".into())
        }
        Request::Revoke => match session.lease.revoke() {
            Some(holder) => {
                if let Some(c) = &session.commander {
                    c.send(SessionCommand::Disable).map_err(|e| e.to_string())?;
                }
                Ok(format!(
                    "lease revoked from operator {}; the session is disabled",
                    holder.name
                ))
            }
            None => Ok("no lease was held".into()),
        },
        Request::Replay(control) => {
            session.control_replay(control)?;
            Ok("the replay follows".into())
        }
    }
}
