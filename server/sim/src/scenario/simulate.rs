//! A scenario run tick by tick: [`Run::new`] sets up the simulated machine, its world,
//! sensors, controller, joystick and operator; [`Run::tick`] runs one control tick; and
//! [`Run::finish`] computes the metrics and closes the trace and the recording.
//!
//! One control tick: timed actions → sensors → controller (measured joints, pressures,
//! joystick) → joint set-points (the controller's, or the operator's for set-point and
//! random-motion scenarios) → [`MachineSim::step`] → joystick law → operator's hand →
//! a [`TickRecord`] for the trace (and, every 10 ms, the recording).

use super::ScenarioError;
use super::build::{Operator, Tracked, environment, fault, ns, operator, shape};
use super::file::{Action, MetricKind, ScenarioFile, SensorQuality};
use super::metrics::{
    self, EnergyBooks, EventRecord, MachineSignals, MetricResult, Trace, identify, profile_at,
};
use super::recording::{RecordedTick, RecordingSetup, RecordingThread};
use super::tick::{Labels, TickRecord};
use crate::identify::LoadModelChoice;
use crate::input::FileError;
use control_core::analysis::HandModel;
use control_core::controller::{Controller, ControllerConfig, Inputs, Outputs, TaskSpace};
use control_core::dynamics::{FreeMotion, LoadModel};
use control_core::kinematics::{DhChain, OperatorJacobian};
use control_core::machine::Machine;
use control_core::master::{
    AxisLaw, HandInput, MaglevJoystick, MaglevParams, Master, MasterCommand,
};
use control_core::sim::{Fault, MachineEvent, MachineSim, Sensors};
use hydrotwin_record::topics;
use hydrotwin_record::{RecordSummary, RecordingInfo};
use nalgebra::Vector3;
use serde_json::{Value, json};
use std::path::PathBuf;
use std::time::Instant;

/// Recording rate of the MCAP topics, Hz (every k-th tick).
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
    /// Write the per-tick trace (every metric signal) here: a NumPy `.npy` array when the
    /// name ends in `.npy`, else CSV.
    pub trace: Option<PathBuf>,
    /// The free-motion model instead of the scenario's.
    pub load_model: Option<LoadModelChoice>,
    /// Give back the per-tick trace in [`RunResult::trace`] (the attempt page's reference
    /// run).
    pub keep_trace: bool,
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
    /// The per-tick trace, when [`RunOptions::keep_trace`] asked for it.
    pub trace: Option<Trace>,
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

/// What a run is made of: the scenario and the machine in its task space.
pub(super) struct Setup<'a, const N: usize, T, A> {
    pub file: &'a ScenarioFile,
    pub options: &'a RunOptions,
    pub machine: &'a Machine,
    pub chain: DhChain<N>,
    /// The task space the controller runs in.
    pub task: T,
    /// The operator Jacobian of the force estimate.
    pub arm: A,
    /// The operator's coordinates (what the trace's `coordinate:` hold).
    pub operator_space: &'a dyn TaskSpace<N>,
    pub model: Box<dyn LoadModel<N>>,
    pub labels: Labels<'a>,
}

/// A run in progress.
pub(super) struct Run<'a, const N: usize, T: TaskSpace<N>, A: OperatorJacobian<N>> {
    file: &'a ScenarioFile,
    options: &'a RunOptions,
    machine: &'a Machine,
    operator_space: &'a dyn TaskSpace<N>,
    labels: Labels<'a>,
    started: Instant,
    dt: f64,
    ticks: u64,
    q0: [f64; N],
    sim: MachineSim<N>,
    controller: Controller<N, T, A>,
    joystick: MaglevJoystick,
    hand: Operator<N>,
    /// Timed actions in time order, and the next one.
    actions: Vec<(f64, Action)>,
    next_action: usize,
    enabled: bool,
    faults: Vec<Fault>,
    fault_active: Vec<bool>,
    estimate_lost: bool,
    uncertified: bool,
    /// The latest operator coordinates and force estimate (held while unavailable).
    coordinates: [f64; N],
    force: [f64; N],
    energy_start: control_core::sim::EnergyAudit,
    trace: Trace,
    row: Vec<f64>,
    events: Vec<EventRecord>,
    /// The recording, when recording: built and written off this thread.
    recording: Option<RecordingThread<N>>,
    record_every: u64,
}

impl<'a, const N: usize, T: TaskSpace<N> + 'static, A: OperatorJacobian<N> + Clone + 'static>
    Run<'a, N, T, A>
{
    /// The machine at its start pose in the scenario's world, its sensors (and faults), the
    /// controller, joystick and operator, the trace and the recording (its `/control/mode`
    /// written).
    pub(super) fn new(setup: Setup<'a, N, T, A>) -> Result<Self, ScenarioError> {
        let Setup {
            file,
            options,
            machine,
            chain,
            task,
            arm,
            operator_space,
            model,
            labels,
        } = setup;
        let seed = options.seed.unwrap_or(file.seed);
        let q0 = start_pose::<N>(file, machine)?;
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
        let config = ControllerConfig {
            mode: file.mode,
            reflection: [file.reflection; 6],
            hold_at_contact: file.hold_at_contact,
            force_gain: file.force_gain,
            ..ControllerConfig::default()
        };
        let controller =
            Controller::new(machine, task, arm, model, config, q0).ok_or_else(|| {
                ScenarioError::Simulation("the controller cannot be built for this machine".into())
            })?;
        let joystick = idle_joystick(machine)?;
        let hand = operator::<N>(
            &file.operator,
            labels.coordinates,
            seed,
            machine.joystick.translation_range_m,
            &file.name,
        )?;
        let mut actions: Vec<(f64, Action)> =
            file.actions.iter().map(|a| (a.t_s, a.action)).collect();
        actions.sort_by(|a, b| a.0.total_cmp(&b.0));
        let ticks = (file.duration_s * file.control_rate_hz).round() as u64;
        let mut trace = Trace::new(TickRecord::<N>::column_names(&labels));
        trace.reserve_rows(ticks as usize);
        let recording = match &options.out {
            Some(path) => Some(RecordingThread::start(open_recording::<N>(
                path, file, options, machine, seed, &labels,
            )?)?),
            None => None,
        };
        Ok(Self {
            file,
            options,
            machine,
            operator_space,
            started: Instant::now(),
            dt: 1.0 / file.control_rate_hz,
            ticks,
            q0,
            coordinates: operator_space.task_of(&q0).unwrap_or([f64::NAN; N]),
            force: [f64::NAN; N],
            energy_start: *sim.energy(),
            fault_active: vec![false; faults.len()],
            faults,
            sim,
            controller,
            joystick,
            hand,
            actions,
            next_action: 0,
            enabled: true,
            estimate_lost: false,
            uncertified: false,
            row: Vec::with_capacity(trace.width()),
            trace,
            events: Vec::new(),
            record_every: ((file.control_rate_hz / RECORD_RATE_HZ).round() as u64).max(1),
            recording,
            labels,
        })
    }

    /// Runs every tick, then [`Self::finish`].
    pub(super) fn run_to_end(mut self) -> Result<RunResult, ScenarioError> {
        for tick in 0..self.ticks {
            self.tick(tick)?;
        }
        self.finish()
    }

    /// One control tick.
    fn tick(&mut self, tick: u64) -> Result<(), ScenarioError> {
        let (dt, machine) = (self.dt, self.machine);
        let t = tick as f64 * dt;
        let mut new_events = self.timed_events(t);
        let compute_started = self.recording.as_ref().map(|_| Instant::now());
        let (joints_measured, pressures_measured) = self.sim.measure();
        // The base's tilt at the same instant (an inclinometer read with the resolvers and
        // transducers): what the trace's `base:*` and `/machine/tip` hold beside them, so
        // that identification pairs each angle and pressure with the base's rocking as it
        // was, not a tick later.
        let base_measured = self.sim.base_tilt();
        let inputs = Inputs {
            joints_rad: joints_measured,
            pressures_pa: pressures_measured,
            joystick: self.joystick.state(),
            enabled: self.enabled,
        };
        let out = self.controller.step(&inputs, dt);
        let compute_us = compute_started.map_or(0.0, |s| s.elapsed().as_secs_f64() * 1e6);
        self.flag_events(&out, &mut new_events);
        if let Some(f) = &out.force {
            self.force = f.force;
        }
        let setpoints = self
            .hand
            .setpoints(machine, &self.q0, t)
            .unwrap_or(out.joint_setpoints_rad);
        let stepped = self
            .sim
            .step(&setpoints, dt)
            .map_err(|e| ScenarioError::Simulation(format!("t = {t:.3} s: {e}")))?;
        for event in MachineEvent::of_step(&self.sim, &stepped) {
            new_events.push((event.kind().into(), event.detail(machine)));
        }
        let q = *self.sim.joints_rad();
        if q.iter()
            .chain(self.sim.joint_rates())
            .any(|v| !v.is_finite())
        {
            return Err(ScenarioError::Simulation(format!(
                "t = {t:.3} s: the state is no longer finite"
            )));
        }
        if let Ok(c) = self.operator_space.task_of(&q) {
            self.coordinates = c;
        }
        let contact = *self.sim.contact();
        let true_force = if contact.force_n == Vector3::zeros() {
            [0.0; N]
        } else {
            self.controller
                .operator_force(&q, &self.sim.contact_joint_torque())
        };
        self.joystick.command(&out.master);
        let hand_input = self.hand_input(t);
        self.joystick.step(&hand_input, dt);
        let tool = self.sim.tool_point();
        let record = TickRecord {
            t_s: t + dt,
            coordinates: self.coordinates,
            target: out.target,
            joints_rad: q,
            joints_measured_rad: joints_measured,
            pressures_pa: self.sim.pressures_pa(),
            pressures_measured_pa: pressures_measured,
            force: self.force,
            true_force,
            joystick_pose: self.joystick.state().pose,
            stiffness: out.master.axes.map(|a| a.stiffness),
            offset: out.master.axes.map(|a| a.offset),
            tip_margin_m: self.sim.tip_over().margin_m,
            tool_m: [tool.x, tool.y, tool.z],
            contact_n: contact.force_n.into(),
            setpoints_rad: setpoints,
            oscillating: out.flags.oscillating,
            rates_rad_per_s: *self.sim.joint_rates(),
            spools: self.sim.spools(),
            at_stop: self.sim.at_stop_signal(),
            machine: MachineSignals {
                pump: *self.sim.pump(),
                tilt: base_measured,
                payload_kg: self.sim.payload_kg(),
            },
            books: EnergyBooks {
                now: *self.sim.energy(),
                start: self.energy_start,
                environment_held_j: self.sim.environment_energy_j(),
            },
        };
        record.flatten(&self.labels, &mut self.row);
        self.trace.push(&self.row);
        for (kind, detail) in new_events {
            if let Some(recording) = &mut self.recording {
                recording.event(ns(t), &kind, &detail)?;
            }
            self.events.push(EventRecord {
                t_s: t,
                kind,
                detail,
            });
        }
        if tick.is_multiple_of(self.record_every) {
            self.record(tick, record, &out, compute_us)?;
        }
        Ok(())
    }

    /// The timed actions due by `t` (applied) and the faults that start or end, as events.
    fn timed_events(&mut self, t: f64) -> Vec<(String, String)> {
        let mut events = Vec::new();
        while let Some((at, action)) = self.actions.get(self.next_action).copied()
            && at <= t + 1e-9
        {
            let world = match action {
                Action::Grab => self.sim.grab(),
                Action::Release => self.sim.release(),
                Action::SawOn => {
                    self.sim.environment.saw_running = true;
                    None
                }
                Action::SawOff => {
                    self.sim.environment.saw_running = false;
                    None
                }
                Action::Enable => {
                    self.enabled = true;
                    None
                }
                Action::Disable => {
                    self.enabled = false;
                    None
                }
            };
            events.push(("action".into(), action.name().to_owned()));
            if let Some(w) = world {
                let event = MachineEvent::World {
                    event: w,
                    tool_m: self.sim.tool_point().into(),
                };
                events.push((event.kind().into(), event.detail(self.machine)));
            }
            self.next_action += 1;
        }
        for (f, active_before) in self.faults.iter().zip(&mut self.fault_active) {
            let active = t >= f.start_s && t < f.end_s;
            if active != *active_before {
                *active_before = active;
                let kind = if active { "fault_start" } else { "fault_end" };
                events.push((kind.into(), format!("{:?} {:?}", f.channel, f.kind)));
            }
        }
        events
    }

    /// The controller's flags that changed, as events: the estimate lost or restored, the
    /// gains uncertified.
    fn flag_events(&mut self, out: &Outputs<N>, events: &mut Vec<(String, String)>) {
        if out.flags.force_unavailable != self.estimate_lost {
            self.estimate_lost = out.flags.force_unavailable;
            let kind = if self.estimate_lost {
                "estimate_lost"
            } else {
                "estimate_restored"
            };
            events.push((kind.into(), String::new()));
        }
        if out.flags.uncertified && !self.uncertified {
            events.push(("uncertified".into(), "an axis's gains break (4.14)".into()));
        }
        self.uncertified = out.flags.uncertified;
    }

    /// What the operator's hand does to the joystick at `t`.
    fn hand_input(&mut self, t: f64) -> HandInput {
        match &mut self.hand {
            Operator::Script(script) => script.at(t),
            Operator::Trainee {
                trainee,
                tracked,
                profile,
            } => {
                let actual = match *tracked {
                    Tracked::Force(k) => self.force[k],
                    Tracked::Coordinate(k) => self.coordinates[k],
                };
                let error = profile_at(profile, t) - actual;
                let handle = self.joystick.state().pose[trainee.axis];
                trainee.step(
                    t,
                    if error.is_finite() { error } else { 0.0 },
                    handle,
                    self.dt,
                )
            }
            _ => HandInput::default(),
        }
    }

    /// Hands tick `tick` to the recording (when the run records).
    fn record(
        &mut self,
        tick: u64,
        record: TickRecord<N>,
        out: &Outputs<N>,
        compute_us: f64,
    ) -> Result<(), ScenarioError> {
        let Some(recording) = &mut self.recording else {
            return Ok(());
        };
        recording.tick(RecordedTick {
            tick,
            record,
            compute_us,
            condition: out
                .force
                .as_ref()
                .map(|e| e.condition)
                .filter(|c| c.is_finite()),
            force_damped: out.flags.force_damped,
            force_saturated: out.flags.force_saturated,
            target_rate: out.target_rate,
            damping: out.master.axes.map(|a| a.damping),
            band: self.controller.gains().map(|g| [g.kp_min, g.kp_max]),
            joystick_velocity: self.joystick.state().velocity,
            contact_point_m: self.sim.contact().point_m.into(),
        })
    }

    /// Every metric of the scenario over the trace and the events.
    fn metrics(&self, sim_time_s: f64) -> Result<Vec<MetricResult>, ScenarioError> {
        let file = self.file;
        let mut results: Vec<MetricResult> = Vec::with_capacity(file.metrics.len());
        let mut identification: Option<Value> = None;
        for m in &file.metrics {
            let result = if m.kind == MetricKind::Identification {
                if identification.is_none() {
                    identification = Some(identify(
                        self.machine,
                        &self.trace,
                        m,
                        file.control_rate_hz,
                    )?);
                }
                metrics::identification(m, identification.as_ref().unwrap_or(&Value::Null))
            } else {
                metrics::evaluate(m, &self.trace, &self.events, sim_time_s)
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
        Ok(results)
    }

    /// The metrics over the trace, the trace's file (written beside them), the recording
    /// closed, the final state.
    fn finish(self) -> Result<RunResult, ScenarioError> {
        let file = self.file;
        let sim_time_s = self.ticks as f64 * self.dt;
        let trace = &self.trace;
        let (results, written) = std::thread::scope(|scope| {
            let writing = self.options.trace.as_deref().map(|path| {
                scope.spawn(move || {
                    trace
                        .write(path)
                        .map_err(|e| ScenarioError::Simulation(format!("{}: {e}", path.display())))
                })
            });
            let results = self.metrics(sim_time_s);
            let written = writing.map_or(Ok(()), |w| {
                w.join().unwrap_or_else(|_| {
                    Err(ScenarioError::Simulation(
                        "the trace's writer panicked".into(),
                    ))
                })
            });
            (results, written)
        });
        let (results, ()) = (results?, written?);
        let recorded = self.recording.map(RecordingThread::finish).transpose()?;
        let mut final_state_bits: Vec<u64> = self
            .sim
            .joints_rad()
            .iter()
            .chain(self.sim.joint_rates())
            .map(|v| v.to_bits())
            .collect();
        final_state_bits.extend(
            self.sim
                .pressures_pa()
                .iter()
                .flatten()
                .map(|p| p.to_bits()),
        );
        Ok(RunResult {
            scenario: file.name.clone(),
            // `run` names the model it built.
            load_model: FreeMotion::default(),
            load_model_file: None,
            sim_time_s,
            wall_time_s: self.started.elapsed().as_secs_f64(),
            metrics: results,
            events: self.events,
            final_state_bits,
            recorded,
            trace: self.options.keep_trace.then_some(self.trace),
        })
    }
}

impl<const N: usize> Operator<N> {
    /// The operator's own joint set-points at `t` from the start pose `q0`, where it gives
    /// them (set-point steps, random motion); `None` where the controller's are used.
    fn setpoints(&self, machine: &Machine, q0: &[f64; N], t: f64) -> Option<[f64; N]> {
        match self {
            Operator::Setpoints(steps) => {
                let mut q = *q0;
                for (at, j, delta) in steps {
                    if t >= *at {
                        q[*j] = q0[*j] + delta;
                    }
                }
                Some(q)
            }
            Operator::Random {
                amplitude_rad,
                ramp_s,
                periods_s,
                phases,
                sweep_rad_per_s,
                sweep_half_period_s: h,
            } => Some(std::array::from_fn(|j| {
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
            })),
            _ => None,
        }
    }
}

/// The simulated maglev joystick of `machine`, held by the hand model and idling on a soft
/// spring until the controller's first laws.
fn idle_joystick(machine: &Machine) -> Result<MaglevJoystick, ScenarioError> {
    let params = MaglevParams::from_description(&machine.joystick).ok_or_else(|| {
        ScenarioError::Simulation("the machine's joystick has no maglev parameters".into())
    })?;
    let idle = AxisLaw {
        stiffness: 600.0,
        damping: 60.0,
        offset: 0.0,
        detent: None,
    };
    Ok(MaglevJoystick::new(
        params,
        HandModel::default(),
        MasterCommand { axes: [idle; 6] },
    ))
}

/// Where the scenario starts the machine: its `start_joints_deg`, else home.
fn start_pose<const N: usize>(
    file: &ScenarioFile,
    machine: &Machine,
) -> Result<[f64; N], ScenarioError> {
    Ok(match &file.start_joints_deg {
        Some(q) => <[f64; N]>::try_from(q.iter().map(|v| v.to_radians()).collect::<Vec<_>>())
            .map_err(|_| {
                ScenarioError::Simulation(format!(
                    "start_joints_deg: {} angles for {N} joints",
                    q.len()
                ))
            })?,
        None => machine.home_rad().try_into().map_err(|_| shape())?,
    })
}

/// The run's recording at `path` (created here, so that a path that cannot be written
/// fails at once): starting now, saying which machine, scenario, seed, modes and free-motion
/// model it is of, with the machine file, its URDF and its GLB in the scenario's world
/// attached (built by the recording thread).
fn open_recording<const N: usize>(
    path: &std::path::Path,
    file: &ScenarioFile,
    options: &RunOptions,
    machine: &Machine,
    seed: u64,
    labels: &Labels,
) -> Result<RecordingSetup, ScenarioError> {
    let spec = options.machine.as_deref().unwrap_or(&file.machine);
    let load_model = options
        .load_model
        .as_ref()
        .map_or_else(|| file.load_model.clone(), LoadModelChoice::describe);
    let metadata = [
        ("machine", machine.id.clone()),
        ("scenario", file.name.clone()),
        ("seed", seed.to_string()),
        ("control_mode", file.mode.name().to_owned()),
        ("reflection", file.reflection.name().to_owned()),
        ("load_model", load_model),
        ("control_rate_hz", file.control_rate_hz.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v))
    .collect();
    Ok(RecordingSetup {
        path: path.to_owned(),
        file: hydrotwin_record::Recorder::create_file(path)?,
        info: RecordingInfo::now(metadata, Vec::new()),
        spec: spec.to_owned(),
        machine: machine.clone(),
        world: environment(file, machine),
        mode: topics::ControlMode {
            mode: Some(file.mode.name().to_owned()),
            reflection: Some(vec![file.reflection.name().to_owned(); 6]),
            scenario: Some(file.name.clone()),
            ..topics::ControlMode::default()
        },
        coordinates: labels.coordinates.iter().map(|c| (*c).to_owned()).collect(),
        period_s: 1.0 / file.control_rate_hz,
    })
}
