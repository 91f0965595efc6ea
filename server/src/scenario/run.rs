//! The scenario runner: builds the simulated machine, its world, sensors, controller,
//! joystick and operator from a scenario file, runs them tick by tick as fast as the
//! machine allows, keeps a trace for the metrics and optionally records MCAP.
//!
//! One control tick: timed actions → sensors → controller (measured joints, pressures,
//! joystick) → joint set-points (the controller's, or the operator's for set-point and
//! random-motion scenarios) → [`MachineSim::step`] → joystick law → operator's hand → trace.

#![allow(
    clippy::needless_range_loop,
    reason = "joints, coordinates and axes are indexed together"
)]

use super::file::{
    Action, FaultFile, MetricFile, OperatorFile, OperatorKind, ScenarioFile, SensorQuality,
};
use super::metrics::{
    self, ENERGY_SIGNALS, EnergyBooks, MACHINE_SIGNALS, MachineSignals, MetricKind, MetricResult,
    Trace,
};
use super::{Scenario, ScenarioError};
use crate::identify::{IdentifyOptions, LoadModelChoice, Samples};
use crate::input::FileError;
use crate::record::{RecordSummary, Recorder};
use crate::topics::{self, Reading, readings};
use control_core::analysis::HandModel;
use control_core::arm::{ArmJob, ArmKind};
use control_core::controller::{
    Approach2, ControlMode, Controller, ControllerConfig, Inputs, TaskSpace,
};
use control_core::dynamics::{FreeMotion, LoadModel};
use control_core::kinematics::{DhChain, OperatorJacobian};
use control_core::machine::{Arm, JOYSTICK_AXES, Machine};
use control_core::master::{
    AxisLaw, HandInput, MaglevJoystick, MaglevParams, Master, MasterCommand,
};
use control_core::sim::{
    Channel, Environment, Fault, FaultKind, Grip, Ground, Load, MachineEvent, MachineSim, Rng,
    Rock, ScriptedHand, Sensors, StrokeEnd, Trainee, Tree, TreeState,
};
use nalgebra::{Vector2, Vector3};
use serde_json::{Value, json};
use std::path::PathBuf;
use std::time::Instant;

/// Recording rate of the MCAP topics, Hz.
const RECORD_RATE_HZ: f64 = 100.0;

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
fn fault(f: &FaultFile, dof: usize) -> Result<Fault, String> {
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
            simulate(
                file,
                options,
                &machine,
                *arm.chain(),
                Approach2(arm),
                arm,
                &arm.task(),
                model,
                &names,
                &["x", "y", "z", "azimuth", "elevation"],
            )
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
        simulate(
            self.file,
            self.options,
            machine,
            *arm.chain(),
            task,
            arm,
            &task,
            model,
            &names,
            &names,
        )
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

fn shape() -> ScenarioError {
    ScenarioError::Simulation("the machine's links do not match its joints".into())
}

/// The hand of the scenario's operator.
enum Operator<const N: usize> {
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
enum Tracked {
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

fn operator<const N: usize>(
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

#[allow(
    clippy::too_many_arguments,
    reason = "one call site per machine and approach"
)]
#[allow(
    clippy::too_many_lines,
    reason = "the tick loop reads best in one piece"
)]
fn simulate<const N: usize, T: TaskSpace<N> + 'static, A: OperatorJacobian<N> + Clone + 'static>(
    file: &ScenarioFile,
    options: &RunOptions,
    machine: &Machine,
    chain: DhChain<N>,
    task: T,
    arm: A,
    operator_space: &dyn TaskSpace<N>,
    model: Box<dyn LoadModel<N>>,
    names: &[&str],
    target_names: &[&str],
) -> Result<RunResult, ScenarioError> {
    let started = Instant::now();
    let seed = options.seed.unwrap_or(file.seed);
    let dt = 1.0 / file.control_rate_hz;
    let ticks = (file.duration_s * file.control_rate_hz).round() as u64;
    let q0: [f64; N] = match &file.start_joints_deg {
        Some(q) => <[f64; N]>::try_from(q.iter().map(|v| v.to_radians()).collect::<Vec<_>>())
            .map_err(|_| {
                ScenarioError::Simulation(format!(
                    "start_joints_deg: {} angles for {N} joints",
                    q.len()
                ))
            })?,
        None => machine.home_rad().try_into().map_err(|_| shape())?,
    };
    let mut sensors = match file.sensors {
        SensorQuality::Ideal => Sensors::ideal(),
        SensorQuality::Realistic => Sensors::new(seed),
    };
    for f in &file.faults {
        sensors
            .faults
            .push(fault(f, N).map_err(ScenarioError::Simulation)?);
    }
    let faults = sensors.faults.clone();
    let mut sim = MachineSim::new(machine, chain, q0, environment(file, machine), sensors)
        .map_err(|e| ScenarioError::Simulation(format!("at the start pose: {e}")))?;
    if let Some(mass) = file.environment.payload_kg {
        sim.set_payload(mass);
    }
    let (reflection, mode) = (file.reflection, file.mode);
    let config = ControllerConfig {
        mode,
        reflection: [reflection; 6],
        hold_at_contact: file.hold_at_contact,
        ..ControllerConfig::default()
    };
    let mut controller = Controller::new(machine, task, arm.clone(), model, config, q0)
        .ok_or_else(|| {
            ScenarioError::Simulation("the controller cannot be built for this machine".into())
        })?;
    if let Some(k_f) = file.force_gain {
        for axis in 0..6 {
            controller.set_force_gain(axis, k_f);
        }
    }
    let params = MaglevParams::from_description(&machine.joystick).ok_or_else(|| {
        ScenarioError::Simulation("the machine's joystick has no maglev parameters".into())
    })?;
    let idle = AxisLaw {
        stiffness: 600.0,
        damping: 60.0,
        offset: 0.0,
        detent: None,
    };
    let mut joystick = MaglevJoystick::new(
        params,
        HandModel::default(),
        MasterCommand { axes: [idle; 6] },
    );
    let mut hand = operator::<N>(
        &file.operator,
        names,
        seed,
        machine.joystick.translation_range_m,
        &file.name,
    )?;
    let mut actions: Vec<(f64, Action)> = file.actions.iter().map(|a| (a.t_s, a.action)).collect();
    actions.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut next_action = 0;
    let mut enabled = true;

    let mut trace = Trace::new(names, target_names, N);
    trace.reserve_rows(ticks as usize);
    let mut events: Vec<EventRecord> = Vec::new();
    let recorder = match &options.out {
        Some(path) => Some(Recorder::create(path, 4096)?),
        None => None,
    };
    let record_every = ((file.control_rate_hz / RECORD_RATE_HZ).round() as u64).max(1);
    if let Some(r) = &recorder {
        r.publish(
            0,
            &topics::ControlMode {
                mode: Some(file.mode.name().to_owned()),
                reflection: Some(vec![file.reflection.name().to_owned(); 6]),
                scenario: Some(file.name.clone()),
                ..topics::ControlMode::default()
            },
        )?;
    }
    let mut estimate_lost = false;
    let mut uncertified = false;
    let mut fault_active = vec![false; faults.len()];
    let mut coordinates = operator_space.task_of(&q0).unwrap_or([f64::NAN; N]);
    let mut force = [f64::NAN; N];
    let mut row = Vec::with_capacity(trace.width());
    let energy_start = *sim.energy();

    for tick in 0..ticks {
        let t = tick as f64 * dt;
        let mut new_events: Vec<(String, String)> = Vec::new();
        while let Some((at, action)) = actions.get(next_action)
            && *at <= t + 1e-9
        {
            let world = match action {
                Action::Grab => sim.grab(),
                Action::Release => sim.release(),
                Action::SawOn => {
                    sim.environment.saw_running = true;
                    None
                }
                Action::SawOff => {
                    sim.environment.saw_running = false;
                    None
                }
                Action::Enable => {
                    enabled = true;
                    None
                }
                Action::Disable => {
                    enabled = false;
                    None
                }
            };
            new_events.push(("action".into(), action.name().to_owned()));
            if let Some(w) = world {
                let event = MachineEvent::World(w);
                new_events.push((event.kind().into(), event.detail(machine)));
            }
            next_action += 1;
        }
        for (i, f) in faults.iter().enumerate() {
            let active = t >= f.start_s && t < f.end_s;
            if active != fault_active[i] {
                fault_active[i] = active;
                let kind = if active { "fault_start" } else { "fault_end" };
                new_events.push((kind.into(), format!("{:?} {:?}", f.channel, f.kind)));
            }
        }
        let compute_started = recorder.as_ref().map(|_| Instant::now());
        let (joints_measured, pressures_measured) = sim.measure();
        // The base's tilt at the same instant (an inclinometer read with the resolvers and
        // transducers): what the trace's `base:*` and `/machine/tip` hold beside them, so that
        // identification pairs each angle and pressure with the base's rocking as it was, not
        // a tick later.
        let base_measured = sim.base_tilt();
        let inputs = Inputs {
            joints_rad: joints_measured,
            pressures_pa: pressures_measured,
            joystick: joystick.state(),
            enabled,
        };
        let out = controller.step(&inputs, dt);
        let compute_us = compute_started.map_or(0.0, |s| s.elapsed().as_secs_f64() * 1e6);
        if out.flags.force_unavailable != estimate_lost {
            estimate_lost = out.flags.force_unavailable;
            let kind = if estimate_lost {
                "estimate_lost"
            } else {
                "estimate_restored"
            };
            new_events.push((kind.into(), String::new()));
        }
        if out.flags.uncertified && !uncertified {
            new_events.push(("uncertified".into(), "an axis's gains break (4.14)".into()));
        }
        uncertified = out.flags.uncertified;
        if let Some(f) = &out.force {
            force = f.force;
        }
        let setpoints = match &hand {
            Operator::Setpoints(steps) => {
                let mut q = q0;
                for (at, j, delta) in steps {
                    if t >= *at {
                        q[*j] = q0[*j] + delta;
                    }
                }
                q
            }
            Operator::Random {
                amplitude_rad,
                ramp_s,
                periods_s,
                phases,
                sweep_rad_per_s,
                sweep_half_period_s: h,
            } => std::array::from_fn(|j| {
                let limit = machine.joints[j].limit;
                let sines: f64 = (0..3)
                    .map(|m| {
                        amplitude_rad[j] / 3.0
                            * (std::f64::consts::TAU * t / periods_s[m] + phases[j][m]).sin()
                    })
                    .sum();
                let folded = (t / h + 0.5).rem_euclid(2.0);
                let triangle = if folded < 1.0 { folded } else { 2.0 - folded };
                let sweep = sweep_rad_per_s[j] * h * (triangle - 0.5);
                let q = q0[j] + (t / ramp_s).min(1.0) * (sines + sweep);
                if limit.continuous {
                    q
                } else {
                    q.clamp(limit.min_rad + 0.02, limit.max_rad - 0.02)
                }
            }),
            _ => out.joint_setpoints_rad,
        };
        let stepped = sim
            .step(&setpoints, dt)
            .map_err(|e| ScenarioError::Simulation(format!("t = {t:.3} s: {e}")))?;
        for event in MachineEvent::of_step(&sim, &stepped) {
            new_events.push((event.kind().into(), event.detail(machine)));
        }
        let q = *sim.joints_rad();
        if q.iter().chain(sim.joint_rates()).any(|v| !v.is_finite()) {
            return Err(ScenarioError::Simulation(format!(
                "t = {t:.3} s: the state is no longer finite"
            )));
        }
        if let Ok(c) = operator_space.task_of(&q) {
            coordinates = c;
        }
        let contact = *sim.contact();
        let true_force = if contact.force_n == Vector3::zeros() {
            [0.0; N]
        } else {
            controller.operator_force(&q, &sim.contact_joint_torque())
        };
        joystick.command(&out.master);
        let hand_input = match &mut hand {
            Operator::Script(script) => script.at(t),
            Operator::Trainee {
                trainee,
                tracked,
                profile,
            } => {
                let actual = match *tracked {
                    Tracked::Force(k) => force[k],
                    Tracked::Coordinate(k) => coordinates[k],
                };
                let error = profile_at(profile, t) - actual;
                let handle = joystick.state().pose[trainee.axis];
                trainee.step(t, if error.is_finite() { error } else { 0.0 }, handle, dt)
            }
            _ => HandInput::default(),
        };
        joystick.step(&hand_input, dt);
        let pose = joystick.state().pose;
        let tool = sim.tool_point();
        let pressures = sim.pressures_pa();
        row.clear();
        row.push(t + dt);
        row.extend_from_slice(&coordinates);
        row.extend_from_slice(&out.target);
        row.extend_from_slice(&q);
        row.extend_from_slice(&joints_measured);
        row.extend(pressures.iter().flatten());
        row.extend(pressures_measured.iter().flatten());
        row.extend_from_slice(&force);
        row.extend_from_slice(&true_force);
        row.extend_from_slice(&pose);
        row.extend(out.master.axes.iter().map(|a| a.stiffness));
        row.extend(out.master.axes.iter().map(|a| a.offset));
        row.extend([sim.tip_over().margin_m, tool.x, tool.y, tool.z]);
        row.extend(contact.force_n.iter());
        row.extend_from_slice(&setpoints);
        row.push(if out.flags.oscillating { 1.0 } else { 0.0 });
        row.extend_from_slice(sim.joint_rates());
        row.extend_from_slice(&sim.spools());
        row.extend(sim.at_stop().iter().map(|s| match s {
            None => 0.0,
            Some(StrokeEnd::Retracted) => -1.0,
            Some(StrokeEnd::Extended) => 1.0,
        }));
        let machine_signals = MachineSignals {
            pump: *sim.pump(),
            tilt: base_measured,
            payload_kg: sim.payload_kg(),
        };
        row.extend(
            MACHINE_SIGNALS
                .iter()
                .map(|(_, read)| read(&machine_signals)),
        );
        let books = EnergyBooks {
            now: *sim.energy(),
            start: energy_start,
            environment_held_j: sim.environment_energy_j(),
        };
        row.extend(ENERGY_SIGNALS.iter().map(|(_, read)| read(&books)));
        trace.push(&row);
        for (kind, detail) in new_events {
            if let Some(r) = &recorder {
                r.publish(
                    ns(t),
                    &topics::Event {
                        kind: kind.clone(),
                        detail: detail.clone(),
                    },
                )?;
            }
            events.push(EventRecord {
                t_s: t,
                kind,
                detail,
            });
        }
        if let Some(r) = &recorder
            && tick % record_every == 0
        {
            let at = ns(t + dt);
            let estimate = out.force.as_ref();
            r.publish(
                at,
                &topics::Joints {
                    measured_rad: readings(&joints_measured),
                    true_rad: Some(readings(&q)),
                    rate_rad_per_s: Some(readings(sim.joint_rates())),
                },
            )?;
            r.publish(
                at,
                &topics::Pressures {
                    measured_pa: topics::reading_pairs(&pressures_measured),
                    true_pa: Some(topics::reading_pairs(&pressures)),
                },
            )?;
            r.publish(
                at,
                &topics::Tip {
                    position_m: Some([tool.x, tool.y, tool.z].map(Reading)),
                    tip_over_margin_m: Reading(sim.tip_over().margin_m),
                    base: Some(topics::BaseTilt::from(&base_measured)),
                },
            )?;
            r.publish(at, &topics::Pump::from(sim.pump()))?;
            r.publish(
                at,
                &topics::ContactEstimate {
                    force: readings(&force),
                    coordinates: names.iter().map(|n| (*n).to_owned()).collect(),
                    condition: estimate.map(|e| e.condition).filter(|c| c.is_finite()),
                    damped: Some(out.flags.force_damped),
                    saturated: Some(out.flags.force_saturated),
                },
            )?;
            r.publish(
                at,
                &topics::ContactTrue {
                    force_n: Some(contact.force_n.into()),
                    point_m: Some(contact.point_m.into()),
                    operator: readings(&true_force),
                },
            )?;
            let state = joystick.state();
            r.publish(
                at,
                &topics::JoystickState {
                    pose: state.pose,
                    velocity: state.velocity,
                },
            )?;
            r.publish(
                at,
                &topics::JoystickStiffness {
                    stiffness: out.master.axes.map(|a| a.stiffness),
                    damping: out.master.axes.map(|a| a.damping),
                    offset: out.master.axes.map(|a| a.offset),
                },
            )?;
            r.publish(
                at,
                &topics::ControlCommand {
                    setpoints_rad: readings(&setpoints),
                    target: readings(&out.target),
                    target_rate: Some(readings(&out.target_rate)),
                },
            )?;
            r.publish(
                at,
                &topics::LoopTiming {
                    tick,
                    time_s: None,
                    unix_time_ns: None,
                    period_s: Some(dt),
                    compute_us: Some(compute_us),
                    since_start: None,
                    recent: None,
                },
            )?;
        }
    }
    let sim_time_s = ticks as f64 * dt;
    let mut results: Vec<MetricResult> = Vec::with_capacity(file.metrics.len());
    let mut identification: Option<Value> = None;
    for m in &file.metrics {
        let result = if m.kind == MetricKind::Identification {
            if identification.is_none() {
                identification = Some(identify(machine, &trace, m, file.control_rate_hz)?);
            }
            metrics::identification(m, identification.as_ref().unwrap_or(&Value::Null))
        } else {
            metrics::evaluate(m, &trace, &events, sim_time_s)
        };
        results.push(result.map_err(|reason| {
            FileError::new(
                &file.name,
                "",
                None,
                format!("metrics `{}`", m.name),
                reason,
            )
        })?);
    }
    if let Some(path) = &options.trace_csv {
        trace
            .write_csv(path)
            .map_err(|e| ScenarioError::Simulation(format!("{}: {e}", path.display())))?;
    }
    let recorded = match recorder {
        Some(r) => Some(r.finish()?),
        None => None,
    };
    let mut final_state_bits: Vec<u64> = sim
        .joints_rad()
        .iter()
        .chain(sim.joint_rates())
        .map(|v| v.to_bits())
        .collect();
    final_state_bits.extend(sim.pressures_pa().iter().flatten().map(|p| p.to_bits()));
    Ok(RunResult {
        scenario: file.name.clone(),
        // `run` names the model it built.
        load_model: FreeMotion::default(),
        load_model_file: None,
        sim_time_s,
        wall_time_s: started.elapsed().as_secs_f64(),
        metrics: results,
        events,
        final_state_bits,
        recorded,
    })
}

/// Numbers as JSON, non-finite ones as null.
fn ns(t_s: f64) -> u64 {
    (t_s * 1e9).round().max(0.0) as u64
}

/// Identifies the static and dynamic load models from the measured joints and pressures of
/// the metric's window, the way `hydrotwin identify` does from a recording.
fn identify(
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
