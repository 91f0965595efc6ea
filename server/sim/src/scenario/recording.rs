//! A run's recording, built off the simulation thread: the run hands each recorded tick's
//! numbers ([`RecordedTick`], a copy) and its events to a thread of its own, in batches
//! ([`BATCH`]: one wake of the thread per batch), which builds the
//! topics' messages (`/scene`, `/tf`, the machine, contact, joystick, control and loop topics)
//! and queues them on the [`Recorder`], whose writer thread compresses and writes them. The
//! queue is bounded and the run waits on it: nothing is lost.

use super::ScenarioError;
use super::tick::TickRecord;
use crate::described::{self, Scene};
use control_core::machine::Machine;
use control_core::sim::Environment;
use hydrotwin_record::topics::{self, Reading, readings};
use hydrotwin_record::{RecordSummary, Recorder, RecordingInfo};
use hydrotwin_scene::urdf::Frames;
use std::path::PathBuf;
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

/// Recorded ticks and events handed over at once (at 100 Hz, 0.16 s of the run): the
/// thread is woken once a batch, not once a tick (a wake is a system call on the run's
/// thread).
const BATCH: usize = 16;
/// Batches the run may be ahead of the recording thread (at 100 Hz, ten seconds of the run:
/// room for the thread's start).
const QUEUE: usize = 1024 / BATCH;
/// Messages the recorder's queue holds.
const RECORDED_MESSAGES: usize = 4096;

/// What the recording keeps of a recorded tick beside its [`TickRecord`].
#[derive(Clone, Debug)]
pub(super) struct RecordedTick<const N: usize> {
    /// The tick's number.
    pub tick: u64,
    /// The trace's record of it.
    pub record: TickRecord<N>,
    /// The controller's compute time, µs.
    pub compute_us: f64,
    /// The force estimate's condition number, when finite.
    pub condition: Option<f64>,
    /// The estimate was damped near a singularity / saturated.
    pub force_damped: bool,
    pub force_saturated: bool,
    /// The controller's target rate, operator coordinates per s.
    pub target_rate: [f64; N],
    /// Each joystick axis's commanded damping and stiffness band `[min, max]`.
    pub damping: [f64; 6],
    pub band: [[f64; 2]; 6],
    /// The handle's velocity, m/s and rad/s.
    pub joystick_velocity: [f64; 6],
    /// Where the environment touches the tool, C0, m.
    pub contact_point_m: [f64; 3],
}

/// What the run hands to the recording thread, in time order.
#[allow(
    clippy::large_enum_variant,
    reason = "nearly every item is a tick: moving one is a copy, boxing it an allocation"
)]
enum Item<const N: usize> {
    Tick(RecordedTick<N>),
    Event {
        at_ns: u64,
        kind: String,
        detail: String,
    },
}

/// The run's side of the recording thread.
pub(super) struct RecordingThread<const N: usize> {
    /// The items not handed over yet, in time order.
    batch: Vec<Item<N>>,
    sender: Option<SyncSender<Vec<Item<N>>>>,
    /// Batches the thread has emptied, to be filled again (no allocation once running).
    emptied: Receiver<Vec<Item<N>>>,
    thread: Option<JoinHandle<Result<RecordSummary, ScenarioError>>>,
}

impl<const N: usize> RecordingThread<N> {
    /// Starts the thread that writes `setup`'s recording: the machine's attachments and
    /// `/control/mode` first, then each tick and event the run hands it.
    pub(super) fn start(setup: RecordingSetup) -> Result<Self, ScenarioError> {
        let (sender, batches) = sync_channel(QUEUE);
        let (giving_back, emptied) = sync_channel(QUEUE + 1);
        let thread = std::thread::Builder::new()
            .name("scenario-recording".into())
            .spawn(move || MessageBuilder::open(setup)?.run(&batches, &giving_back))
            .map_err(|e| ScenarioError::Simulation(format!("the recording thread: {e}")))?;
        Ok(Self {
            batch: Vec::with_capacity(BATCH),
            sender: Some(sender),
            emptied,
            thread: Some(thread),
        })
    }

    /// Records a tick.
    pub(super) fn tick(&mut self, tick: RecordedTick<N>) -> Result<(), ScenarioError> {
        self.send(Item::Tick(tick))
    }

    /// Records an event on `/events` at `at_ns` (since the recording's start).
    pub(super) fn event(
        &mut self,
        at_ns: u64,
        kind: &str,
        detail: &str,
    ) -> Result<(), ScenarioError> {
        self.send(Item::Event {
            at_ns,
            kind: kind.to_owned(),
            detail: detail.to_owned(),
        })
    }

    /// Queues `item`, handing the batch over (waiting for room) once it is full; a thread
    /// that has stopped gives its error.
    fn send(&mut self, item: Item<N>) -> Result<(), ScenarioError> {
        self.batch.push(item);
        if self.batch.len() < BATCH {
            return Ok(());
        }
        self.hand_over()
    }

    /// Hands the batch to the thread, taking an emptied one (or a new one) to fill next.
    fn hand_over(&mut self) -> Result<(), ScenarioError> {
        let next = self
            .emptied
            .try_recv()
            .unwrap_or_else(|_| Vec::with_capacity(BATCH));
        let full = std::mem::replace(&mut self.batch, next);
        let sent = self
            .sender
            .as_ref()
            .is_some_and(|sender| sender.send(full).is_ok());
        if sent {
            Ok(())
        } else {
            self.join().and(Err(ScenarioError::Simulation(
                "the recording thread stopped".into(),
            )))
        }
    }

    /// Hands over what is left, then waits for the thread to record everything and to
    /// finish the file.
    pub(super) fn finish(mut self) -> Result<RecordSummary, ScenarioError> {
        if !self.batch.is_empty() {
            self.hand_over()?;
        }
        self.join()
    }

    fn join(&mut self) -> Result<RecordSummary, ScenarioError> {
        self.sender = None;
        let thread = self.thread.take().ok_or_else(|| {
            ScenarioError::Simulation("the recording thread has already stopped".into())
        })?;
        thread
            .join()
            .map_err(|_| ScenarioError::Simulation("the recording thread panicked".into()))?
    }
}

/// What the recording thread starts from: the file (created by the run), what the
/// recording says of itself (its attachments are built by the thread), and what it needs to
/// build the messages.
pub(super) struct RecordingSetup {
    pub path: PathBuf,
    pub file: std::fs::File,
    pub info: RecordingInfo,
    /// How the machine was named (a built-in's id or a file), for its attachment.
    pub spec: String,
    pub machine: Machine,
    pub world: Environment,
    /// The run's first `/control/mode`.
    pub mode: topics::ControlMode,
    /// The operator coordinates' names.
    pub coordinates: Vec<String>,
    /// The control period, s.
    pub period_s: f64,
}

/// The recording thread: builds each topic's message of a tick and queues it.
struct MessageBuilder {
    recorder: Recorder,
    start_unix_ns: u64,
    scene: Scene,
    /// When (recording time, ns) `/scene`'s fixed part is due again.
    scene_due_ns: u64,
    frames: Frames,
    coordinates: Vec<String>,
    period_s: f64,
}

impl MessageBuilder {
    /// Builds the attachments, the scene and the frames, and opens the recording.
    fn open(setup: RecordingSetup) -> Result<Self, ScenarioError> {
        let RecordingSetup {
            path,
            file,
            mut info,
            spec,
            machine,
            world,
            mode,
            coordinates,
            period_s,
        } = setup;
        info.attachments = described::machine_attachments(&spec, &machine, &world);
        let recorder = Recorder::from_file(file, &path, RECORDED_MESSAGES, &info)?;
        recorder.publish(0, &mode)?;
        Ok(Self {
            recorder,
            start_unix_ns: info.start_unix_ns,
            scene: Scene::new(&machine, &world),
            scene_due_ns: 0,
            frames: Frames::of(&machine),
            coordinates,
            period_s,
        })
    }

    fn run<const N: usize>(
        mut self,
        batches: &Receiver<Vec<Item<N>>>,
        giving_back: &SyncSender<Vec<Item<N>>>,
    ) -> Result<RecordSummary, ScenarioError> {
        for mut batch in batches {
            for item in batch.drain(..) {
                match item {
                    Item::Tick(tick) => self.tick(&tick)?,
                    Item::Event {
                        at_ns,
                        kind,
                        detail,
                    } => {
                        let stamp = self.start_unix_ns.saturating_add(at_ns);
                        self.recorder
                            .publish(at_ns, &topics::Log::event(&kind, &detail, stamp))?;
                    }
                }
            }
            // For the run to fill again; a run that has enough spare batches lets it go.
            let _ = giving_back.try_send(batch);
        }
        Ok(self.recorder.finish()?)
    }

    /// The recording's messages of one tick.
    fn tick<const N: usize>(&mut self, tick: &RecordedTick<N>) -> Result<(), ScenarioError> {
        let record = &tick.record;
        let r = &self.recorder;
        let at = super::build::ns(record.t_s);
        let stamp = self.start_unix_ns.saturating_add(at);
        let tilt = &record.machine.tilt;
        if at >= self.scene_due_ns {
            r.publish(at, &self.scene.fixed(stamp))?;
            self.scene_due_ns = at.saturating_add(Scene::FIXED_EVERY_NS);
        }
        let overlays =
            self.scene
                .overlays(&record.joints_measured_rad, &record.force, &record.target);
        r.publish(
            at,
            &self
                .scene
                .moving(&record.joints_measured_rad, &overlays, stamp),
        )?;
        r.publish(
            at,
            &described::transforms(
                &self.frames,
                &record.joints_measured_rad,
                Some((tilt.roll_rad, tilt.pitch_rad, tilt.heave_m)),
                stamp,
            ),
        )?;
        r.publish(
            at,
            &topics::Joints {
                measured_rad: readings(&record.joints_measured_rad),
                true_rad: Some(readings(&record.joints_rad)),
                rate_rad_per_s: Some(readings(&record.rates_rad_per_s)),
            },
        )?;
        r.publish(
            at,
            &topics::Pressures {
                measured_pa: topics::reading_pairs(&record.pressures_measured_pa),
                true_pa: Some(topics::reading_pairs(&record.pressures_pa)),
            },
        )?;
        r.publish(
            at,
            &topics::Tip {
                position_m: Some(record.tool_m.map(Reading)),
                tip_over_margin_m: Reading(record.tip_margin_m),
                base: Some(topics::BaseTilt::from(&record.machine.tilt)),
            },
        )?;
        r.publish(at, &topics::Pump::from(&record.machine.pump))?;
        r.publish(
            at,
            &topics::ContactEstimate {
                force: readings(&record.force),
                coordinates: self.coordinates.clone(),
                condition: tick.condition,
                damped: Some(tick.force_damped),
                saturated: Some(tick.force_saturated),
            },
        )?;
        r.publish(
            at,
            &topics::ContactTrue {
                force_n: Some(record.contact_n),
                point_m: Some(tick.contact_point_m),
                operator: readings(&record.true_force),
            },
        )?;
        r.publish(
            at,
            &topics::JoystickState {
                pose: record.joystick_pose,
                velocity: tick.joystick_velocity,
            },
        )?;
        r.publish(
            at,
            &topics::JoystickStiffness {
                stiffness: record.stiffness,
                damping: tick.damping,
                offset: record.offset,
                band: Some(tick.band),
            },
        )?;
        r.publish(
            at,
            &topics::ControlCommand {
                setpoints_rad: readings(&record.setpoints_rad),
                target: readings(&record.target),
                target_rate: Some(readings(&tick.target_rate)),
            },
        )?;
        r.publish(
            at,
            &topics::LoopTiming {
                tick: tick.tick,
                time_s: None,
                unix_time_ns: None,
                period_s: Some(self.period_s),
                compute_us: Some(tick.compute_us),
                commands_applied: None,
                since_start: None,
                recent: None,
            },
        )?;
        Ok(())
    }
}
