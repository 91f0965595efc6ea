//! What the hub knows of its site: every server and session as last heard on the bus, and
//! the alerts they raise. Pure: the bus and the clock are the caller's.
//!
//! A session is `live` while its status arrives (1 Hz) and `lost` once none came for
//! [`LOST_AFTER`]; a server's own announcement (`….server`, 1 Hz) lists its sessions, so one
//! that ended is forgotten. A session's hub id is `<server>.<session>` (neither holds a `.`).

use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// A session or server not heard from for this long is `lost` (statuses come at 1 Hz).
pub const LOST_AFTER: Duration = Duration::from_millis(2500);
/// Below this tip-over margin a session raises `tip_over_margin_low`, m.
pub const TIP_OVER_MARGIN_LOW_M: f64 = 0.3;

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

fn described(server: &str, session: &str, heard: &Heard, now: Instant) -> Value {
    let mut v = heard.said.clone();
    let state = heard.state(now);
    let id = hub_id(server, session);
    let mut raised = alerts(&heard.said);
    if state == "lost" {
        raised.insert(
            0,
            Alert {
                kind: "lost",
                message: format!(
                    "no status for {:.1} s (the server or its bus link is down)",
                    heard.age_ms(now) as f64 / 1e3
                ),
            },
        );
    }
    let raised: Vec<Value> = raised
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

/// One alert a session's status raises.
#[derive(Clone, Debug, PartialEq)]
pub struct Alert {
    /// `e_stopped`, `halted`, `faulted`, `link_lost`, `tip_over_margin_low`,
    /// `recording_failed` (and the hub's own `lost`).
    pub kind: &'static str,
    /// What it is, in words.
    pub message: String,
}

/// The alerts of a session's published description (its `status`: safety, faults, links,
/// tip-over margin, recording).
pub fn alerts(description: &Value) -> Vec<Alert> {
    let status = &description["status"];
    let mut raised = Vec::new();
    let mut raise = |kind, message: String| raised.push(Alert { kind, message });
    if status["fallen"] == true {
        raise("e_stopped", "e-stopped: the machine fell over".into());
    } else {
        match status["safety"].as_str() {
            Some("e_stopped") => raise("e_stopped", "e-stopped".into()),
            Some("unstable") => raise(
                "halted",
                "halted: the force loop oscillated (instability)".into(),
            ),
            Some("timed_out") => raise("halted", "halted: no deadman (timeout)".into()),
            Some("stream_lost") => raise("halted", "halted: the operator's input was lost".into()),
            Some("machine_fault") => raise(
                "halted",
                format!(
                    "halted: machine fault {}",
                    status["machine_fault"].as_str().unwrap_or("")
                ),
            ),
            _ => {}
        }
    }
    if status["faulted"] == true {
        raise("faulted", "a sensor or the machine is faulted".into());
    }
    for link in ["machine", "joystick"] {
        if status["links"][link]["health"] == "lost" {
            raise("link_lost", format!("the {link} link is lost"));
        }
    }
    if let Some(m) = status["tip_over_margin_m"].as_f64()
        && m < TIP_OVER_MARGIN_LOW_M
    {
        raise(
            "tip_over_margin_low",
            format!("tip-over margin {m:.2} m (below {TIP_OVER_MARGIN_LOW_M} m)"),
        );
    }
    if status["recording"]["state"] == "failed" {
        raise(
            "recording_failed",
            format!(
                "not recording: {}",
                status["recording"]["error"].as_str().unwrap_or("?")
            ),
        );
    }
    raised
}

#[cfg(test)]
mod tests {
    use super::*;

    fn status(status: Value) -> Value {
        json!({"id": "s1", "machine": "excavator", "status": status})
    }

    #[test]
    fn each_alarming_state_raises_its_alert_and_a_quiet_one_none() {
        let kinds = |s: Value| -> Vec<&'static str> {
            alerts(&status(s)).into_iter().map(|a| a.kind).collect()
        };
        assert!(
            kinds(json!({"safety": "running", "tip_over_margin_m": 1.2,
                "links": {"machine": null, "joystick": {"health": "healthy"}},
                "recording": {"state": "recording"}}))
            .is_empty()
        );
        assert_eq!(kinds(json!({"safety": "e_stopped"})), ["e_stopped"]);
        assert_eq!(kinds(json!({"safety": "unstable"})), ["halted"]);
        assert_eq!(
            kinds(json!({"safety": "running", "links": {"machine": {"health": "lost"}}})),
            ["link_lost"]
        );
        assert_eq!(
            kinds(json!({"safety": "running", "tip_over_margin_m": 0.1})),
            ["tip_over_margin_low"]
        );
        assert_eq!(
            kinds(
                json!({"safety": "running", "recording": {"state": "failed", "error": "disk full"}})
            ),
            ["recording_failed"]
        );
        // NaN is null on the wire: no margin, no alert.
        assert!(kinds(json!({"safety": "running", "tip_over_margin_m": null})).is_empty());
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
