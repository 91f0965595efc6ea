//! A scenario run's front: its file checked field by field ([`check`]), and [`run`], which
//! chooses the machine's free-motion model and task space and hands the run to
//! `simulate.rs`.

#![allow(
    clippy::needless_range_loop,
    reason = "joints, coordinates and axes are indexed together"
)]

use super::build::fault;
use super::file::{OperatorFile, OperatorKind, ScenarioFile};
use super::metrics;
use super::simulate::{Run, RunOptions, RunResult, Setup};
use super::tick::Labels;
use super::{Scenario, ScenarioError};
use crate::identify::LoadModelChoice;
use control_core::arm::{ArmJob, ArmKind};
use control_core::controller::{Approach2, ControlMode};
use control_core::dynamics::FreeMotion;
use control_core::machine::{Arm, JOYSTICK_AXES, Machine};

/// Checks what serde cannot: names, ranges and indices. `Err((field, reason))`.
pub(super) fn check(file: &ScenarioFile) -> Result<(), (String, String)> {
    let bad = |field: &str, reason: String| Err((field.to_owned(), reason));
    if !(file.duration_s.is_finite() && file.duration_s > 0.0 && file.duration_s <= 3600.0) {
        return bad(
            "duration_s",
            format!("{} is not in (0, 3600] s", file.duration_s),
        );
    }
    if !(file.control_rate_hz.is_finite() && (10.0..=10_000.0).contains(&file.control_rate_hz)) {
        return bad(
            "control_rate_hz",
            format!("{} is not in [10, 10000] Hz", file.control_rate_hz),
        );
    }
    if file.hold_at_contact && file.mode != ControlMode::Rate {
        return bad(
            "hold_at_contact",
            "the hold at contact is rate control's anti-windup: it needs `mode = \"rate\"`"
                .to_string(),
        );
    }
    if let Err(why) = LoadModelChoice::parse(&file.load_model) {
        return bad("load_model", why);
    }
    if file
        .force_gain
        .is_some_and(|k| !(k.is_finite() && k >= 0.0))
    {
        return bad("force_gain", "must be a finite K_f ≥ 0".into());
    }
    if !matches!(file.approach, 1 | 2) {
        return bad("approach", format!("{}: expected 1 or 2", file.approach));
    }
    if let Some(q) = &file.start_joints_deg
        && q.iter().any(|v| !v.is_finite())
    {
        return bad("start_joints_deg", "every angle must be finite".into());
    }
    let e = &file.environment;
    if e.soil_stiffness_n_per_m
        .is_some_and(|k| !(k.is_finite() && k > 0.0))
    {
        return bad(
            "environment.soil_stiffness_n_per_m",
            "must be positive".into(),
        );
    }
    for (i, r) in e.rocks.iter().enumerate() {
        if !(r.radius_m.is_finite() && r.radius_m > 0.0)
            || r.centre_m.iter().any(|v| !v.is_finite())
            || r.stiffness_n_per_m
                .is_some_and(|k| !(k.is_finite() && k > 0.0))
        {
            return bad(
                &format!("environment.rocks[{i}]"),
                "needs a finite centre and a positive radius".into(),
            );
        }
    }
    for (i, t) in e.trees.iter().enumerate() {
        let ok = t.diameter_m.is_finite()
            && t.diameter_m > 0.0
            && t.height_m.is_finite()
            && t.height_m > 0.0
            && t.base_m.iter().all(|v| v.is_finite());
        if !ok {
            return bad(
                &format!("environment.trees[{i}]"),
                "needs a finite base and a positive diameter and height".into(),
            );
        }
    }
    for (i, l) in e.loads.iter().enumerate() {
        let ok = l.mass_kg.is_finite()
            && l.mass_kg > 0.0
            && l.sling_m.is_finite()
            && l.sling_m > 0.0
            && l.position_m.iter().all(|v| v.is_finite())
            && l.sling_stiffness_n_per_m
                .is_none_or(|k| k.is_finite() && k > 0.0);
        if !ok {
            return bad(
                &format!("environment.loads[{i}]"),
                "needs a finite position and a positive mass, sling length and stiffness".into(),
            );
        }
    }
    if e.payload_kg
        .is_some_and(|m| !(m.is_finite() && (0.0..=50_000.0).contains(&m)))
    {
        return bad(
            "environment.payload_kg",
            "must be a mass in [0, 50000] kg".into(),
        );
    }
    check_operator(&file.operator).map_err(|(f, r)| (format!("operator.{f}"), r))?;
    for (i, a) in file.actions.iter().enumerate() {
        if !a.t_s.is_finite() {
            return bad(&format!("actions[{i}].t_s"), "must be finite".into());
        }
    }
    for (i, f) in file.faults.iter().enumerate() {
        fault(f, usize::MAX).map_err(|reason| (format!("faults[{i}]"), reason))?;
    }
    for (i, m) in file.metrics.iter().enumerate() {
        metrics::check(m).map_err(|reason| (format!("metrics[{i}]"), reason))?;
    }
    Ok(())
}

fn check_operator(o: &OperatorFile) -> Result<(), (String, String)> {
    let bad = |field: &str, reason: &str| Err((field.to_owned(), reason.to_owned()));
    match o.kind {
        OperatorKind::Script => {
            if o.keyframes.is_empty() {
                return bad("keyframes", "a script needs keyframes");
            }
            if o.keyframes
                .windows(2)
                .any(|w| w[1].t_s.partial_cmp(&w[0].t_s) != Some(std::cmp::Ordering::Greater))
            {
                return bad("keyframes", "times must increase");
            }
            if o.keyframes
                .iter()
                .any(|k| k.force.iter().any(|f| !f.is_finite()))
            {
                return bad("keyframes", "forces must be finite");
            }
        }
        OperatorKind::Trainee => check_trainee(o)?,
        OperatorKind::Setpoints => {
            if o.steps
                .iter()
                .any(|s| !(s.t_s.is_finite() && s.delta_deg.is_finite()))
            {
                return bad("steps", "times and steps must be finite");
            }
        }
        OperatorKind::Random => {
            if o.amplitude_deg.is_empty()
                || o.amplitude_deg
                    .iter()
                    .any(|a| !(a.is_finite() && *a >= 0.0))
            {
                return bad("amplitude_deg", "one amplitude ≥ 0 per joint");
            }
            if !o.period_s.is_some_and(|p| p.is_finite() && p > 0.0) {
                return bad("period_s", "a positive slowest period");
            }
            if o.ramp_s.is_some_and(|r| !(r.is_finite() && r > 0.0)) {
                return bad("ramp_s", "a positive ramp time");
            }
            if o.sweep_deg_per_s
                .iter()
                .any(|w| !(w.is_finite() && *w >= 0.0))
            {
                return bad("sweep_deg_per_s", "one sweep rate ≥ 0 per joint");
            }
            if !o.sweep_deg_per_s.is_empty()
                && !o
                    .sweep_half_period_s
                    .is_some_and(|h| h.is_finite() && h > 0.0)
            {
                return bad(
                    "sweep_half_period_s",
                    "a positive time for each way of the sweep",
                );
            }
        }
    }
    Ok(())
}

/// The trainee's fields: the axis it pushes, what it tracks, its reference, gain or grip,
/// largest push and the human factors, each within what a person does.
fn check_trainee(o: &OperatorFile) -> Result<(), (String, String)> {
    let bad = |field: &str, reason: &str| Err((field.to_owned(), reason.to_owned()));
    let axis = o.axis.as_deref().unwrap_or_default();
    if !JOYSTICK_AXES.contains(&axis) {
        return bad("axis", "the trainee's joystick axis: x, y, z, rx, ry or rz");
    }
    let track = o.track.as_deref().unwrap_or_default();
    if !(track.starts_with("force:") || track.starts_with("coordinate:")) {
        return bad("track", "`force:<coordinate>` or `coordinate:<coordinate>`");
    }
    if o.profile.is_empty()
        || o.profile
            .windows(2)
            .any(|w| w[1][0].partial_cmp(&w[0][0]) != Some(std::cmp::Ordering::Greater))
    {
        return bad(
            "profile",
            "a reference [[t_s, value], …] with increasing times",
        );
    }
    if o.grip_stiffness_n_per_mm.is_none() && !o.gain.is_some_and(f64::is_finite) {
        return bad("gain", "the trainee needs a finite gain (or a grip)");
    }
    if let Some(grip) = o.grip_stiffness_n_per_mm {
        if !(grip.is_finite() && grip > 0.0) {
            return bad("grip_stiffness_n_per_mm", "a grip stiffness > 0 N/mm");
        }
        if !["x", "y", "z"].contains(&axis) {
            return bad(
                "grip_stiffness_n_per_mm",
                "a grip on a translation axis: x, y or z",
            );
        }
        for (field, value) in [("reach_mm", o.reach_mm), ("reach_gain_mm", o.reach_gain_mm)] {
            if !value.is_some_and(|v| v.is_finite() && v >= 0.0) {
                return bad(field, "the grip's reach, ≥ 0 mm");
            }
        }
    }
    if !o.max_force_n.is_some_and(|f| f.is_finite() && f > 0.0) {
        return bad("max_force_n", "the trainee needs a positive largest push");
    }
    if o.delay_s
        .is_some_and(|d| !(d.is_finite() && (0.0..=2.0).contains(&d)))
    {
        return bad("delay_s", "a delay in [0, 2] s");
    }
    if o.perception_s
        .is_some_and(|t| !(t.is_finite() && (0.0..=5.0).contains(&t)))
    {
        return bad("perception_s", "a time constant in [0, 5] s");
    }
    if o.tolerance.is_some_and(|t| !(t.is_finite() && t >= 0.0)) {
        return bad("tolerance", "a tolerance ≥ 0");
    }
    if o.lead_s
        .is_some_and(|t| !(t.is_finite() && (0.0..=2.0).contains(&t)))
    {
        return bad("lead_s", "a lead in [0, 2] s");
    }
    if o.deadband_push_n
        .is_some_and(|f| !(f.is_finite() && f >= 0.0))
    {
        return bad("deadband_push_n", "a push ≥ 0 N");
    }
    Ok(())
}

/// Runs a scenario to its end.
pub fn run(scenario: &Scenario, options: &RunOptions) -> Result<RunResult, ScenarioError> {
    let machine = scenario.machine(options.machine.as_deref())?;
    let file = &scenario.file;
    let choice = free_motion(file, options)?;
    let kind = choice.kind();
    let identified = choice
        .parameters(&machine)
        .map_err(|why| ScenarioError::Simulation(format!("load_model: {why}")))?;
    let no_model = || {
        ScenarioError::Simulation(format!(
            "no {} free-motion model for {}{}",
            kind.name(),
            machine.id,
            if identified.is_some() {
                " from these parameters (their count does not fit the model)"
            } else {
                ""
            }
        ))
    };
    let mut result = match machine.arm {
        // Approach 2 is the feller-buncher's alone: its own task space and targets.
        Arm::FellerBuncher(arm) if file.approach == 2 => {
            let model = arm
                .free_motion(&machine, kind, identified)
                .ok_or_else(no_model)?;
            let names: Vec<&str> = machine
                .task_coordinates()
                .iter()
                .map(|c| c.name())
                .collect();
            let operator_space = arm.task();
            Run::new(Setup {
                file,
                options,
                machine: &machine,
                chain: *arm.chain(),
                task: Approach2(arm),
                arm,
                operator_space: &operator_space,
                model,
                labels: Labels {
                    coordinates: &names,
                    targets: &["x", "y", "z", "azimuth", "elevation"],
                },
            })?
            .run_to_end()
        }
        _ => machine.on_arm(Simulation {
            file,
            options,
            kind,
            identified,
            no_model: &no_model,
        }),
    }?;
    result.load_model = kind;
    if let LoadModelChoice::Identified { path, .. } = &choice {
        result.load_model_file = Some(path.clone());
    }
    Ok(result)
}

/// A scenario's run on a machine's arm in its own task space, with the free-motion model
/// `kind` (from `identified` parameters when given).
struct Simulation<'a> {
    file: &'a ScenarioFile,
    options: &'a RunOptions,
    kind: FreeMotion,
    identified: Option<&'a [f64]>,
    no_model: &'a dyn Fn() -> ScenarioError,
}

impl ArmJob for Simulation<'_> {
    type Output = Result<RunResult, ScenarioError>;

    fn run<const N: usize, A: ArmKind<N>>(self, machine: &Machine, arm: A) -> Self::Output {
        let model = arm
            .free_motion(machine, self.kind, self.identified)
            .ok_or_else(self.no_model)?;
        let names: Vec<&str> = machine
            .task_coordinates()
            .iter()
            .map(|c| c.name())
            .collect();
        let task = arm.task();
        Run::new(Setup {
            file: self.file,
            options: self.options,
            machine,
            chain: *arm.chain(),
            task,
            arm,
            operator_space: &task,
            model,
            labels: Labels {
                coordinates: &names,
                targets: &names,
            },
        })?
        .run_to_end()
    }
}

/// The free-motion model of a run: the options', else the scenario's (checked on load, read
/// again here: a set's file may have changed since).
fn free_motion(
    file: &ScenarioFile,
    options: &RunOptions,
) -> Result<LoadModelChoice, ScenarioError> {
    match &options.load_model {
        Some(choice) => Ok(choice.clone()),
        None => LoadModelChoice::parse(&file.load_model)
            .map_err(|why| ScenarioError::Simulation(format!("load_model: {why}"))),
    }
}
