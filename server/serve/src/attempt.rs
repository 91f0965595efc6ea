//! A trainee's attempt at a scenario in a live session: the scenario's task (its world and
//! start pose, set up by the session; its timing and its sensor faults, run here), the
//! scripted operator replaced by whoever drives, scored by the scenario's own metrics
//! ([`Attempt`], the same evaluation as the scripted run's).
//!
//! The attempt begins at the first tick the machine is driven (the operator enabled) and
//! ends when the scenario's time is up (or the session closes first: kept, marked not
//! completed). While it runs, [`LiveAttempt::progress`] says how far it is and how each
//! metric stands; at its end the score, its incidents (e-stops, halts, tip-overs, stops hit,
//! faults injected) and the input log go to the catalog.
//!
//! The input log is what the loop was given: every command it applied, with its tick and
//! clock, and every tick's clock. [`rescore`] builds the same loop again and replays the
//! log through it tick by tick: the same inputs give the same score.

use crate::catalog::{AttemptEntry, Catalog};
use crate::launch::{BackendChoice, ControllerSetup, StartError, session_core_with};
use control_core::arm::{ArmJob, ArmKind};
use control_core::controller::TaskSpace;
use control_core::machine::Machine;
use hydrotwin_session::live::{Applied, SessionCommand, SessionEvent, SessionTick, Snapshot};
use hydrotwin_session::safety::SafetyState;
use hydrotwin_sim::identify::LoadModelChoice;
use hydrotwin_sim::scenario::compare::{Comparison, compare};
use hydrotwin_sim::scenario::{
    Attempt, EnergyBooks, Labels, MachineSignals, MetricKind, MetricResult, RunOptions, Scenario,
    TickRecord,
};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use std::sync::{Arc, Mutex};

/// How often the progress's metrics are evaluated again, in attempt seconds.
const PROGRESS_EVERY_S: f64 = 1.0;

/// What an attempt's session was started from: enough to build its loop again.
#[derive(Clone, Debug)]
pub struct AttemptSetup {
    /// The scenario.
    pub scenario: Scenario,
    /// The machine.
    pub machine: Machine,
    /// The loop's rate, Hz.
    pub rate_hz: f64,
    /// The simulated machine in the scenario's world.
    pub choice: BackendChoice,
    /// Its controller: the force estimate's free-motion model and the scenario's tuning.
    pub controller: ControllerSetup,
    /// Its loop is driven only by commands (no joystick gateway), so that its input log
    /// replays it.
    pub replayable: bool,
}

impl AttemptSetup {
    /// What the catalog keeps of it: `{scenario, machine, rate_hz, seed, load_model,
    /// hold_at_contact, force_gain}`.
    pub fn describe(&self) -> Value {
        let seed = match &self.choice {
            BackendChoice::Sim { seed, .. } => Some(*seed),
            BackendChoice::Hardware { .. } => None,
        };
        let load_model = match &self.controller.load_model {
            LoadModelChoice::Described(kind) => kind.name().to_owned(),
            LoadModelChoice::Identified { path, .. } => path.to_string_lossy().into_owned(),
        };
        json!({
            "scenario": self.scenario.file.name,
            "machine": self.machine.id,
            "rate_hz": self.rate_hz,
            "seed": seed,
            "load_model": load_model,
            "hold_at_contact": self.controller.hold_at_contact,
            "force_gain": self.controller.force_gain,
        })
    }

    /// The setup [`Self::describe`] wrote, built again (the scenario and machine by name).
    pub fn from_description(v: &Value) -> Result<Self, String> {
        let text = |k: &str| {
            v[k].as_str()
                .ok_or_else(|| format!("the attempt's setup has no {k}"))
        };
        let scenario =
            hydrotwin_sim::scenario::load(text("scenario")?).map_err(|e| e.to_string())?;
        let machine = hydrotwin_sim::machines::load(text("machine")?).map_err(|e| e.to_string())?;
        let rate_hz = v["rate_hz"]
            .as_f64()
            .ok_or("the attempt's setup has no rate_hz")?;
        let seed = v["seed"]
            .as_u64()
            .ok_or("the attempt's setup has no seed")?;
        let load_model = LoadModelChoice::parse(text("load_model")?)?;
        // The tuning as it was driven (a description from before it was kept: none).
        let controller = ControllerSetup {
            load_model,
            hold_at_contact: v["hold_at_contact"].as_bool().unwrap_or(false),
            force_gain: v["force_gain"].as_f64(),
        };
        Ok(Self {
            choice: crate::launch::simulated(&machine, Some(&scenario), Some(seed)),
            controller,
            scenario,
            machine,
            rate_hz,
            replayable: true,
        })
    }
}

/// A command the loop applied: in which tick, at which clock (ns since the loop started).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LoggedCommand {
    /// The tick.
    pub tick: u64,
    /// The loop's clock.
    pub now_ns: u64,
    /// The command.
    pub command: SessionCommand,
}

/// What an instructor does to a live attempt.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AttemptControl {
    /// Its clock stops and its ticks are not scored (the server also halts the machine).
    Pause,
    /// Its clock goes on (the operator enables again to drive).
    Resume,
    /// It ends now, scored as it stands (not completed).
    End,
    /// The scenario starts again: the machine and its world as at the start (the server also
    /// restarts the simulation), an attempt under way ended, a new one waiting.
    Restart,
}

/// An instructor's control, before the first tick numbered `tick` or later was scored.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LoggedControl {
    /// The tick it came before.
    pub tick: u64,
    /// What.
    pub control: AttemptControl,
}

/// What a session's loop was given from its first tick: each tick's number and clock, every
/// command applied (in the order applied), and the instructor's controls of the attempt.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct InputLog {
    /// `(tick, clock ns)` of every tick, in order.
    pub steps: Vec<(u64, u64)>,
    /// The commands, in the order applied.
    pub commands: Vec<LoggedCommand>,
    /// The controls, in the order given.
    pub controls: Vec<LoggedControl>,
}

impl InputLog {
    const MAGIC: &'static [u8] = b"hydrotwin-inputs-1\n";

    /// The log as bytes: the magic line, the tick count and each tick's number and clock as
    /// LEB128 differences from the one before, then the commands and the controls as CBOR
    /// (every number as it was, to the bit: JSON's decimal floats need not read back
    /// exactly).
    pub fn encode(&self) -> Vec<u8> {
        let mut steps = StepLog::default();
        for &(tick, ns) in &self.steps {
            steps.push(tick, ns);
        }
        steps.encode_with(&self.commands, &self.controls)
    }

    /// [`Self::encode`]'s bytes read back.
    pub fn decode(bytes: &[u8]) -> Result<Self, String> {
        let mut rest = bytes
            .strip_prefix(Self::MAGIC)
            .ok_or("not an input log (its first line)")?;
        let count = read_leb128(&mut rest)?;
        let mut steps = Vec::with_capacity(usize::try_from(count).unwrap_or(0).min(1 << 24));
        let mut last = (0u64, 0u64);
        for _ in 0..count {
            let tick = last.0.wrapping_add(read_leb128(&mut rest)?);
            let ns = last.1.wrapping_add(read_leb128(&mut rest)?);
            last = (tick, ns);
            steps.push(last);
        }
        let (commands, controls) =
            ciborium::from_reader(rest).map_err(|e| format!("the input log's commands: {e}"))?;
        Ok(Self {
            steps,
            commands,
            controls,
        })
    }
}

/// An input log's ticks as they come, already as [`InputLog::encode`] writes them (LEB128
/// differences: about 4 bytes a tick, a quarter of the ticks as numbers).
#[derive(Debug, Default)]
struct StepLog {
    bytes: Vec<u8>,
    count: u64,
    last: (u64, u64),
}

impl StepLog {
    fn push(&mut self, tick: u64, ns: u64) {
        leb128(&mut self.bytes, tick.wrapping_sub(self.last.0));
        leb128(&mut self.bytes, ns.wrapping_sub(self.last.1));
        self.last = (tick, ns);
        self.count += 1;
    }

    /// The whole log: the magic line, the tick count, the ticks, then the commands and the
    /// controls as CBOR.
    fn encode_with(&self, commands: &[LoggedCommand], controls: &[LoggedControl]) -> Vec<u8> {
        let mut out = InputLog::MAGIC.to_vec();
        leb128(&mut out, self.count);
        out.extend_from_slice(&self.bytes);
        // Writing to a Vec cannot fail.
        let _ = ciborium::into_writer(&(commands, controls), &mut out);
        out
    }
}

fn leb128(out: &mut Vec<u8>, mut v: u64) {
    loop {
        let byte = (v & 0x7f) as u8;
        v >>= 7;
        if v == 0 {
            out.push(byte);
            return;
        }
        out.push(byte | 0x80);
    }
}

fn read_leb128(bytes: &mut &[u8]) -> Result<u64, String> {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let (&byte, rest) = bytes.split_first().ok_or("the input log ends early")?;
        *bytes = rest;
        v |= u64::from(byte & 0x7f) << shift;
        if byte & 0x80 == 0 {
            return Ok(v);
        }
    }
    Err("a number in the input log is too long".into())
}

/// Something that happened in an attempt that an instructor wants to see.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Incident {
    /// Seconds since the attempt began.
    pub t_s: f64,
    /// `e_stop`, `instability_halt`, `stream_lost`, `machine_fault`, `tip_over`,
    /// `end_stop`, `fell_over` or `fault_injected`.
    pub kind: String,
    /// In words.
    pub detail: String,
}

/// An attempt's outcome.
#[derive(Clone, Debug, PartialEq)]
pub struct Scored {
    /// Every metric scored live, in the scenario's order.
    pub metrics: Vec<MetricResult>,
    /// What happened.
    pub incidents: Vec<Incident>,
    /// Seconds driven.
    pub elapsed_s: f64,
    /// The scenario's whole time was driven.
    pub completed: bool,
}

impl Scored {
    /// Every metric passed and the task was driven to its end.
    pub fn passed(&self) -> bool {
        self.completed && !self.metrics.is_empty() && self.metrics.iter().all(|m| m.passed)
    }

    /// `{name: {kind, value, min, max, passed}}`, in the scenario's order.
    pub fn metrics_json(&self) -> Value {
        Value::Object(
            self.metrics
                .iter()
                .map(|m| (m.name.clone(), m.to_json()))
                .collect(),
        )
    }
}

/// The ticks of an attempt made into the scenario's trace, on an arm of `N` joints.
trait Scoring: Send {
    /// One tick of the session (its first driven tick begins the attempt).
    fn snapshot(&mut self, s: &Snapshot);
    /// Something the machine did.
    fn event(&mut self, e: &SessionEvent);
    /// The attempt so far.
    fn attempt(&self) -> &Attempt;
    /// When it began: the session time of its first tick, s (`None`: not yet).
    fn began_s(&self) -> Option<f64>;
    /// Session time less attempt time now, s (`None` before the attempt's first tick).
    fn clock_offset_s(&self) -> Option<f64>;
    /// Its incidents so far.
    fn incidents(&self) -> &[Incident];
    /// A command the loop applied (a fault injected is an incident).
    fn applied(&mut self, a: &Applied);
    /// Paused (its ticks not scored, its clock stopped) or going on.
    fn pause(&mut self, paused: bool);
    /// The attempt, its trace whole.
    fn into_attempt(self: Box<Self>) -> Attempt;
}

/// [`Scoring`] on a machine's arm.
struct ArmScoring<const N: usize, T> {
    attempt: Attempt,
    machine: Machine,
    task: T,
    coordinates: Vec<&'static str>,
    record: TickRecord<N>,
    dt_s: f64,
    start_tick: Option<u64>,
    /// Session time less attempt time at the start of the ticks now scored, s (it grows by
    /// each pause and each tick the loop skipped).
    offset_s: f64,
    /// Ticks scored so far.
    steps: u64,
    /// Paused by the instructor.
    paused: bool,
    /// Its machine events before the attempt's first tick was seen (kept from that tick on).
    pending: Vec<SessionEvent>,
    energy_start: control_core::sim::EnergyAudit,
    last_safety: Option<SafetyState>,
    incidents: Vec<Incident>,
}

impl<const N: usize, T: TaskSpace<N>> ArmScoring<N, T> {
    /// Seconds into the attempt of the tick that began at session time `time_s`, if that
    /// tick is one of the attempt's.
    fn t_of(&self, time_s: f64) -> Option<f64> {
        self.start_tick?;
        let t = time_s - self.offset_s;
        (!self.paused && t >= -1e-9 && t + self.dt_s <= self.attempt.duration_s() + 1e-9)
            .then_some(t)
    }

    fn keep_event(&mut self, e: &SessionEvent) {
        let Some(t) = self.t_of(e.time_s) else { return };
        let (kind, detail) = (e.event.kind(), e.event.detail(&self.machine));
        self.attempt.event(t, kind, detail.clone());
        if matches!(kind, "tip_over" | "end_stop" | "fell_over") {
            self.incidents.push(Incident {
                t_s: t,
                kind: kind.to_owned(),
                detail,
            });
        }
    }
}

impl<const N: usize, T: TaskSpace<N>> Scoring for ArmScoring<N, T> {
    fn snapshot(&mut self, s: &Snapshot) {
        if self.attempt.is_over() {
            return;
        }
        let Some(truth) = s.truth else { return };
        if self.start_tick.is_none() {
            if s.safety != SafetyState::Running {
                self.pending.retain(|e| e.time_s >= s.time_s);
                return;
            }
            self.start_tick = Some(s.tick);
            self.offset_s = s.time_s;
            self.energy_start = truth.energy;
            for e in std::mem::take(&mut self.pending) {
                self.keep_event(&e);
            }
        }
        if self.paused {
            return;
        }
        // The attempt's clock counts the ticks scored: a pause or a skipped tick does not
        // move it.
        self.offset_s = s.time_s - self.steps as f64 * self.dt_s;
        self.steps += 1;
        let t_s = self.steps as f64 * self.dt_s;
        if self.last_safety != Some(s.safety) {
            let incident = match s.safety {
                SafetyState::EStopped => Some(("e_stop", "the e-stop latched")),
                SafetyState::Unstable => Some((
                    "instability_halt",
                    "the oscillation monitor halted the force loop",
                )),
                SafetyState::StreamLost => Some((
                    "stream_lost",
                    "the operator's input went silent with the deadman held",
                )),
                SafetyState::MachineFault => Some(("machine_fault", "the machine faulted")),
                _ => None,
            };
            if let Some((kind, detail)) = incident {
                self.incidents.push(Incident {
                    t_s: t_s - self.dt_s,
                    kind: kind.into(),
                    detail: detail.into(),
                });
            }
            self.last_safety = Some(s.safety);
        }
        let first = |v: &[f64]| -> [f64; N] { std::array::from_fn(|j| v[j]) };
        let r = &mut self.record;
        r.t_s = t_s;
        let q = first(&truth.joints_rad);
        if let Ok(c) = self.task.task_of(&q) {
            r.coordinates = c;
        }
        r.target = first(&s.target);
        r.joints_rad = q;
        r.joints_measured_rad = first(&s.joints_rad);
        r.pressures_pa = std::array::from_fn(|j| truth.pressures_pa[j]);
        r.pressures_measured_pa = std::array::from_fn(|j| s.pressures_pa[j]);
        r.force = first(&s.force);
        // No contact is exactly none, as the scripted run keeps it.
        r.true_force = if truth.contact_n == [0.0; 3] {
            [0.0; N]
        } else {
            first(&s.true_force)
        };
        r.joystick_pose = s.joystick.pose;
        r.stiffness = s.joystick_laws.map(|l| l[0]);
        r.offset = s.joystick_laws.map(|l| l[2]);
        r.tip_margin_m = s.tip_over_margin_m;
        r.tool_m = truth.tool_m;
        r.contact_n = truth.contact_n;
        r.setpoints_rad = first(&s.setpoints_rad);
        r.oscillating = s.safety == SafetyState::Unstable;
        r.rates_rad_per_s = first(&truth.rates_rad_per_s);
        r.spools = first(&truth.spools);
        r.at_stop = first(&truth.at_stop);
        r.machine = MachineSignals {
            pump: s.pump.unwrap_or_default(),
            tilt: s.base_tilt.unwrap_or_default(),
            payload_kg: truth.payload_kg,
        };
        r.books = EnergyBooks {
            now: truth.energy,
            start: self.energy_start,
            environment_held_j: truth.environment_held_j,
        };
        let labels = Labels {
            coordinates: &self.coordinates,
            targets: &self.coordinates,
        };
        self.attempt.tick(&self.record, &labels);
    }

    fn event(&mut self, e: &SessionEvent) {
        if self.start_tick.is_some() {
            self.keep_event(e);
        } else if self.pending.len() < 256 {
            self.pending.push(*e);
        }
    }

    fn attempt(&self) -> &Attempt {
        &self.attempt
    }

    fn began_s(&self) -> Option<f64> {
        self.start_tick.map(|t| t as f64 * self.dt_s)
    }

    fn clock_offset_s(&self) -> Option<f64> {
        self.start_tick.map(|_| self.offset_s)
    }

    fn incidents(&self) -> &[Incident] {
        &self.incidents
    }

    fn pause(&mut self, paused: bool) {
        self.paused = paused;
    }

    fn into_attempt(self: Box<Self>) -> Attempt {
        self.attempt
    }

    fn applied(&mut self, a: &Applied) {
        if let SessionCommand::InjectFault {
            channel,
            kind,
            duration_s,
        } = a.command
            && a.refused.is_none()
            && let Some(t) = self.t_of(a.tick as f64 * self.dt_s)
        {
            self.incidents.push(Incident {
                t_s: t,
                kind: "fault_injected".into(),
                detail: format!("{channel:?} {kind:?} for {duration_s:.1} s"),
            });
        }
    }
}

/// Builds the [`Scoring`] of a machine's arm.
struct ScoringOf<'a> {
    scenario: &'a Scenario,
    rate_hz: f64,
}

impl ArmJob for ScoringOf<'_> {
    type Output = Box<dyn Scoring>;

    fn run<const N: usize, A: ArmKind<N>>(self, machine: &Machine, arm: A) -> Self::Output {
        let coordinates: Vec<&'static str> = machine
            .task_coordinates()
            .iter()
            .map(|c| c.name())
            .collect();
        let labels = Labels {
            coordinates: &coordinates,
            targets: &coordinates,
        };
        let attempt = Attempt::new::<N>(self.scenario, &labels);
        Box::new(ArmScoring::<N, _> {
            attempt,
            machine: machine.clone(),
            task: arm.task(),
            coordinates,
            record: TickRecord::blank(),
            dt_s: 1.0 / self.rate_hz,
            start_tick: None,
            offset_s: 0.0,
            steps: 0,
            paused: false,
            pending: Vec::new(),
            energy_start: control_core::sim::EnergyAudit::default(),
            last_safety: None,
            incidents: Vec::new(),
        })
    }
}

/// The scoring of `setup`'s attempt from its first tick.
fn scoring(setup: &AttemptSetup) -> Box<dyn Scoring> {
    setup.machine.on_arm(ScoringOf {
        scenario: &setup.scenario,
        rate_hz: setup.rate_hz,
    })
}

fn scored(scoring: &dyn Scoring) -> Scored {
    let attempt = scoring.attempt();
    Scored {
        metrics: attempt.score(),
        incidents: scoring.incidents().to_vec(),
        elapsed_s: attempt.elapsed_s(),
        completed: attempt.is_over(),
    }
}

/// The scenario's sensor faults as the commands that inject them, with their start times
/// (s into the attempt), for a machine of `dof` joints.
fn faults(scenario: &Scenario, dof: usize) -> Vec<(f64, SessionCommand)> {
    scenario
        .file
        .faults
        .iter()
        .filter_map(|f| {
            let fault = hydrotwin_sim::scenario::fault(f, dof).ok()?;
            Some((
                fault.start_s,
                SessionCommand::InjectFault {
                    channel: fault.channel,
                    kind: fault.kind,
                    duration_s: fault.end_s - fault.start_s,
                },
            ))
        })
        .collect()
}

/// Where an attempt stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Stage {
    /// The machine has not been driven yet.
    Waiting,
    /// It is being driven.
    Running,
    /// Its time is up: scored and kept.
    Scored,
}

/// Where a live attempt's outcome goes.
pub struct AttemptSink {
    /// The catalog.
    pub catalog: Arc<Catalog>,
    /// This server run.
    pub server: String,
    /// The session.
    pub session: String,
    /// Who drives.
    pub trainee: Option<String>,
    /// The session's recording in the catalog, if any.
    pub recording: Option<i64>,
    /// The session's start, ms since the Unix epoch.
    pub started_ms: i64,
}

/// An instructor's note on an attempt.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Note {
    /// Seconds into the attempt (`None`: written after it).
    pub t_s: Option<f64>,
    /// When, ms since the Unix epoch.
    pub at_ms: i64,
    /// Who wrote it.
    pub by: String,
    /// What.
    pub text: String,
}

/// What an instructor asks of a live attempt, by whom.
#[derive(Clone, Debug, PartialEq)]
pub enum Instruction {
    /// A control.
    Control(AttemptControl),
    /// A note.
    Note(String),
}

/// Where an instructor's instructions to a live attempt go, with who gives them.
pub type Instructor = std::sync::mpsc::Sender<(Instruction, String)>;

/// How an attempt ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Ending {
    /// The scenario's time was up.
    TimeUp,
    /// The instructor ended it.
    Ended,
    /// The session closed first.
    SessionClosed,
    /// The instructor restarted the scenario.
    Restarted,
}

impl Ending {
    fn name(self) -> &'static str {
        match self {
            Self::TimeUp => "time_up",
            Self::Ended => "ended_by_instructor",
            Self::SessionClosed => "session_closed",
            Self::Restarted => "restarted",
        }
    }
}

/// A scenario session's attempt, fed by the session's bridge thread.
pub struct LiveAttempt {
    setup: AttemptSetup,
    scoring: Box<dyn Scoring>,
    /// The input log: its ticks (encoded as they come), the commands, the controls.
    steps: StepLog,
    commands: Vec<LoggedCommand>,
    controls: Vec<LoggedControl>,
    /// Snapshots the loop dropped so far (its log starts at the session's first tick: any
    /// dropped one is a gap in it).
    dropped: u64,
    faults: Vec<(f64, SessionCommand)>,
    next_fault: usize,
    stage: Stage,
    next_progress_s: f64,
    progress: Arc<Mutex<Value>>,
    sink: AttemptSink,
    instructions: std::sync::mpsc::Receiver<(Instruction, String)>,
    instructor: Instructor,
    notes: Vec<Note>,
    paused: bool,
    /// The tick of the last snapshot seen.
    last_tick: Option<u64>,
}

impl LiveAttempt {
    /// The attempt of a session started from `setup`, kept through `sink`.
    pub fn new(setup: AttemptSetup, sink: AttemptSink) -> Self {
        let scoring = scoring(&setup);
        let faults = faults(&setup.scenario, setup.machine.joints.len());
        let (instructor, instructions) = std::sync::mpsc::channel();
        let attempt = Self {
            instructions,
            instructor,
            notes: Vec::new(),
            paused: false,
            last_tick: None,
            progress: Arc::new(Mutex::new(Value::Null)),
            scoring,
            steps: StepLog::default(),
            commands: Vec::new(),
            controls: Vec::new(),
            dropped: 0,
            faults,
            next_fault: 0,
            stage: Stage::Waiting,
            next_progress_s: 0.0,
            setup,
            sink,
        };
        attempt.publish(None);
        attempt
    }

    /// Its progress as the session describes it ([`Self::publish`]), shared.
    pub fn progress(&self) -> Arc<Mutex<Value>> {
        Arc::clone(&self.progress)
    }

    /// Where an instructor's controls and notes go (with who gives them), taken by the
    /// bridge thread before its next tick.
    pub fn instructor(&self) -> Instructor {
        self.instructor.clone()
    }

    /// The instructions that have come, applied before the next tick is scored.
    fn take_instructions(&mut self, dropped: u64) {
        while let Ok((instruction, by)) = self.instructions.try_recv() {
            if instruction == Instruction::Control(AttemptControl::Restart) {
                self.restart(by, dropped);
                continue;
            }
            if self.stage == Stage::Scored {
                continue;
            }
            let t_s = (self.stage == Stage::Running).then(|| self.scoring.attempt().elapsed_s());
            match instruction {
                Instruction::Note(text) => self.notes.push(Note {
                    t_s,
                    at_ms: crate::catalog::now_ms(),
                    by,
                    text,
                }),
                Instruction::Control(control) => {
                    let tick = self.last_tick.map_or(0, |t| t + 1);
                    self.controls.push(LoggedControl { tick, control });
                    self.notes.push(Note {
                        t_s,
                        at_ms: crate::catalog::now_ms(),
                        by,
                        text: format!("{control:?}").to_lowercase(),
                    });
                    match control {
                        AttemptControl::Pause | AttemptControl::Resume => {
                            self.paused = control == AttemptControl::Pause;
                            self.scoring.pause(self.paused);
                            // The next scored tick publishes again: the clock's offset has
                            // grown by the pause.
                            self.next_progress_s = 0.0;
                            self.publish(None);
                        }
                        AttemptControl::End if self.stage == Stage::Running => {
                            self.finish(Ending::Ended, dropped);
                        }
                        AttemptControl::End | AttemptControl::Restart => {}
                    }
                }
            }
        }
    }

    /// The scenario starts again: an attempt under way is kept (ended by the restart), and
    /// a new one waits for the next driven tick. The log goes on from the session's first
    /// tick (the restart in it), so that the new attempt replays too.
    fn restart(&mut self, by: String, dropped: u64) {
        let t_s = (self.stage == Stage::Running).then(|| self.scoring.attempt().elapsed_s());
        if self.stage == Stage::Running {
            self.notes.push(Note {
                t_s,
                at_ms: crate::catalog::now_ms(),
                by,
                text: "restart".into(),
            });
            self.finish(Ending::Restarted, dropped);
        }
        let tick = self.last_tick.map_or(0, |t| t + 1);
        self.controls.push(LoggedControl {
            tick,
            control: AttemptControl::Restart,
        });
        self.scoring = scoring(&self.setup);
        self.stage = Stage::Waiting;
        self.paused = false;
        self.notes.clear();
        self.next_fault = 0;
        self.next_progress_s = 0.0;
        self.publish(None);
    }

    /// A command the loop applied.
    pub fn applied(&mut self, a: &Applied) {
        self.commands.push(LoggedCommand {
            tick: a.tick,
            now_ns: a.now_ns,
            command: a.command,
        });
        if self.stage != Stage::Scored {
            self.scoring.applied(a);
        }
    }

    /// A machine event.
    pub fn event(&mut self, e: &SessionEvent) {
        if self.stage != Stage::Scored {
            self.scoring.event(e);
        }
    }

    /// One tick's snapshot (every tick, in order; `dropped`: the loop's count of snapshots
    /// it dropped so far). Returns the commands due now (the scenario's faults).
    pub fn snapshot(&mut self, s: &Snapshot, dropped: u64) -> Vec<SessionCommand> {
        self.take_instructions(dropped);
        // Every tick, scored or not: a restarted scenario's next attempt replays from the
        // session's first.
        self.steps.push(s.tick, s.loop_ns);
        self.last_tick = Some(s.tick);
        self.dropped = dropped;
        if self.stage == Stage::Scored {
            return Vec::new();
        }
        self.scoring.snapshot(s);
        let attempt = self.scoring.attempt();
        let elapsed = attempt.elapsed_s();
        let mut due = Vec::new();
        if self.stage == Stage::Waiting && self.scoring.began_s().is_some() {
            self.stage = Stage::Running;
        }
        if self.stage == Stage::Running {
            while let Some((at, command)) = self.faults.get(self.next_fault).copied()
                && at <= elapsed + 1e-9
            {
                due.push(command);
                self.next_fault += 1;
            }
            if attempt.is_over() {
                self.finish(Ending::TimeUp, dropped);
            } else if elapsed >= self.next_progress_s {
                self.next_progress_s = elapsed + PROGRESS_EVERY_S;
                self.publish(None);
            }
        }
        due
    }

    /// The tick of the last snapshot it was given.
    pub fn last_tick(&self) -> Option<u64> {
        self.last_tick
    }

    /// The session closes: an attempt under way is kept as it stands (not completed).
    pub fn close(&mut self, dropped: u64) {
        self.take_instructions(dropped);
        if self.stage == Stage::Running {
            self.finish(Ending::SessionClosed, dropped);
        }
    }

    fn finish(&mut self, ending: Ending, dropped: u64) {
        let completed = ending == Ending::TimeUp;
        self.stage = Stage::Scored;
        let score = scored(self.scoring.as_ref());
        self.dropped = dropped;
        let complete_log = self.setup.replayable && dropped == 0;
        let inputs = complete_log.then(|| self.steps.encode_with(&self.commands, &self.controls));
        let entry = AttemptEntry {
            server: &self.sink.server,
            session: &self.sink.session,
            trainee: self.sink.trainee.as_deref(),
            scenario: &self.setup.scenario.file.name,
            started_ms: self.sink.started_ms
                + (self.scoring.began_s().unwrap_or(0.0) * 1e3).round() as i64,
            elapsed_s: score.elapsed_s,
            completed: completed && score.completed,
            passed: score.passed(),
            metrics: &score.metrics,
            incidents: &json!(score.incidents),
            recording: self.sink.recording,
            setup: &self.setup.describe(),
            inputs: inputs.as_deref(),
            ended: ending.name(),
            notes: &json!(self.notes),
        };
        let id = match self.sink.catalog.add_attempt(&entry) {
            Ok(id) => Some(id),
            Err(why) => {
                tracing::error!(error = %why, "the attempt's score was not kept");
                None
            }
        };
        let verdict = if score.passed() { "passed" } else { "failed" };
        let _ = self.sink.catalog.log_event(
            &self.sink.server,
            Some(&self.sink.session),
            ("server", "training"),
            "attempt scored",
            &format!(
                "{}: {}",
                self.setup.scenario.file.name,
                self.sink.trainee.as_deref().unwrap_or("no trainee")
            ),
            &format!("{verdict} ({})", ending.name().replace('_', " ")),
        );
        self.publish(id.map(|id| (id, score)));
    }

    /// Writes the progress: `{stage, scenario, elapsed_s, duration_s, metrics, passed,
    /// incidents, attempt}` (`attempt`: its catalog id once kept).
    fn publish(&self, kept: Option<(i64, Scored)>) {
        let attempt = self.scoring.attempt();
        let (id, score) = match kept {
            Some((id, score)) => (Some(id), score),
            None => (None, scored(self.scoring.as_ref())),
        };
        let stage = match self.stage {
            Stage::Waiting => "waiting",
            Stage::Running => "running",
            Stage::Scored => "scored",
        };
        let value = json!({
            "stage": stage,
            "paused": self.paused,
            "notes": self.notes,
            "scenario": attempt.scenario(),
            "elapsed_s": attempt.elapsed_s(),
            "duration_s": attempt.duration_s(),
            "metrics": score.metrics_json(),
            "unscored": attempt.unscored(),
            "passed": (self.stage == Stage::Scored).then(|| score.passed()),
            "incidents": score.incidents,
            "dropped_ticks": self.dropped,
            "attempt": id,
            "clock_offset_s": self.scoring.clock_offset_s(),
            "targets": targets(&self.setup.scenario),
        });
        if let Ok(mut p) = self.progress.lock() {
            *p = value;
        }
    }
}

/// What the scenario's task asks the trainee to follow, shown while it is driven: each
/// `rms_error` metric's profile `[[t_s, value], …]` (attempt time) of a force along a
/// coordinate, `[{metric, signal, coordinate, profile}]`.
fn targets(scenario: &Scenario) -> Value {
    scenario
        .file
        .metrics
        .iter()
        .filter(|m| m.kind == MetricKind::RmsError && !m.profile.is_empty())
        .filter_map(|m| {
            let coordinate = m
                .signal
                .strip_prefix("true_force:")
                .or_else(|| m.signal.strip_prefix("force:"))?;
            Some(json!({
                "metric": m.name,
                "signal": m.signal,
                "coordinate": coordinate,
                "profile": m.profile,
            }))
        })
        .collect()
}

/// Why an attempt cannot be scored again.
#[derive(Debug, thiserror::Error)]
pub enum RescoreError {
    /// Its loop could not be built.
    #[error(transparent)]
    Start(#[from] StartError),
    /// Its setup or log is not readable.
    #[error("{0}")]
    Invalid(String),
}

/// Scores the attempt of `setup` again from its input log: the loop built as the session
/// built it, each tick's commands applied at their tick and clock, then the tick stepped,
/// its snapshot and events scored as live.
pub fn rescore(setup: &AttemptSetup, log: &InputLog) -> Result<Scored, RescoreError> {
    replayed(setup, log).map(|s| scored(s.as_ref()))
}

/// The attempt of `setup` replayed from its input log, its trace whole (the report's plots).
pub fn replay(setup: &AttemptSetup, log: &InputLog) -> Result<Attempt, RescoreError> {
    replayed(setup, log).map(Scoring::into_attempt)
}

/// The attempt of `setup`, replayed from its input log, beside the scenario's reference
/// run (its scripted operator on the same machine, seed and free-motion model): what the
/// attempt page overlays ([`compare`]), and the reference run's metrics. The two run side
/// by side.
pub fn compared(
    setup: &AttemptSetup,
    log: &InputLog,
) -> Result<(Comparison, Vec<MetricResult>), RescoreError> {
    let seed = match &setup.choice {
        BackendChoice::Sim { seed, .. } => Some(*seed),
        BackendChoice::Hardware { .. } => None,
    };
    let options = RunOptions {
        machine: Some(setup.machine.id.clone()),
        seed,
        load_model: Some(setup.controller.load_model.clone()),
        keep_trace: true,
        ..RunOptions::default()
    };
    let (attempt, reference) = std::thread::scope(|scope| {
        let reference = scope.spawn(|| hydrotwin_sim::scenario::run(&setup.scenario, &options));
        let attempt = replay(setup, log);
        let reference = reference.join().unwrap_or_else(|_| {
            Err(hydrotwin_sim::scenario::ScenarioError::Simulation(
                "the reference run panicked".into(),
            ))
        });
        (attempt, reference)
    });
    let reference =
        reference.map_err(|e| RescoreError::Invalid(format!("the reference run: {e}")))?;
    let trace = reference
        .trace
        .as_ref()
        .ok_or_else(|| RescoreError::Invalid("the reference run kept no trace".into()))?;
    Ok((
        compare(&setup.scenario, attempt?.trace(), trace),
        reference.metrics,
    ))
}

/// [`rescore`]'s replay: the scoring as it stood at the log's end.
fn replayed(setup: &AttemptSetup, log: &InputLog) -> Result<Box<dyn Scoring>, RescoreError> {
    let mut core: Box<dyn SessionTick> = session_core_with(
        &setup.machine,
        setup.rate_hz,
        setup.choice.clone(),
        None,
        &setup.controller,
    )?;
    let mut scoring = scoring(setup);
    // An attempt ended by the instructor takes no more ticks (until a restart begins the
    // next); the loop goes on through every tick of the log either way.
    let mut ended = false;
    let mut commands = log.commands.iter().peekable();
    let mut controls = log.controls.iter().peekable();
    for &(tick, now_ns) in &log.steps {
        while let Some(c) = controls.next_if(|c| c.tick <= tick) {
            match c.control {
                AttemptControl::Pause => scoring.pause(true),
                AttemptControl::Resume => scoring.pause(false),
                AttemptControl::End => ended = true,
                AttemptControl::Restart => {
                    scoring = self::scoring(setup);
                    ended = false;
                }
            }
        }
        while let Some(c) = commands.next_if(|c| c.tick <= tick) {
            let applied = core.apply(c.command, c.tick, c.now_ns);
            if !ended {
                scoring.applied(&applied);
            }
        }
        let snapshot = core.step(tick, now_ns);
        while let Some(event) = core.take_event() {
            if !ended {
                scoring.event(&SessionEvent {
                    time_s: snapshot.time_s,
                    event,
                });
            }
        }
        if !ended {
            scoring.snapshot(&snapshot);
        }
    }
    Ok(scoring)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_input_log_reads_back_as_written() {
        let log = InputLog {
            steps: vec![(0, 120), (1, 1_000_180), (3, 3_000_020), (4, u64::MAX)],
            commands: vec![LoggedCommand {
                tick: 1,
                now_ns: 1_000_100,
                command: SessionCommand::Joystick {
                    pose: [0.01, 0.0, -0.02, 0.0, 0.0, 0.1],
                    velocity: [0.0; 6],
                    deadman: true,
                },
            }],
            controls: vec![LoggedControl {
                tick: 3,
                control: AttemptControl::Pause,
            }],
        };
        let bytes = log.encode();
        assert_eq!(InputLog::decode(&bytes), Ok(log));
        assert!(InputLog::decode(b"not a log").is_err());
        assert!(InputLog::decode(&bytes[..InputLog::MAGIC.len() + 3]).is_err());
    }
}
