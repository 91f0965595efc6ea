//! Alarms: what a session's description says needs a supervisor's attention, in one place
//! for a server's console and the site hub. [`raised`] reads one description (pure);
//! [`Alarms`] keeps the active ones with when each was first raised and who acknowledged it.
//! An alarm that clears is forgotten (its acknowledgement with it): if it comes back, it is
//! new.

use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::sync::Mutex;

/// Below this tip-over margin a session raises `tip_over_margin_low`, m.
pub const TIP_OVER_MARGIN_LOW_M: f64 = 0.3;
/// A live session whose latest status is older than this raises `stale`, ns.
pub const STALE_AFTER_NS: u64 = 1_000_000_000;

/// One alarm a session's description raises.
#[derive(Clone, Debug, PartialEq)]
pub struct Alarm {
    /// `e_stopped`, `halted`, `faulted`, `link_lost`, `tip_over_margin_low`,
    /// `stability_uncertified`, `recording_failed`, `stale` (and the hub's `lost`).
    pub kind: &'static str,
    /// What it is, in words.
    pub message: String,
}

/// The alarms of a session's description (`status`: safety, faults, links, tip-over margin,
/// recording, its time; `stability_margin`) at Unix time `now_ns`. A replay raises none: it
/// shows what was.
pub fn raised(description: &Value, now_ns: u64) -> Vec<Alarm> {
    if description["backend"] == "replay" {
        return Vec::new();
    }
    let status = &description["status"];
    let mut raised = Vec::new();
    let mut raise = |kind, message: String| raised.push(Alarm { kind, message });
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
    if let Some(m) = description["stability_margin"].as_f64()
        && m < 0.0
    {
        raise(
            "stability_uncertified",
            format!(
                "the joystick's K_max is {:.0} % above what (4.14) certifies: force feedback may oscillate",
                -m * 100.0
            ),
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
    if let Some(at) = status["unix_time_ns"].as_u64()
        && now_ns.saturating_sub(at) > STALE_AFTER_NS
    {
        raise(
            "stale",
            format!(
                "no new data for {:.1} s",
                now_ns.saturating_sub(at) as f64 / 1e9
            ),
        );
    }
    raised
}

/// An active alarm's record.
#[derive(Clone, Debug)]
struct Active {
    message: String,
    since_ms: i64,
    acknowledged_by: Option<String>,
}

/// The active alarms, by `(session, kind)`.
#[derive(Default)]
pub struct Alarms {
    active: Mutex<BTreeMap<(String, &'static str), Active>>,
}

impl Alarms {
    /// Takes what is raised now (`(session, alarm)` pairs) at `now_ms`: new ones start, the
    /// ongoing keep their start and acknowledgement, the cleared go. Returns every active
    /// alarm: `{session, kind, message, since_ms, acknowledged_by}`, oldest first.
    pub fn update(&self, now: Vec<(String, Alarm)>, now_ms: i64) -> Vec<Value> {
        let mut active = self
            .active
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let mut next = BTreeMap::new();
        for (session, alarm) in now {
            let key = (session, alarm.kind);
            let kept = active.remove(&key);
            next.insert(
                key,
                Active {
                    message: alarm.message,
                    since_ms: kept.as_ref().map_or(now_ms, |k| k.since_ms),
                    acknowledged_by: kept.and_then(|k| k.acknowledged_by),
                },
            );
        }
        *active = next;
        let mut listed: Vec<Value> = active
            .iter()
            .map(|((session, kind), a)| {
                json!({"session": session, "kind": kind, "message": a.message,
                       "since_ms": a.since_ms, "acknowledged_by": a.acknowledged_by})
            })
            .collect();
        listed.sort_by_key(|a| a["since_ms"].as_i64().unwrap_or(0));
        listed
    }

    /// Acknowledges the active alarm `kind` of `session` for `who`; why not, if it is not
    /// active.
    pub fn acknowledge(&self, session: &str, kind: &str, who: &str) -> Result<(), String> {
        let mut active = self
            .active
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let alarm = active
            .iter_mut()
            .find(|((s, k), _)| s == session && *k == kind)
            .map(|(_, a)| a)
            .ok_or_else(|| format!("no active alarm {kind:?} on session {session:?}"))?;
        alarm.acknowledged_by = Some(who.to_owned());
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn described(status: Value) -> Value {
        json!({"id": "s1", "backend": "sim", "machine": "excavator", "stability_margin": 0.2, "status": status})
    }

    #[test]
    fn each_alarming_state_raises_its_alarm_and_a_quiet_one_none() {
        let now = 10_000_000_000;
        let kinds = |d: Value| -> Vec<&'static str> {
            raised(&d, now).into_iter().map(|a| a.kind).collect()
        };
        let quiet = json!({"safety": "running", "tip_over_margin_m": 1.2, "unix_time_ns": now,
            "links": {"machine": null, "joystick": {"health": "healthy"}},
            "recording": {"state": "recording"}});
        assert!(kinds(described(quiet.clone())).is_empty());
        assert_eq!(
            kinds(described(json!({"safety": "e_stopped"}))),
            ["e_stopped"]
        );
        assert_eq!(kinds(described(json!({"safety": "unstable"}))), ["halted"]);
        assert_eq!(
            kinds(described(
                json!({"safety": "running", "links": {"machine": {"health": "lost"}}})
            )),
            ["link_lost"]
        );
        assert_eq!(
            kinds(described(
                json!({"safety": "running", "tip_over_margin_m": 0.1})
            )),
            ["tip_over_margin_low"]
        );
        assert_eq!(
            kinds(described(
                json!({"safety": "running", "recording": {"state": "failed", "error": "disk full"}})
            )),
            ["recording_failed"]
        );
        assert_eq!(
            kinds(described(
                json!({"safety": "running", "unix_time_ns": now - 2_000_000_000})
            )),
            ["stale"]
        );
        let mut uncertified = described(quiet.clone());
        uncertified["stability_margin"] = json!(-2.5);
        let said = raised(&uncertified, now);
        assert_eq!(said[0].kind, "stability_uncertified");
        assert!(said[0].message.contains("250 %"), "{}", said[0].message);
        // NaN is null on the wire: no margin, no alarm; a replay shows what was.
        assert!(
            kinds(described(
                json!({"safety": "running", "tip_over_margin_m": null})
            ))
            .is_empty()
        );
        let mut replay = described(json!({"safety": "e_stopped"}));
        replay["backend"] = json!("replay");
        assert!(kinds(replay).is_empty());
    }

    #[test]
    fn an_alarm_keeps_its_start_and_acknowledgement_until_it_clears() {
        let alarms = Alarms::default();
        let estop = || {
            vec![(
                "s1".to_owned(),
                Alarm {
                    kind: "e_stopped",
                    message: "e-stopped".into(),
                },
            )]
        };
        assert_eq!(alarms.update(estop(), 1000)[0]["since_ms"], 1000);
        assert!(alarms.acknowledge("s1", "halted", "sam").is_err());
        alarms.acknowledge("s1", "e_stopped", "sam").unwrap();
        let listed = alarms.update(estop(), 2000);
        assert_eq!(listed[0]["since_ms"], 1000);
        assert_eq!(listed[0]["acknowledged_by"], "sam");
        assert!(alarms.update(Vec::new(), 3000).is_empty());
        let again = alarms.update(estop(), 4000);
        assert_eq!(again[0]["since_ms"], 4000);
        assert_eq!(again[0]["acknowledged_by"], Value::Null);
    }
}
