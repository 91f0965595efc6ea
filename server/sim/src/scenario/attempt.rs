//! A scenario attempted by a person: the scenario's own metrics, computed by the same code as
//! the scripted run's ([`metrics::evaluate`]), from the ticks the trainee drove and the
//! machine's events. [`Attempt::tick`] takes each control tick as a [`TickRecord`] (from the
//! attempt's start), [`Attempt::event`] what the machine did, and [`Attempt::score`] gives
//! the metrics over what has been driven so far (the progress while it runs, the score at
//! its end).
//!
//! What is not scored live: identification metrics (they identify the machine from the
//! whole run's excitation, not a trainee's driving; [`Attempt::unscored`] names them).

use super::Scenario;
use super::file::{MetricFile, MetricKind};
use super::metrics::{self, EventRecord, MetricResult, Trace};
use super::tick::{Labels, TickRecord};

/// One attempt at a scenario, scored by its metrics.
pub struct Attempt {
    name: String,
    duration_s: f64,
    metrics: Vec<MetricFile>,
    trace: Trace,
    events: Vec<EventRecord>,
    row: Vec<f64>,
    elapsed_s: f64,
}

impl Attempt {
    /// An attempt at `scenario` on an arm of `N` joints whose coordinates `labels` names
    /// (as the scripted run labels them).
    pub fn new<const N: usize>(scenario: &Scenario, labels: &Labels<'_>) -> Self {
        let file = &scenario.file;
        let mut trace = Trace::new(TickRecord::<N>::column_names(labels));
        let rows = (file.duration_s * file.control_rate_hz).ceil();
        if rows.is_finite() && rows > 0.0 {
            trace.reserve_rows(rows as usize + 1);
        }
        Self {
            name: file.name.clone(),
            duration_s: file.duration_s,
            metrics: file.metrics.clone(),
            trace,
            events: Vec::new(),
            row: Vec::new(),
            elapsed_s: 0.0,
        }
    }

    /// The scenario's name.
    pub fn scenario(&self) -> &str {
        &self.name
    }

    /// How long the scenario's task runs, s.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// How far it has been driven, s (the last tick's end).
    pub fn elapsed_s(&self) -> f64 {
        self.elapsed_s
    }

    /// The task's time is up.
    pub fn is_over(&self) -> bool {
        self.elapsed_s >= self.duration_s - 1e-9
    }

    /// One control tick, `record.t_s` its end in seconds since the attempt began (ticks in
    /// time order; those after the task's end are not kept).
    pub fn tick<const N: usize>(&mut self, record: &TickRecord<N>, labels: &Labels<'_>) {
        if self.is_over() || !record.t_s.is_finite() {
            return;
        }
        record.flatten(labels, &mut self.row);
        self.trace.push(&self.row);
        self.elapsed_s = record.t_s;
    }

    /// Something the machine did at `t_s` (seconds since the attempt began): its kind as the
    /// events metrics count it (`tip_over`, `end_stop`, `grabbed`, …) and in words.
    pub fn event(&mut self, t_s: f64, kind: &str, detail: String) {
        self.events.push(EventRecord {
            t_s,
            kind: kind.to_owned(),
            detail,
        });
    }

    /// A signal over the attempt so far, `(t s, values)` (`None`: no such signal, or no
    /// tick yet).
    pub fn signal(&self, name: &str) -> Option<(Vec<f64>, Vec<f64>)> {
        self.trace.signal(name, 0.0, None).ok()
    }

    /// The trace of every tick driven so far (the attempt page's, beside the reference
    /// run's: [`super::compare::compare`]).
    pub fn trace(&self) -> &Trace {
        &self.trace
    }

    /// The trace's column names.
    pub fn signals(&self) -> &[String] {
        self.trace.names()
    }

    /// The events so far, oldest first.
    pub fn events(&self) -> &[EventRecord] {
        &self.events
    }

    /// The metrics not scored live (identification).
    pub fn unscored(&self) -> Vec<&str> {
        self.metrics
            .iter()
            .filter(|m| !scored_live(m))
            .map(|m| m.name.as_str())
            .collect()
    }

    /// Every metric scored live over what has been driven so far, in the scenario's order:
    /// a metric whose window has not been driven (yet) has no value and has not passed.
    pub fn score(&self) -> Vec<MetricResult> {
        self.metrics
            .iter()
            .filter(|m| scored_live(m))
            .map(|m| {
                metrics::evaluate(m, &self.trace, &self.events, self.elapsed_s)
                    .unwrap_or_else(|_| MetricResult::unmeasured(m))
            })
            .collect()
    }
}

/// Identification metrics need the whole run's identification, not a trainee's driving.
fn scored_live(m: &MetricFile) -> bool {
    m.kind != MetricKind::Identification
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_attempt_is_scored_by_the_scenario_s_own_metrics_as_it_is_driven() {
        let scenario = super::super::load("line-up").expect("built-in");
        let names = ["r", "theta", "z", "bucket_angle"];
        let labels = Labels {
            coordinates: &names,
            targets: &names,
        };
        let mut attempt = Attempt::new::<4>(&scenario, &labels);
        assert!(attempt.unscored().is_empty());
        let before = attempt.score();
        assert_eq!(before.len(), scenario.file.metrics.len());
        assert!(before.iter().all(|m| !m.passed && m.value.is_nan()));
        let dt = 1.0 / scenario.file.control_rate_hz;
        let mut record = TickRecord::<4>::blank();
        let mut tick = 0u32;
        while !attempt.is_over() {
            tick += 1;
            record.t_s = f64::from(tick) * dt;
            // Up the line at 0.4 m/s, nothing touched.
            record.coordinates = [6.0, 0.0, 0.4 * record.t_s, 0.0];
            record.target = record.coordinates;
            record.true_force = [0.0; 4];
            record.force = [0.0; 4];
            record.stiffness = [300.0; 6];
            attempt.tick(&record, &labels);
        }
        assert!((attempt.elapsed_s() - scenario.file.duration_s).abs() < dt);
        let rows = tick;
        record.t_s += dt;
        attempt.tick(&record, &labels);
        assert_eq!(tick, rows, "no tick is kept after the task's end");
        let after = attempt.score();
        let by_name = |name: &str| after.iter().find(|m| m.name == name);
        // A straight line up, never back: no deviation from it and no run back.
        for m in &scenario.file.metrics {
            let result = by_name(&m.name).expect("scored");
            if m.kind == MetricKind::RunBack {
                assert_eq!(result.value, 0.0, "{}", m.name);
            }
        }
        assert!(after.iter().any(|m| m.value.is_finite()));
    }
}
