//! What the hub knows of its site: every server and session as last heard on the bus, and
//! the alerts they raise. Pure: the bus and the clock are the caller's.
//!
//! A session is `live` while its status arrives (1 Hz) and `lost` once none came for
//! [`LOST_AFTER`]; a server's own announcement (`….server`, 1 Hz) lists its sessions, so one
//! that ended is forgotten. A session's hub id is `<server>.<session>` (neither holds a `.`).
//! Its alerts are [`crate::alarms::raised`] by its status as its server published it, and
//! `lost`.

use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// A session or server not heard from for this long is `lost` (statuses come at 1 Hz).
pub const LOST_AFTER: Duration = Duration::from_millis(2500);

/// The hub's id of `session` on `server`.
pub fn hub_id(server: &str, session: &str) -> String {
    format!("{server}.{session}")
}

/// `(server, session)` of a hub id.
pub fn split_id(id: &str) -> Option<(&str, &str)> {
    id.split_once('.')
        .filter(|(server, session)| !server.is_empty() && !session.is_empty())
}

/// The last word from one server or session.
#[derive(Clone, Debug)]
struct Heard {
    /// What it said.
    said: Value,
    /// When it arrived.
    at: Instant,
}

impl Heard {
    fn state(&self, now: Instant) -> &'static str {
        if now.saturating_duration_since(self.at) > LOST_AFTER {
            "lost"
        } else {
            "live"
        }
    }

    fn age_ms(&self, now: Instant) -> u64 {
        now.saturating_duration_since(self.at).as_millis() as u64
    }
}

/// Every server and session of the site, as last heard.
#[derive(Debug, Default)]
pub struct Roster {
    servers: BTreeMap<String, Heard>,
    sessions: BTreeMap<(String, String), Heard>,
}

impl Roster {
    /// A session's status arrived.
    pub fn heard_status(&mut self, server: &str, session: &str, status: Value, now: Instant) {
        self.sessions.insert(
            (server.to_owned(), session.to_owned()),
            Heard {
                said: status,
                at: now,
            },
        );
    }

    /// A server's announcement arrived: its sessions not in it have ended.
    pub fn heard_server(&mut self, server: &str, announcement: Value, now: Instant) {
        let running: Vec<&str> = announcement["sessions"]
            .as_array()
            .map(|a| a.iter().filter_map(Value::as_str).collect())
            .unwrap_or_default();
        self.sessions
            .retain(|(s, id), _| s != server || running.contains(&id.as_str()));
        self.servers.insert(
            server.to_owned(),
            Heard {
                said: announcement,
                at: now,
            },
        );
    }

    /// Every session, described as its server does, with the hub's `id`
    /// (`<server>.<session>`), `session`, `server`, `state` (`live` or `lost`), `age_ms` (since
    /// its last status) and `alerts`.
    pub fn sessions(&self, now: Instant) -> Vec<Value> {
        self.sessions
            .iter()
            .map(|((server, session), heard)| described(server, session, heard, now))
            .collect()
    }

    /// The session of hub id `id`.
    pub fn session(&self, id: &str, now: Instant) -> Option<Value> {
        let (server, session) = split_id(id)?;
        let heard = self
            .sessions
            .get(&(server.to_owned(), session.to_owned()))?;
        Some(described(server, session, heard, now))
    }

    /// Every server: `name`, `state`, `age_ms`, `sessions` (their hub ids).
    pub fn servers(&self, now: Instant) -> Vec<Value> {
        self.servers
            .iter()
            .map(|(name, heard)| {
                let sessions: Vec<String> = self
                    .sessions
                    .keys()
                    .filter(|(s, _)| s == name)
                    .map(|(s, id)| hub_id(s, id))
                    .collect();
                json!({"name": name, "state": heard.state(now), "age_ms": heard.age_ms(now),
                       "sessions": sessions, "server_run": heard.said["server_run"]})
            })
            .collect()
    }

    /// Every alarm of the site now, `(hub id, alarm)`: each session's (`lost` included).
    pub fn raised(&self, now: Instant) -> Vec<(String, crate::alarms::Alarm)> {
        self.sessions
            .iter()
            .flat_map(|((server, session), heard)| {
                alarms_of(heard, now)
                    .into_iter()
                    .map(move |a| (hub_id(server, session), a))
            })
            .collect()
    }

    /// Every alert of the site: each session's, and each server that went silent.
    pub fn alerts(&self, now: Instant) -> Vec<Value> {
        let mut all: Vec<Value> = self
            .sessions(now)
            .into_iter()
            .flat_map(|s| s["alerts"].as_array().cloned().unwrap_or_default())
            .collect();
        for (name, heard) in &self.servers {
            if heard.state(now) == "lost" {
                all.push(json!({"kind": "server_lost", "server": name, "session": null,
                    "message": format!("server {name}: nothing heard for {:.1} s", heard.age_ms(now) as f64 / 1e3)}));
            }
        }
        all
    }
}

/// A session's alarms: as its status says them, judged as of when its server published it
/// (the hub's own lateness is `lost`), and `lost`.
fn alarms_of(heard: &Heard, now: Instant) -> Vec<crate::alarms::Alarm> {
    let published_ns = heard.said["at_ms"]
        .as_u64()
        .unwrap_or(0)
        .saturating_mul(1_000_000);
    let mut raised = crate::alarms::raised(&heard.said, published_ns);
    if heard.state(now) == "lost" {
        raised.insert(
            0,
            crate::alarms::Alarm {
                kind: "lost",
                message: format!(
                    "no status for {:.1} s (the server or its bus link is down)",
                    heard.age_ms(now) as f64 / 1e3
                ),
            },
        );
    }
    raised
}

fn described(server: &str, session: &str, heard: &Heard, now: Instant) -> Value {
    let mut v = heard.said.clone();
    let state = heard.state(now);
    let id = hub_id(server, session);
    let raised: Vec<Value> = alarms_of(heard, now)
        .into_iter()
        .map(|a| json!({"kind": a.kind, "server": server, "session": id, "message": a.message}))
        .collect();
    if let Some(o) = v.as_object_mut() {
        o.insert("id".into(), json!(id));
        o.insert("session".into(), json!(session));
        o.insert("server".into(), json!(server));
        o.insert("state".into(), json!(state));
        o.insert("age_ms".into(), json!(heard.age_ms(now)));
        o.insert("alerts".into(), json!(raised));
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn status(status: Value) -> Value {
        json!({"id": "s1", "machine": "excavator", "status": status})
    }

    #[test]
    fn a_silent_session_is_lost_and_an_ended_one_forgotten() {
        let t0 = Instant::now();
        let mut roster = Roster::default();
        roster.heard_status("a", "s1", status(json!({"safety": "running"})), t0);
        roster.heard_status("a", "s2", status(json!({"safety": "running"})), t0);
        roster.heard_server("a", json!({"sessions": ["s1", "s2"]}), t0);
        let at = |s: u64| t0 + Duration::from_millis(s);
        let first = roster.session("a.s1", at(1000)).expect("listed");
        assert_eq!(first["state"], "live");
        assert_eq!(
            (first["server"].clone(), first["session"].clone()),
            (json!("a"), json!("s1"))
        );
        assert!(roster.alerts(at(1000)).is_empty());
        let lost = roster.session("a.s1", at(2600)).expect("still listed");
        assert_eq!(lost["state"], "lost");
        assert_eq!(lost["alerts"][0]["kind"], "lost");
        assert!(
            roster
                .alerts(at(2600))
                .iter()
                .any(|a| a["kind"] == "server_lost")
        );
        roster.heard_server("a", json!({"sessions": ["s2"]}), at(3000));
        assert!(roster.session("a.s1", at(3000)).is_none());
        assert_eq!(roster.sessions(at(3000)).len(), 1);
        assert_eq!(roster.servers(at(3000))[0]["sessions"], json!(["a.s2"]));
        assert_eq!(split_id("a.s2"), Some(("a", "s2")));
        assert_eq!(split_id("a"), None);
        assert_eq!(split_id(".s2"), None);
    }
}
