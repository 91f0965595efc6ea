//! The scenario runner's front: a scenario file checked field by field, its machine's
//! free-motion model and task space chosen ([`run`]), its world, sensor faults and
//! operator built from the file, and the metrics' identification; the run itself, tick by
//! tick, is `simulate.rs`.

#![allow(
    clippy::needless_range_loop,
    reason = "joints, coordinates and axes are indexed together"
)]

use super::file::{FaultFile, MetricFile, OperatorFile, OperatorKind, ScenarioFile};
use super::metrics::{self, MetricResult, Trace};
use super::simulate::{Run, Setup};
use super::tick::Labels;
use super::{Scenario, ScenarioError};
use crate::identify::{IdentifyOptions, LoadModelChoice, Samples};
use crate::input::FileError;
use crate::record::RecordSummary;
use control_core::arm::{ArmJob, ArmKind};
use control_core::controller::{Approach2, ControlMode};
use control_core::dynamics::FreeMotion;
use control_core::machine::{Arm, JOYSTICK_AXES, Machine};
use control_core::sim::{
    Channel, Environment, Fault, FaultKind, Grip, Ground, Load, Rng, Rock, ScriptedHand, Trainee,
    Tree, TreeState,
};
use nalgebra::{Vector2, Vector3};
use serde_json::{Value, json};
use std::path::PathBuf;

/// What a run may override.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Machine ID or file instead of the scenario's.
    pub machine: Option<String>,
    /// Seed instead of the scenario's.
    pub seed: Option<u64>,
    /// Record MCAP here.
    pub out: Option<PathBuf>,
    /// Write the per-tick trace (every metric signal) as CSV here.
    pub trace_csv: Option<PathBuf>,
    /// The free-motion model instead of the scenario's.
    pub load_model: Option<LoadModelChoice>,
}

/// Something that happened during a run.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct EventRecord {
    /// Simulated time, s.
    pub t_s: f64,
    /// What: `tip_over` (a track lifted more than 20 mm), `tip_over_cleared`, `end_stop` (a
    /// cylinder came to press on its stop), `grabbed`, `cut`, `bunched`, `action`,
    /// `fault_start`, `fault_end`, `estimate_lost`, `estimate_restored`, `uncertified`.
    pub kind: String,
    /// Details.
    pub detail: String,
}

/// The outcome of a run.
#[derive(Clone, Debug)]
pub struct RunResult {
    /// The scenario's name.
    pub scenario: String,
    /// The free-motion model the force estimate used.
    pub load_model: FreeMotion,
    /// The identified set it was loaded from, if any.
    pub load_model_file: Option<PathBuf>,
    /// Simulated seconds.
    pub sim_time_s: f64,
    /// Wall-clock seconds.
    pub wall_time_s: f64,
    /// Metrics with their bounds.
    pub metrics: Vec<MetricResult>,
    /// Events.
    pub events: Vec<EventRecord>,
    /// The final joint angles (rad), rates (rad/s) and chamber pressures (Pa), as bits.
    pub final_state_bits: Vec<u64>,
    /// What was recorded, if anything.
    pub recorded: Option<RecordSummary>,
}

impl RunResult {
    /// Every metric within its bounds.
    pub fn passed(&self) -> bool {
        self.metrics.iter().all(|m| m.passed)
    }

    /// The JSON the runner prints.
    pub fn to_json(&self) -> Value {
        let metrics: serde_json::Map<String, Value> = self
            .metrics
            .iter()
            .map(|m| (m.name.clone(), m.to_json()))
            .collect();
        json!({
            "scenario": self.scenario,
            "load_model": self.load_model.name(),
            "load_model_file": self.load_model_file,
            "sim_time_s": self.sim_time_s,
            "wall_time_s": self.wall_time_s,
            "real_time_factor": self.sim_time_s / self.wall_time_s.max(1e-9),
            "passed": self.passed(),
            "metrics": metrics,
            "events": self.events,
            "final_state_bits": self.final_state_bits.iter().map(|b| format!("{b:016x}")).collect::<Vec<_>>(),
            "recorded": self.recorded.map(|r| json!({"messages": r.messages, "dropped": r.dropped})),
        })
    }
}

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
        OperatorKind::Trainee => {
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
                for (field, value) in [("reach_mm", o.reach_mm), ("reach_gain_mm", o.reach_gain_mm)]
                {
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
        }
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

/// The fault of a file entry on a machine with `dof` joints (`usize::MAX`: any).
pub(super) fn fault(f: &FaultFile, dof: usize) -> Result<Fault, String> {
    let (channel, kind) = parse_fault(&f.channel, &f.kind, f.amplitude, dof)?;
    if !(f.start_s.is_finite() && f.end_s.is_finite() && f.end_s > f.start_s) {
        return Err("needs start_s < end_s".into());
    }
    Ok(Fault {
        channel,
        kind,
        start_s: f.start_s,
        end_s: f.end_s,
    })
}

/// A sensor fault named as in scenario files: channel `joint:<i>` or
/// `pressure:<i>:head|rod` of a machine with `dof` joints, kind `stuck`, `nan`, `dropout` or
/// `spike` (with a finite `amplitude`, rad or Pa).
pub fn parse_fault(
    channel: &str,
    kind: &str,
    amplitude: Option<f64>,
    dof: usize,
) -> Result<(Channel, FaultKind), String> {
    let parts: Vec<&str> = channel.split(':').collect();
    let index = |s: &str| {
        s.parse::<usize>()
            .ok()
            .filter(|i| *i < dof)
            .ok_or_else(|| format!("channel {channel:?}: joint index {s:?} is not below {dof}"))
    };
    let channel = match parts.as_slice() {
        ["joint", i] => Channel::Joint(index(i)?),
        ["pressure", i, "head"] => Channel::Pressure(index(i)?, 0),
        ["pressure", i, "rod"] => Channel::Pressure(index(i)?, 1),
        _ => {
            return Err(format!(
                "channel {channel:?}: expected `joint:<i>` or `pressure:<i>:head|rod`"
            ));
        }
    };
    let kind = match kind {
        "stuck" => FaultKind::Stuck,
        "nan" => FaultKind::NotANumber,
        "dropout" => FaultKind::Dropout,
        "spike" => FaultKind::Spike {
            amplitude: amplitude
                .filter(|a| a.is_finite())
                .ok_or("a spike needs a finite amplitude")?,
        },
        other => {
            return Err(format!(
                "kind {other:?}: expected stuck, nan, dropout or spike"
            ));
        }
    };
    Ok((channel, kind))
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

pub(super) fn shape() -> ScenarioError {
    ScenarioError::Simulation("the machine's links do not match its joints".into())
}

/// The hand of the scenario's operator.
pub(super) enum Operator<const N: usize> {
    Script(ScriptedHand),
    Trainee {
        trainee: Trainee,
        tracked: Tracked,
        profile: Vec<[f64; 2]>,
    },
    /// Joint set-points `start + Σ steps`; the hand is off the joystick.
    Setpoints(Vec<(f64, usize, f64)>),
    /// Slow random joint motion with a sweep:
    /// `start + r(t)·(Σ_m (a_j/3)·sin(2π t/T_m + φ_jm) + w_j·h·(Λ(t/h + ½) − ½))`, the ramp
    /// `r = min(t/ramp_s, 1)`, `Λ` the triangle wave between 0 and 1 of period 2 (the sweep
    /// turns at `±w_j` from the middle of its stroke, reversing every `h`).
    Random {
        amplitude_rad: [f64; N],
        ramp_s: f64,
        periods_s: [f64; 3],
        phases: [[f64; 3]; N],
        sweep_rad_per_s: [f64; N],
        sweep_half_period_s: f64,
    },
}

/// What a trainee watches.
#[derive(Clone, Copy)]
pub(super) enum Tracked {
    /// The force estimate on coordinate k (the display, or the handle with reflection).
    Force(usize),
    /// Task coordinate k of the tool.
    Coordinate(usize),
}

/// Linear interpolation in `[[t, value], …]`, held at the ends.
pub(super) fn profile_at(profile: &[[f64; 2]], t: f64) -> f64 {
    let Some(first) = profile.first() else {
        return 0.0;
    };
    if t <= first[0] {
        return first[1];
    }
    for w in profile.windows(2) {
        if t < w[1][0] {
            let s = (t - w[0][0]) / (w[1][0] - w[0][0]);
            return w[0][1] + s * (w[1][1] - w[0][1]);
        }
    }
    profile.last().map_or(0.0, |p| p[1])
}

/// The index of coordinate `name`; an error names the scenario and `field`.
fn coordinate_index(
    names: &[&str],
    name: &str,
    field: &str,
    scenario: &str,
) -> Result<usize, ScenarioError> {
    names.iter().position(|n| *n == name).ok_or_else(|| {
        let reason = format!(
            "{name:?} is not a coordinate of this machine ({})",
            names.join(", ")
        );
        FileError::new(scenario, "", None, field, reason).into()
    })
}

pub(super) fn operator<const N: usize>(
    o: &OperatorFile,
    names: &[&str],
    seed: u64,
    handle_range_m: f64,
    scenario: &str,
) -> Result<Operator<N>, ScenarioError> {
    Ok(match o.kind {
        OperatorKind::Script => Operator::Script(ScriptedHand {
            keyframes: o
                .keyframes
                .iter()
                .map(|k| (k.t_s, k.force, !k.release))
                .collect(),
        }),
        OperatorKind::Trainee => {
            let axis = JOYSTICK_AXES
                .iter()
                .position(|a| Some(*a) == o.axis.as_deref())
                .unwrap_or(0);
            let track = o.track.as_deref().unwrap_or_default();
            let tracked = if let Some(name) = track.strip_prefix("force:") {
                Tracked::Force(coordinate_index(names, name, "operator.track", scenario)?)
            } else {
                let name = track.strip_prefix("coordinate:").unwrap_or(track);
                Tracked::Coordinate(coordinate_index(names, name, "operator.track", scenario)?)
            };
            let mut trainee = Trainee::new(
                axis,
                o.gain.unwrap_or(0.0),
                o.max_force_n.unwrap_or(0.0),
                seed ^ 0x7472_6169_6e65_6521,
            );
            if let Some(delay) = o.delay_s {
                trainee.delay_s = delay;
            }
            trainee.tolerance = o.tolerance.unwrap_or(0.0);
            trainee.perception_s = o.perception_s.unwrap_or(0.0);
            trainee.deadband_push = o.deadband_push_n.unwrap_or(0.0);
            trainee.lead_s = o.lead_s.unwrap_or(0.0);
            if let Some(stiffness_n_per_mm) = o.grip_stiffness_n_per_mm {
                trainee.grip = Some(Grip {
                    stiffness: stiffness_n_per_mm * 1e3,
                    reach: o.reach_mm.unwrap_or(0.0) * 1e-3,
                    reach_gain: o.reach_gain_mm.unwrap_or(0.0) * 1e-3,
                    range: handle_range_m,
                });
            }
            Operator::Trainee {
                trainee,
                tracked,
                profile: o.profile.clone(),
            }
        }
        OperatorKind::Setpoints => {
            if let Some(s) = o.steps.iter().find(|s| s.joint >= N) {
                return Err(ScenarioError::Simulation(format!(
                    "operator.steps: joint {} is not below {N}",
                    s.joint
                )));
            }
            Operator::Setpoints(
                o.steps
                    .iter()
                    .map(|s| (s.t_s, s.joint, s.delta_deg.to_radians()))
                    .collect(),
            )
        }
        OperatorKind::Random => {
            if o.amplitude_deg.len() != N {
                return Err(ScenarioError::Simulation(format!(
                    "operator.amplitude_deg: {} amplitudes for {N} joints",
                    o.amplitude_deg.len()
                )));
            }
            if !(o.sweep_deg_per_s.is_empty() || o.sweep_deg_per_s.len() == N) {
                return Err(ScenarioError::Simulation(format!(
                    "operator.sweep_deg_per_s: {} rates for {N} joints",
                    o.sweep_deg_per_s.len()
                )));
            }
            let period = o.period_s.unwrap_or(20.0);
            let mut rng = Rng::new(seed ^ 0x7261_6e64_6f6d_2121);
            Operator::Random {
                amplitude_rad: std::array::from_fn(|j| o.amplitude_deg[j].to_radians()),
                ramp_s: o.ramp_s.unwrap_or(period),
                periods_s: [period, period / 2.7, period / 6.1],
                phases: std::array::from_fn(|_| {
                    std::array::from_fn(|_| std::f64::consts::TAU * rng.uniform())
                }),
                sweep_rad_per_s: std::array::from_fn(|j| {
                    o.sweep_deg_per_s
                        .get(j)
                        .copied()
                        .unwrap_or(0.0)
                        .to_radians()
                }),
                sweep_half_period_s: o.sweep_half_period_s.unwrap_or(1.0),
            }
        }
    })
}

pub(super) fn environment(file: &ScenarioFile, machine: &Machine) -> Environment {
    let mut world = Environment::empty(machine.arm.tool_radius_m());
    let e = &file.environment;
    if e.ground {
        world.ground = Some(Ground::soil(
            -machine.undercarriage.base_height_m,
            e.soil_stiffness_n_per_m
                .unwrap_or(Ground::SOIL_STIFFNESS_N_PER_M),
        ));
    }
    world.rocks = e
        .rocks
        .iter()
        .map(|r| Rock {
            centre_m: Vector3::from(r.centre_m),
            radius_m: r.radius_m,
            stiffness_n_per_m: r.stiffness_n_per_m.unwrap_or(2e7),
            damping_n_s_per_m: 0.01 * r.stiffness_n_per_m.unwrap_or(2e7),
            friction: 0.3,
        })
        .collect();
    world.trees = e
        .trees
        .iter()
        .map(|t| Tree {
            base_m: Vector2::from(t.base_m),
            diameter_m: t.diameter_m,
            height_m: t.height_m,
            state: TreeState::Standing,
        })
        .collect();
    let ground_m = -machine.undercarriage.base_height_m;
    world.loads = e
        .loads
        .iter()
        .map(|l| {
            Load::resting(
                ground_m,
                Vector2::from(l.position_m),
                l.mass_kg,
                l.sling_m,
                l.sling_stiffness_n_per_m.unwrap_or(5e5),
            )
        })
        .collect();
    world
}

/// Seconds as nanoseconds (a recording's log time).
pub(super) fn ns(t_s: f64) -> u64 {
    (t_s * 1e9).round().max(0.0) as u64
}

/// Identifies the static and dynamic load models from the measured joints and pressures of
/// the metric's window, the way `hydrotwin identify` does from a recording.
pub(super) fn identify(
    machine: &Machine,
    trace: &Trace,
    metric: &MetricFile,
    rate_hz: f64,
) -> Result<Value, ScenarioError> {
    let dof = machine.dof();
    // At 100 Hz, as a recording holds it (and `hydrotwin identify` reads it back).
    let every = ((rate_hz / 100.0).round() as usize).max(1);
    let (t_s, rows) = trace.window(metric.from_s, metric.to_s);
    let (t_s, rows): (Vec<f64>, Vec<&[f64]>) = t_s.into_iter().zip(rows).step_by(every).unzip();
    let q_rad = rows
        .iter()
        .map(|r| {
            (0..dof)
                .map(|j| r[trace.column(&format!("measured_joint:{j}")).unwrap_or(0)])
                .collect()
        })
        .collect();
    let pressures_pa = rows
        .iter()
        .map(|r| {
            (0..dof)
                .map(|j| {
                    let head = trace
                        .column(&format!("measured_pressure:{j}:head"))
                        .unwrap_or(0);
                    let rod = trace
                        .column(&format!("measured_pressure:{j}:rod"))
                        .unwrap_or(0);
                    [r[head], r[rod]]
                })
                .collect()
        })
        .collect();
    let base = ["base:roll", "base:pitch", "base:heave"].map(|c| trace.column(c).unwrap_or(0));
    let samples = Samples {
        line: (1..=t_s.len()).collect(),
        base: Some(rows.iter().map(|r| base.map(|c| r[c])).collect()),
        t_s,
        q_rad,
        pressures_pa,
    };
    // One fit gives both models.
    let options = IdentifyOptions::default();
    let reports = crate::identify::identify_all(machine, &samples, &options)
        .map_err(|f| ScenarioError::Simulation(format!("identification: {}", f.message)))?;
    let mut out = serde_json::Map::new();
    out.insert("static".into(), reports.statics);
    out.insert("dynamic".into(), reports.dynamic.unwrap_or(Value::Null));
    Ok(Value::Object(out))
}
