//! A trainee's record at each scenario, from their kept attempts (oldest first): the
//! attempts, the passes, the best and the latest, the scores over time and the trend. The
//! trainee's API (`GET /api/trainees/{name}`) and their report show the same.

use crate::catalog::AttemptRecord;
use serde::Serialize;

/// An attempt in brief.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Brief {
    /// Its catalog id.
    pub attempt: i64,
    /// The share of its metrics passed.
    pub score: f64,
    /// Completed with every metric passed.
    pub passed: bool,
    /// When it began, ms since the Unix epoch.
    pub started_ms: i64,
}

impl Brief {
    fn of(a: &AttemptRecord) -> Self {
        Self {
            attempt: a.id,
            score: a.score(),
            passed: a.passed,
            started_ms: a.started_ms,
        }
    }
}

/// A trainee's record at one scenario.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ScenarioRecord {
    /// The scenario.
    #[serde(skip)]
    pub scenario: String,
    /// Attempts at it.
    pub attempts: usize,
    /// Of them, passed.
    pub passed: usize,
    /// The best: the highest score, the latest of equals.
    pub best: Option<Brief>,
    /// The latest.
    pub latest: Option<Brief>,
    /// How the scores move ([`trend`]).
    pub trend: &'static str,
    /// `[started_ms, score]` of each attempt, oldest first.
    pub scores: Vec<(i64, f64)>,
}

/// The record at each scenario of `attempts` (oldest first), by the scenario's name.
pub fn by_scenario(attempts: &[AttemptRecord]) -> Vec<ScenarioRecord> {
    let mut scenarios: std::collections::BTreeMap<&str, Vec<&AttemptRecord>> =
        std::collections::BTreeMap::new();
    for a in attempts {
        scenarios.entry(&a.scenario).or_default().push(a);
    }
    scenarios
        .into_iter()
        .map(|(scenario, tried)| {
            let scores: Vec<f64> = tried.iter().map(|a| a.score()).collect();
            ScenarioRecord {
                scenario: scenario.to_owned(),
                attempts: tried.len(),
                passed: tried.iter().filter(|a| a.passed).count(),
                // `max_by` keeps the last of equals: the latest.
                best: tried
                    .iter()
                    .max_by(|a, b| a.score().total_cmp(&b.score()))
                    .map(|a| Brief::of(a)),
                latest: tried.last().map(|a| Brief::of(a)),
                trend: trend(&scores),
                scores: tried.iter().map(|a| (a.started_ms, a.score())).collect(),
            }
        })
        .collect()
}

/// How a trainee's scores at a scenario move: the mean of the latest (up to three) against
/// the mean of the three before them; `new` with fewer than two attempts.
pub fn trend(scores: &[f64]) -> &'static str {
    if scores.len() < 2 {
        return "new";
    }
    let latest = scores.len().div_ceil(2).min(3);
    let (before, after) = scores.split_at(scores.len() - latest);
    let before = &before[before.len().saturating_sub(3)..];
    let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len().max(1) as f64;
    match mean(after) - mean(before) {
        d if d > 0.05 => "improving",
        d if d < -0.05 => "declining",
        _ => "steady",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_trend_compares_the_latest_scores_with_those_before() {
        assert_eq!(trend(&[]), "new");
        assert_eq!(trend(&[0.5]), "new");
        assert_eq!(trend(&[0.2, 0.8]), "improving");
        assert_eq!(trend(&[0.8, 0.2]), "declining");
        assert_eq!(trend(&[0.5, 0.52]), "steady");
        // The latest three against the three before them; older ones do not count.
        assert_eq!(trend(&[1.0, 0.1, 0.1, 0.1, 0.6, 0.6, 0.6]), "improving");
    }

    #[test]
    fn each_scenario_s_record_holds_its_attempts_best_latest_and_trend() {
        let attempt = |id: i64, scenario: &str, passed: usize| AttemptRecord {
            id,
            server: "s".into(),
            session: "s1".into(),
            trainee: Some("tina".into()),
            scenario: scenario.into(),
            started_ms: id * 1000,
            ended_ms: id * 1000 + 500,
            elapsed_s: 5.0,
            completed: true,
            passed: passed == 2,
            metrics: serde_json::json!({
                "a": {"passed": passed >= 1},
                "b": {"passed": passed >= 2},
            }),
            incidents: serde_json::json!([]),
            recording: None,
            setup: serde_json::Value::Null,
            input_bytes: 0,
            ended: "time_up".into(),
            notes: serde_json::json!([]),
        };
        let attempts = [
            attempt(1, "line-up", 2),
            attempt(2, "step-boom", 0),
            attempt(3, "line-up", 1),
            attempt(4, "line-up", 2),
        ];
        let records = by_scenario(&attempts);
        let names: Vec<&str> = records.iter().map(|r| r.scenario.as_str()).collect();
        assert_eq!(names, ["line-up", "step-boom"]);
        let line = &records[0];
        assert_eq!((line.attempts, line.passed), (3, 2));
        assert_eq!(
            line.best.as_ref().map(|b| b.attempt),
            Some(4),
            "the latest of equals"
        );
        assert_eq!(line.latest.as_ref().map(|b| b.attempt), Some(4));
        assert_eq!(line.scores, vec![(1000, 1.0), (3000, 0.5), (4000, 1.0)]);
        assert_eq!(records[1].best.as_ref().map(|b| b.score), Some(0.0));
        assert_eq!(records[1].trend, "new");
    }
}
