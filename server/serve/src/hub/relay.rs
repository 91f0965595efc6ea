//! The hub's `/ws?session=<server>.<session>`: a session's telemetry relayed from the bus over
//! `foxglove.websocket.v1`, with the safety services (`/session/estop`, `/session/disable`)
//! going back over the bus. The channels are the server's own (same ids, names and
//! schemas), so a client cannot tell the hub from the machine's server but for what it may
//! do: watch and stop.
//!
//! Every watcher of one session shares one bus subscription ([`Relays`]); while it has
//! watchers the hub asks the session's server for full-rate telemetry (`….watch`, every
//! [`ASK_EVERY`]). A watcher that cannot keep up loses frames, never the others' frames.

use super::HubState;
use crate::auth::{Action, Principal, allows};
use crate::services::SessionService;
use crate::session::STREAMED;
use crate::site::UNIX_NS_HEADER;
use crate::stream::foxglove::{self, ClientBinary, ClientText};
use crate::ws::{PING_EVERY, SEND_TIMEOUT, SILENT_AFTER, channel_id};
use axum::extract::ws::{CloseFrame, Message, Utf8Bytes, WebSocket};
use futures_util::StreamExt;
use hydrotwin_record::Topic;
use hydrotwin_record::topics::Message as _;
use serde_json::{Value, json};
use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, Mutex, Weak};
use std::time::Duration;
use tokio::sync::broadcast;

/// How often a relay asks the session's server for full-rate telemetry.
pub const ASK_EVERY: Duration = Duration::from_secs(1);
/// Frames one relay holds for a slow watcher before it skips ahead.
const QUEUE: usize = 1024;

/// One message of a relayed session.
#[derive(Debug)]
pub struct Relayed {
    /// Its topic.
    pub topic: Topic,
    /// When the machine's loop made it, Unix ns.
    pub unix_ns: u64,
    /// The topic's JSON payload, as the server sent it.
    pub payload: axum::body::Bytes,
}

/// One session's relay, shared by its watchers; its bus subscription ends with the last.
pub struct Relay {
    /// Its messages.
    pub messages: broadcast::Sender<Arc<Relayed>>,
    task: tokio::task::JoinHandle<()>,
    /// `/scene`'s fixed part, made here on the first subscription ([`fixed_scene`]).
    fixed_scene: tokio::sync::OnceCell<Option<Arc<Vec<u8>>>>,
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.task.abort();
    }
}

/// The relays of the sessions watched through the hub, by hub id.
#[derive(Default)]
pub struct Relays {
    by_session: Mutex<HashMap<String, Weak<Relay>>>,
}

impl Relays {
    /// The relay of `session` on `server` (hub id `id`): the running one, or a new one.
    pub fn watch(
        &self,
        client: &async_nats::Client,
        site: &str,
        (id, server, session): (&str, &str, &str),
    ) -> Arc<Relay> {
        let mut by_session = self
            .by_session
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        by_session.retain(|_, r| r.strong_count() > 0);
        if let Some(relay) = by_session.get(id).and_then(Weak::upgrade) {
            return relay;
        }
        let (messages, _) = broadcast::channel(QUEUE);
        let prefix = format!("hydrotwin.{site}.{server}.{session}");
        let task = tokio::spawn(relay(client.clone(), prefix, messages.clone()));
        let relay = Arc::new(Relay {
            messages,
            task,
            fixed_scene: tokio::sync::OnceCell::new(),
        });
        by_session.insert(id.to_owned(), Arc::downgrade(&relay));
        relay
    }
}

/// The topic of a telemetry subject's tail (`machine.joints` → `/machine/joints`).
fn topic_of(tail: &str) -> Option<Topic> {
    Topic::ALL
        .iter()
        .copied()
        .find(|t| t.name().trim_matches('/').replace('/', ".") == tail)
}

/// Takes `<prefix>.topic.>` from the bus into `messages`, asking for full rate meanwhile.
async fn relay(
    client: async_nats::Client,
    prefix: String,
    messages: broadcast::Sender<Arc<Relayed>>,
) {
    let topics = format!("{prefix}.topic");
    let mut subscription = match client.subscribe(format!("{topics}.>")).await {
        Ok(s) => s,
        Err(e) => {
            tracing::warn!(subject = topics, error = %e, "hub: telemetry not taken");
            return;
        }
    };
    let mut ask = tokio::time::interval(ASK_EVERY);
    loop {
        tokio::select! {
            _ = ask.tick() => {
                let _ = client.publish(format!("{prefix}.watch"), axum::body::Bytes::new()).await;
            }
            message = subscription.next() => {
                let Some(message) = message else { return };
                let Some(topic) = message
                    .subject
                    .strip_prefix(topics.as_str())
                    .and_then(|t| t.strip_prefix('.'))
                    .and_then(topic_of)
                else {
                    continue;
                };
                let unix_ns = message
                    .headers
                    .as_ref()
                    .and_then(|h| h.get(UNIX_NS_HEADER))
                    .and_then(|v| v.as_str().parse().ok())
                    .unwrap_or(0);
                let _ = messages.send(Arc::new(Relayed { topic, unix_ns, payload: message.payload }));
            }
        }
    }
}

/// `/scene`'s fixed part for a session its server describes as `described` — the machine's
/// links and its world, made from the built-in library as its server made them (the
/// scenario's world, else flat soil; a replay's recorded world is not known here: soil).
/// Made at the hub, for the part is too large for a bus message (its GLBs). `None` for a
/// machine that is not built in.
fn fixed_scene(described: &Value) -> Option<Vec<u8>> {
    let machine = crate::api::machines::builtin(described["machine"].as_str()?).ok()?;
    let world = crate::launch::world_of(&machine, described["scenario"].as_str()).ok()?;
    let start_unix_ns = described["start_unix_ns"].as_u64().unwrap_or(0);
    Some(
        hydrotwin_sim::described::Scene::new(&machine, &world)
            .fixed(start_unix_ns)
            .encode(),
    )
}

/// The services the hub offers a session's watchers: the safety ones, under the server's ids.
const SAFETY_SERVICES: [SessionService; 2] = [SessionService::EStop, SessionService::Disable];

/// Serves one watcher of hub session `id` until it leaves or the relay ends.
pub async fn serve(
    mut socket: WebSocket,
    hub: Arc<HubState>,
    who: Principal,
    id: String,
    described: Value,
) {
    let Some((server, session)) = super::roster::split_id(&id) else {
        return;
    };
    let Some(client) = hub.link.client().cloned() else {
        return;
    };
    let relay = hub
        .relays
        .watch(&client, &hub.link.config.site, (&id, server, session));
    let mut messages = relay.messages.subscribe();
    let start_unix_ns = described["start_unix_ns"].as_u64().unwrap_or(0);
    let services: Vec<foxglove::Service> = crate::services::services()
        .into_iter()
        .filter(|s| SAFETY_SERVICES.iter().any(|k| k.id() == s.id))
        .collect();
    let hello = [
        foxglove::server_info(
            &format!(
                "hydrotwin hub {} — site {}, session {id}",
                env!("CARGO_PKG_VERSION"),
                hub.link.config.site
            ),
            &hub.run_id,
            &["services"],
            start_unix_ns,
        ),
        foxglove::advertise(&crate::ws::channels()),
        foxglove::advertise_services(&services),
    ];
    for text in hello {
        if socket
            .send(Message::Text(Utf8Bytes::from(text)))
            .await
            .is_err()
        {
            return;
        }
    }
    // Subscription ids by topic.
    let mut subscribed: BTreeMap<Topic, Vec<u32>> = BTreeMap::new();
    let mut pings = tokio::time::interval(PING_EVERY);
    let mut heard = tokio::time::Instant::now();
    loop {
        tokio::select! {
            incoming = socket.recv() => {
                let Some(Ok(incoming)) = incoming else { return };
                heard = tokio::time::Instant::now();
                let answer = match incoming {
                    Message::Text(text) => {
                        let (answer, scene) = on_text(&text, &mut subscribed);
                        // `/scene`: the machine and its world first, then what moves.
                        if let Some(subscription) = scene
                            && let Some(fixed) = relay.fixed_scene.get_or_init(|| async {
                                let described = described.clone();
                                tokio::task::spawn_blocking(move || fixed_scene(&described).map(Arc::new))
                                    .await
                                    .ok()
                                    .flatten()
                            }).await
                        {
                            let data = foxglove::message_data(subscription, start_unix_ns, fixed);
                            if socket.send(Message::Binary(data.into())).await.is_err() {
                                return;
                            }
                        }
                        answer.map(|t| Message::Text(Utf8Bytes::from(t)))
                    }
                    Message::Binary(bytes) => Some(on_binary(&bytes, &hub, &who, &id).await),
                    Message::Close(_) => return,
                    _ => None,
                };
                if let Some(answer) = answer
                    && socket.send(answer).await.is_err()
                {
                    return;
                }
            }
            relayed = messages.recv() => {
                let relayed = match relayed {
                    Ok(r) => r,
                    Err(broadcast::error::RecvError::Lagged(_)) => continue,
                    Err(broadcast::error::RecvError::Closed) => return,
                };
                for subscription in subscribed.get(&relayed.topic).into_iter().flatten() {
                    let data = foxglove::message_data(*subscription, relayed.unix_ns, &relayed.payload);
                    match tokio::time::timeout(SEND_TIMEOUT, socket.send(Message::Binary(data.into()))).await {
                        Ok(Ok(())) => {}
                        _ => return,
                    }
                }
            }
            _ = pings.tick() => {
                if heard.elapsed() > SILENT_AFTER {
                    let _ = socket.send(Message::Close(Some(CloseFrame {
                        code: crate::ws::CLOSE_SILENT,
                        reason: Utf8Bytes::from_static("silent"),
                    }))).await;
                    return;
                }
                if socket.send(Message::Ping(axum::body::Bytes::new())).await.is_err() {
                    return;
                }
            }
        }
    }
}

/// A text message: subscriptions change; the rest is answered with a status saying why not.
/// Also says the id of a new `/scene` subscription (its fixed part goes first).
fn on_text(
    text: &str,
    subscribed: &mut BTreeMap<Topic, Vec<u32>>,
) -> (Option<String>, Option<u32>) {
    let mut scene = None;
    let answer = match foxglove::parse_text(text) {
        Ok(ClientText::Subscribe { subscriptions }) => {
            let mut unknown = Vec::new();
            for s in subscriptions {
                match STREAMED
                    .iter()
                    .copied()
                    .find(|t| channel_id(*t) == Some(s.channel_id))
                {
                    Some(topic) => {
                        for ids in subscribed.values_mut() {
                            ids.retain(|i| *i != s.id);
                        }
                        subscribed.entry(topic).or_default().push(s.id);
                        if topic == Topic::Scene {
                            scene = Some(s.id);
                        }
                    }
                    None => unknown.push(s.channel_id.to_string()),
                }
            }
            (!unknown.is_empty())
                .then(|| foxglove::status(1, &format!("no channel {}", unknown.join(", "))))
        }
        Ok(ClientText::Unsubscribe { subscription_ids }) => {
            for ids in subscribed.values_mut() {
                ids.retain(|i| !subscription_ids.contains(i));
            }
            None
        }
        Ok(_) => Some(foxglove::status(
            1,
            "the hub relays telemetry and the safety services: parameters and publishing are \
             on the machine's own server",
        )),
        Err(e) => Some(foxglove::status(2, &e.to_string())),
    };
    (answer, scene)
}

/// A binary message: a call of a safety service goes over the bus; the answer says how it went.
async fn on_binary(bytes: &[u8], hub: &HubState, who: &Principal, id: &str) -> Message {
    let (service_id, call_id) = match foxglove::parse_binary(bytes) {
        Ok(ClientBinary::ServiceCall {
            service_id,
            call_id,
            ..
        }) => (service_id, call_id),
        Ok(ClientBinary::MessageData { .. }) => {
            return Message::Text(Utf8Bytes::from(foxglove::status(
                2,
                "the hub takes no client publishing: drive on the machine's own server",
            )));
        }
        Err(e) => return Message::Text(Utf8Bytes::from(foxglove::status(2, &e.to_string()))),
    };
    let command = match SessionService::from_id(service_id) {
        Some(SessionService::EStop) => "estop",
        Some(SessionService::Disable) => "disable",
        _ => {
            return Message::Text(Utf8Bytes::from(foxglove::service_call_failure(
                service_id,
                call_id,
                "the hub offers only /session/estop and /session/disable",
            )));
        }
    };
    if !allows(who.role, Action::EStop) {
        let why = format!(
            "{:?} {} may not stop a machine: sign in",
            who.role, who.name
        );
        hub.log_action(
            Some(id),
            who,
            &format!("service /session/{command}"),
            &format!("refused: {why}"),
        );
        return Message::Text(Utf8Bytes::from(foxglove::service_call_failure(
            service_id, call_id, &why,
        )));
    }
    let answer = match hub.stop(who, id, command).await {
        Ok(reply) => {
            json!({"ok": true, "message": format!("{command}: acknowledged by {}", reply["session"].as_str().unwrap_or(id))})
        }
        Err(e) => json!({"ok": false, "message": e.message()}),
    };
    Message::Binary(
        foxglove::service_call_response(service_id, call_id, answer.to_string().as_bytes()).into(),
    )
}
