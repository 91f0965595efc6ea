//! Curricula: an ordered list of built-in scenarios, each passed by an attempt that drove
//! the scenario's whole time with at least its share of the metrics within their bounds
//! (`pass_score`, all of them by default). Assigned to a trainee, a curriculum unlocks its
//! next scenario once the one before is passed: a scenario session for that trainee at a
//! scenario still locked is refused. A trainee is *stuck* after [`STUCK_AFTER`] attempts at
//! the current scenario without a pass.

use crate::catalog::{AttemptRecord, Catalog, CatalogError};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

/// Attempts at the current scenario without a pass that make a trainee stuck.
pub const STUCK_AFTER: usize = 3;

/// The most steps a curriculum has.
const MAX_STEPS: usize = 64;

/// A curriculum as written (`PUT /api/curricula/{name}`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Curriculum {
    /// What it teaches, in words.
    pub title: String,
    /// Its scenarios, in the order they are taken.
    pub steps: Vec<Step>,
}

/// One scenario of a curriculum and what passes it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Step {
    /// A built-in scenario.
    pub scenario: String,
    /// The share of its metrics a completed attempt must pass, in (0, 1] (default 1: all).
    #[serde(default = "every_metric")]
    pub pass_score: f64,
}

fn every_metric() -> f64 {
    1.0
}

impl Curriculum {
    /// Why it is not a curriculum, if it is not: no steps or too many, a scenario that is
    /// not built in or twice, a pass score outside (0, 1].
    pub fn check(&self) -> Result<(), String> {
        if self.steps.is_empty() || self.steps.len() > MAX_STEPS {
            return Err(format!("steps: 1 to {MAX_STEPS} scenarios"));
        }
        for (i, step) in self.steps.iter().enumerate() {
            if !hydrotwin_sim::scenario::BUILTIN
                .iter()
                .any(|(n, _)| *n == step.scenario)
            {
                return Err(format!(
                    "steps[{i}].scenario: {:?} is not a built-in scenario",
                    step.scenario
                ));
            }
            if self.steps[..i].iter().any(|s| s.scenario == step.scenario) {
                return Err(format!(
                    "steps[{i}].scenario: {:?} is already a step",
                    step.scenario
                ));
            }
            if !(step.pass_score > 0.0 && step.pass_score <= 1.0) {
                return Err(format!(
                    "steps[{i}].pass_score: {} is not in (0, 1]",
                    step.pass_score
                ));
            }
        }
        Ok(())
    }

    /// Where a trainee with these `attempts` stands: each step passed, current or locked,
    /// with its attempts and best score; the current step's index (`None`: all passed); and
    /// whether they are stuck.
    pub fn progress(&self, attempts: &[AttemptRecord]) -> Value {
        let passes = |step: &Step, a: &AttemptRecord| {
            a.scenario == step.scenario && a.completed && a.score() >= step.pass_score - 1e-9
        };
        let current = self
            .steps
            .iter()
            .position(|s| !attempts.iter().any(|a| passes(s, a)));
        let steps: Vec<Value> = self
            .steps
            .iter()
            .enumerate()
            .map(|(i, step)| {
                let at: Vec<&AttemptRecord> = attempts
                    .iter()
                    .filter(|a| a.scenario == step.scenario)
                    .collect();
                let state = match current {
                    Some(c) if i == c => "current",
                    Some(c) if i > c => "locked",
                    _ => "passed",
                };
                json!({
                    "scenario": step.scenario,
                    "pass_score": step.pass_score,
                    "state": state,
                    "attempts": at.len(),
                    "best_score": at.iter().map(|a| a.score()).reduce(f64::max),
                })
            })
            .collect();
        let stuck = current.is_some_and(|c| {
            attempts
                .iter()
                .filter(|a| a.scenario == self.steps[c].scenario)
                .count()
                >= STUCK_AFTER
        });
        json!({
            "title": self.title,
            "steps": steps,
            "current": current,
            "next": current.map(|c| &self.steps[c].scenario),
            "done": current.is_none(),
            "stuck": stuck,
        })
    }

    /// The index of `scenario` among the steps, if it is one.
    fn step_of(&self, scenario: &str) -> Option<usize> {
        self.steps.iter().position(|s| s.scenario == scenario)
    }
}

/// The curriculum named `name`, if the catalog has it.
pub fn curriculum(catalog: &Catalog, name: &str) -> Result<Option<Curriculum>, CatalogError> {
    Ok(catalog
        .curricula()?
        .into_iter()
        .find(|(n, _, _)| n == name)
        .and_then(|(_, title, steps)| {
            Some(Curriculum {
                title,
                steps: serde_json::from_value(steps).ok()?,
            })
        }))
}

/// The trainee's curriculum and where they stand in it (`None`: none assigned).
pub fn standing(
    catalog: &Catalog,
    trainee: &str,
) -> Result<Option<(String, Curriculum, Value)>, CatalogError> {
    let Some(name) = catalog.assignment(trainee)? else {
        return Ok(None);
    };
    let Some(c) = curriculum(catalog, &name)? else {
        return Ok(None);
    };
    let progress = c.progress(&catalog.attempts_of(trainee)?);
    Ok(Some((name, c, progress)))
}

/// Why `trainee` may not attempt `scenario` yet: a step of their curriculum after the one
/// they are at. `None`: they may (no curriculum, a scenario outside it, or unlocked).
pub fn locked(
    catalog: &Catalog,
    trainee: &str,
    scenario: &str,
) -> Result<Option<String>, CatalogError> {
    let Some((name, c, progress)) = standing(catalog, trainee)? else {
        return Ok(None);
    };
    let (Some(step), Some(current)) = (c.step_of(scenario), progress["current"].as_u64()) else {
        return Ok(None);
    };
    Ok((step as u64 > current).then(|| {
        format!(
            "{scenario} is locked for {trainee} in curriculum {name}: pass {} first",
            c.steps[current as usize].scenario
        )
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn attempt(scenario: &str, passed: usize, of: usize, completed: bool) -> AttemptRecord {
        let metrics: serde_json::Map<String, Value> = (0..of)
            .map(|k| (format!("m{k}"), json!({"passed": k < passed})))
            .collect();
        AttemptRecord {
            id: 1,
            server: String::new(),
            session: String::new(),
            trainee: Some("t".into()),
            scenario: scenario.into(),
            started_ms: 0,
            ended_ms: 0,
            elapsed_s: 5.0,
            completed,
            passed: completed && passed == of,
            metrics: Value::Object(metrics),
            incidents: json!([]),
            recording: None,
            setup: Value::Null,
            input_bytes: 0,
            ended: "time_up".into(),
            notes: json!([]),
        }
    }

    fn course() -> Curriculum {
        Curriculum {
            title: "lines".into(),
            steps: vec![
                Step {
                    scenario: "line-up".into(),
                    pass_score: 1.0,
                },
                Step {
                    scenario: "line-down".into(),
                    pass_score: 0.5,
                },
                Step {
                    scenario: "line-in".into(),
                    pass_score: 1.0,
                },
            ],
        }
    }

    #[test]
    fn each_step_unlocks_the_next_once_passed() {
        let c = course();
        assert_eq!(c.check(), Ok(()));
        let fresh = c.progress(&[]);
        assert_eq!(fresh["current"], 0);
        assert_eq!(fresh["steps"][1]["state"], "locked");
        // A failed and an unfinished attempt do not pass; a full one does.
        let tried = [
            attempt("line-up", 3, 4, true),
            attempt("line-up", 4, 4, false),
        ];
        assert_eq!(c.progress(&tried)["current"], 0);
        let passed = [
            attempt("line-up", 4, 4, true),
            attempt("line-down", 1, 2, true),
        ];
        let p = c.progress(&passed);
        assert_eq!(p["current"], 2, "line-down passes at half its metrics");
        assert_eq!(p["next"], "line-in");
        assert_eq!(p["steps"][0]["state"], "passed");
        assert_eq!(p["steps"][2]["state"], "current");
        assert_eq!(p["stuck"], false);
        let stuck: Vec<_> = (0..STUCK_AFTER)
            .map(|_| attempt("line-up", 1, 4, true))
            .collect();
        assert_eq!(c.progress(&stuck)["stuck"], true);
    }

    #[test]
    fn a_bad_curriculum_is_refused_by_its_field() {
        let mut c = course();
        c.steps[1].scenario = "line-sideways".into();
        assert!(c.check().unwrap_err().starts_with("steps[1].scenario"));
        let mut c = course();
        c.steps[2].scenario = "line-up".into();
        assert!(c.check().unwrap_err().contains("already"));
        let mut c = course();
        c.steps[0].pass_score = 0.0;
        assert!(c.check().unwrap_err().starts_with("steps[0].pass_score"));
        c.steps.clear();
        assert!(c.check().is_err());
    }
}
