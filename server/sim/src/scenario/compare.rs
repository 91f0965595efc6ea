//! An attempt beside its scenario's reference run (the scripted operator's, [`super::run`]):
//! what the attempt page overlays, both runs on one time grid of [`GRID_HZ`] from their
//! start —
//!
//! - the tool's path in its vertical plane (`r = √(x² + y²)`, `z`, m) against the line
//!   through its ends, and each tick's distance from that line (the `deviation` metric's,
//!   with its bound);
//! - the progress along the task: the coordinate the task moves (the `travel` metric's
//!   signal, else the operator's axis), the time on task in it;
//! - the contact force against the desired force (an `rms_error` metric's profile), else
//!   the true contact force along the operator's axis;
//! - the joystick's stiffness on the axis a metric bounds (else z).

use super::Scenario;
use super::file::MetricKind;
use super::metrics::{Trace, distances_from_line, profile_at, tool_path};
use control_core::machine::TaskCoordinate;
use serde::Serialize;

/// The time grid's rate, Hz (the stream's rate: enough for a person's motion).
pub const GRID_HZ: f64 = 50.0;

/// An attempt and the reference run, overlaid.
#[derive(Clone, Debug, Serialize)]
pub struct Comparison {
    /// The scenario.
    pub scenario: String,
    /// How long its task runs, s.
    pub duration_s: f64,
    /// How long the attempt was driven, s.
    pub attempt_s: f64,
    /// How long the reference run ran, s.
    pub reference_s: f64,
    /// The tool's path in its vertical plane.
    pub path: PathPlot,
    /// The plots over time.
    pub plots: Vec<TimePlot>,
}

/// The tool's path in its vertical plane, `[r, z]` points (m), each run's with the line
/// through its ends (where the scenario measures the deviation from it).
#[derive(Clone, Debug, Default, Serialize)]
pub struct PathPlot {
    /// The attempt's path.
    pub attempt: Vec<[f64; 2]>,
    /// The reference run's.
    pub reference: Vec<[f64; 2]>,
    /// The line through the ends of the attempt's path over the deviation's window.
    pub attempt_line: Option<[[f64; 2]; 2]>,
    /// The reference run's.
    pub reference_line: Option<[[f64; 2]; 2]>,
}

/// One signal of both runs over the grid's times (`None`: that run has no sample there).
#[derive(Clone, Debug, Serialize)]
pub struct TimePlot {
    /// What it shows, in words.
    pub title: String,
    /// Its unit.
    pub unit: String,
    /// The trace's signal (or what it is derived from).
    pub signal: String,
    /// The grid's times, s from each run's start.
    pub t_s: Vec<f64>,
    /// The attempt's values.
    pub attempt: Vec<Option<f64>>,
    /// The reference run's.
    pub reference: Vec<Option<f64>>,
    /// What the task asks for at each time (a metric's profile), if anything.
    pub desired: Option<Vec<f64>>,
    /// A metric's upper bound on it, if any.
    pub limit: Option<f64>,
}

/// `attempt`'s trace beside `reference`'s, both runs of `scenario`.
pub fn compare(scenario: &Scenario, attempt: &Trace, reference: &Trace) -> Comparison {
    let file = &scenario.file;
    let end = |trace: &Trace| {
        trace
            .signal("t", 0.0, None)
            .ok()
            .and_then(|(t, _)| t.last().copied())
            .unwrap_or(0.0)
    };
    let (attempt_s, reference_s) = (end(attempt), end(reference));
    let steps = (attempt_s.max(reference_s) * GRID_HZ).ceil().min(1e6) as usize;
    let grid: Vec<f64> = (0..=steps).map(|k| k as f64 / GRID_HZ).collect();
    let axis = file.operator.axis.as_deref().unwrap_or("z");
    let mut plots = Vec::new();
    let deviation = file
        .metrics
        .iter()
        .find(|m| m.kind == MetricKind::Deviation);
    if let Some(m) = deviation {
        let distances = |trace: &Trace| -> Vec<(f64, f64)> {
            let Ok(path) = tool_path(m, trace) else {
                return Vec::new();
            };
            let times = trace
                .signal("t", m.from_s, m.to_s)
                .map_or(Vec::new(), |s| s.0);
            times.into_iter().zip(distances_from_line(&path)).collect()
        };
        plots.push(TimePlot {
            title: "distance from the line through the path's ends".into(),
            unit: "m".into(),
            signal: "tool".into(),
            attempt: sampled(&distances(attempt), &grid),
            reference: sampled(&distances(reference), &grid),
            t_s: grid.clone(),
            desired: None,
            limit: m.max,
        });
    }
    let travelled = file
        .metrics
        .iter()
        .find(|m| m.kind == MetricKind::Travel && m.signal.starts_with("coordinate:"))
        .map_or_else(|| format!("coordinate:{axis}"), |m| m.signal.clone());
    let progress_unit = if travelled.strip_prefix("coordinate:").is_some_and(is_angle) {
        "rad"
    } else {
        "m"
    };
    plots.push(signal_plot(
        (attempt, reference),
        &grid,
        &travelled,
        format!("progress along the task ({travelled})"),
        progress_unit,
    ));
    let tracked = file.metrics.iter().find(|m| {
        m.kind == MetricKind::RmsError && !m.profile.is_empty() && force_axis(&m.signal).is_some()
    });
    let force = tracked.map_or_else(|| format!("true_force:{axis}"), |m| m.signal.clone());
    let force_unit = match force_axis(&force) {
        Some(c) if is_angle(c) => "N·m",
        _ => "N",
    };
    let mut force_plot = signal_plot(
        (attempt, reference),
        &grid,
        &force,
        if tracked.is_some() {
            format!("contact force against the desired force ({force})")
        } else {
            format!("contact force ({force})")
        },
        force_unit,
    );
    force_plot.desired = tracked.map(|m| grid.iter().map(|t| profile_at(&m.profile, *t)).collect());
    plots.push(force_plot);
    let stiffness = file
        .metrics
        .iter()
        .find(|m| m.signal.starts_with("stiffness:"))
        .map_or_else(|| "stiffness:z".to_owned(), |m| m.signal.clone());
    plots.push(signal_plot(
        (attempt, reference),
        &grid,
        &stiffness,
        format!("joystick stiffness ({stiffness})"),
        "N/m",
    ));
    let plane = |trace: &Trace| -> (Vec<[f64; 2]>, Option<[[f64; 2]; 2]>) {
        let whole = plane_path(trace, 0.0, None);
        let line = deviation.and_then(|m| {
            let window = plane_path(trace, m.from_s, m.to_s);
            Some([*window.first()?, *window.last()?])
        });
        (thinned(whole, file.control_rate_hz), line)
    };
    let (attempt_path, attempt_line) = plane(attempt);
    let (reference_path, reference_line) = plane(reference);
    Comparison {
        scenario: file.name.clone(),
        duration_s: file.duration_s,
        attempt_s,
        reference_s,
        path: PathPlot {
            attempt: attempt_path,
            reference: reference_path,
            attempt_line,
            reference_line,
        },
        plots,
    }
}

/// The plot of `signal` in both traces over `grid`.
fn signal_plot(
    (attempt, reference): (&Trace, &Trace),
    grid: &[f64],
    signal: &str,
    title: String,
    unit: &str,
) -> TimePlot {
    let points = |trace: &Trace| -> Vec<(f64, f64)> {
        trace
            .signal(signal, 0.0, None)
            .map_or(Vec::new(), |(t, v)| t.into_iter().zip(v).collect())
    };
    TimePlot {
        title,
        unit: unit.to_owned(),
        signal: signal.to_owned(),
        t_s: grid.to_vec(),
        attempt: sampled(&points(attempt), grid),
        reference: sampled(&points(reference), grid),
        desired: None,
        limit: None,
    }
}

/// `points` (time order) at each time of `grid`: the last sample at or before it, within
/// one grid step (`None` before the first, after the last, or where it is not finite).
fn sampled(points: &[(f64, f64)], grid: &[f64]) -> Vec<Option<f64>> {
    let step = 1.0 / GRID_HZ;
    let mut next = 0;
    grid.iter()
        .map(|&t| {
            while next < points.len() && points[next].0 <= t + 1e-9 {
                next += 1;
            }
            let (at, value) = *points.get(next.checked_sub(1)?)?;
            (t - at <= step && value.is_finite()).then_some(value)
        })
        .collect()
}

/// The tool's path `[r, z]` (m) within `[from_s, to_s]`.
fn plane_path(trace: &Trace, from_s: f64, to_s: Option<f64>) -> Vec<[f64; 2]> {
    let column = |name: &str| trace.signal(name, from_s, to_s).map_or(Vec::new(), |s| s.1);
    let (x, y, z) = (column("tool:x"), column("tool:y"), column("tool:z"));
    x.iter()
        .zip(&y)
        .zip(&z)
        .filter(|((x, y), z)| x.is_finite() && y.is_finite() && z.is_finite())
        .map(|((x, y), z)| [x.hypot(*y), *z])
        .collect()
}

/// The coordinate a force signal (`true_force:<c>`, `force:<c>`) is along.
fn force_axis(signal: &str) -> Option<&str> {
    signal
        .strip_prefix("true_force:")
        .or_else(|| signal.strip_prefix("force:"))
}

/// An operator coordinate that is an angle (its force a torque).
fn is_angle(coordinate: &str) -> bool {
    TaskCoordinate::from_name(coordinate).is_some_and(|c| !c.is_linear())
}

/// A path of ticks at `rate_hz` thinned to [`GRID_HZ`] (its last point kept): enough to
/// draw it.
fn thinned(path: Vec<[f64; 2]>, rate_hz: f64) -> Vec<[f64; 2]> {
    let every = (rate_hz / GRID_HZ).round().max(1.0) as usize;
    let last = path.last().copied();
    let mut kept: Vec<[f64; 2]> = path.into_iter().step_by(every).collect();
    if let Some(last) = last
        && kept.last() != Some(&last)
    {
        kept.push(last);
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{RunOptions, run};

    #[test]
    fn a_run_compared_with_itself_overlays_exactly_and_shows_the_line_and_the_desired_force() {
        let options = RunOptions {
            keep_trace: true,
            ..RunOptions::default()
        };
        let line = super::super::load("line-up").expect("built-in");
        let reference = run(&line, &options).expect("runs");
        let trace = reference.trace.as_ref().expect("kept");
        let c = compare(&line, trace, trace);
        assert!((c.attempt_s - line.file.duration_s).abs() < 2e-3);
        assert!(
            c.path.attempt.len() > 200 && c.path.attempt.len() < 300,
            "thinned to 50 Hz"
        );
        // Up the line: the path climbs about as far as the run's travel metric says.
        let climb = c.path.attempt.last().expect("path")[1] - c.path.attempt[0][1];
        let travel = reference
            .metrics
            .iter()
            .find(|m| m.name == "travel_m")
            .expect("travel");
        assert!(
            (climb - travel.value).abs() < 0.01,
            "{climb} vs {}",
            travel.value
        );
        let distance = &c.plots[0];
        assert_eq!(distance.signal, "tool");
        assert_eq!(distance.limit, Some(0.04));
        let largest = distance
            .attempt
            .iter()
            .flatten()
            .fold(0.0_f64, |a, b| a.max(*b));
        let deviation = reference
            .metrics
            .iter()
            .find(|m| m.name == "deviation_from_line_m")
            .expect("deviation");
        // Sampled at 50 Hz, the largest distance is at most the metric's (every tick's).
        assert!(largest <= deviation.value + 1e-12 && largest > 0.5 * deviation.value);
        for plot in &c.plots {
            assert_eq!(plot.t_s.len(), plot.attempt.len());
            assert!(plot.attempt.iter().filter(|v| v.is_some()).count() > 200);
        }
        assert_eq!(c.plots[1].signal, "coordinate:z");
        assert!(c.plots[2].desired.is_none());
        // Beside another run (a seed's other sensor noise), each keeps its own.
        let other = run(
            &line,
            &RunOptions {
                seed: Some(line.file.seed + 1),
                ..options.clone()
            },
        )
        .expect("runs");
        let c = compare(&line, other.trace.as_ref().expect("kept"), trace);
        let stiffness = &c.plots[3];
        assert_eq!(stiffness.signal, "stiffness:x");
        assert_eq!(
            stiffness.reference,
            compare(&line, trace, trace).plots[3].reference
        );
        assert_ne!(stiffness.attempt, stiffness.reference);

        let rock = super::super::load("rock-tracking-reflection").expect("built-in");
        let tracked = run(&rock, &options).expect("runs");
        let trace = tracked.trace.as_ref().expect("kept");
        let c = compare(&rock, trace, trace);
        assert!(c.path.attempt_line.is_none(), "no deviation metric");
        let force = c
            .plots
            .iter()
            .find(|p| p.signal == "true_force:z")
            .expect("the force plot");
        let desired = force.desired.as_ref().expect("the rms_error profile");
        // The profile at 7 s: halfway from −8 to −15 kN.
        let at = (7.0 * GRID_HZ) as usize;
        assert!((force.t_s[at] - 7.0).abs() < 1e-12);
        assert!((desired[at] + 11_500.0).abs() < 1e-6, "{}", desired[at]);
    }

    #[test]
    fn sampling_takes_the_last_sample_at_or_before_each_time_and_nothing_past_the_end() {
        let points = [(0.001, 1.0), (0.021, 2.0), (0.041, f64::NAN), (0.061, 4.0)];
        let grid: Vec<f64> = (0..6).map(|k| k as f64 / GRID_HZ).collect();
        assert_eq!(
            sampled(&points, &grid),
            vec![None, Some(1.0), Some(2.0), None, Some(4.0), None]
        );
    }
}
