//! A session as the web side sees it: its description, a command sender, and a broadcast of
//! frames (every topic's JSON) fed by a bridge thread. A live session's bridge owns the loop's
//! handle and publishes its snapshots at the streaming rate; a replay's bridge reads an MCAP
//! recording and publishes its messages at their recorded pace: one streaming path for both.

use hydrotwin_record::Recorder;
use hydrotwin_record::topics::{Message as _, Topic};
use hydrotwin_scene::urdf::Frames;
use hydrotwin_session::live::{
    Applied, Commander, SessionCommand, SessionEvent, SessionHandle, Snapshot,
};
use hydrotwin_session::plausibility::channel_names;
use serde::Serialize;
use serde_json::{Value, json};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::sync::mpsc::RecvTimeoutError;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::broadcast;

/// One instant of a session on every streamed topic.
#[derive(Debug)]
pub struct Frame {
    /// Session time, ns.
    pub timestamp_ns: u64,
    /// `(topic, JSON payload)`.
    pub messages: Vec<(Topic, Vec<u8>)>,
}

/// The topics a live session streams, in channel order (`/machine/pump`, `/contact/true`,
/// the tool point and the base's tilt on `/machine/tip` and the true joints and pressures come
/// from simulated machines, whose truth is known; NaN is `null`).
/// `/events` carries the machine's events (a stop reached, a tip-over, a fault) as they
/// happen, `/tf` the machine's URDF links posed by the measured joints and the base's tilt,
/// `/scene` what moves besides them (the machine's links and its world go to each client
/// that subscribes: [`LiveSession::fixed_scene`]).
pub const STREAMED: [Topic; 14] = [
    Topic::Joints,
    Topic::Pressures,
    Topic::ContactEstimate,
    Topic::JoystickStiffness,
    Topic::ControlCommand,
    Topic::ControlMode,
    Topic::LoopTiming,
    Topic::Tip,
    Topic::ContactTrue,
    Topic::JoystickState,
    Topic::Pump,
    Topic::Events,
    Topic::Transforms,
    Topic::Scene,
];

/// Frames a slow client may fall behind before it is dropped.
pub const CLIENT_QUEUE_FRAMES: usize = 64;

/// What a session is, as listed.
#[derive(Clone, Debug, Serialize)]
pub struct SessionInfo {
    /// Its id.
    pub id: String,
    /// Machine id.
    pub machine: String,
    /// `sim`, `hardware` or `replay`.
    pub backend: String,
    /// The scenario whose world it runs in (sim), if any.
    pub scenario: Option<String>,
    /// The trainee driving it, if named.
    pub trainee: Option<String>,
    /// The session's recording's catalog id (live), or the replayed one's (replay).
    pub recording: Option<i64>,
    /// The joystick gateway's address, when a gateway drives it.
    pub joystick: Option<String>,
    /// Operator coordinates of its force estimate.
    pub coordinates: Vec<String>,
    /// The operator's handle (for the console's input and what the operator feels).
    pub handle: Option<HandleInfo>,
    /// Started, ms since the Unix epoch.
    pub started_ms: i64,
    /// Unix time of its time 0, ns: its frames' times are since then (a replay's is its
    /// recording's start, so it shows the recorded times).
    #[serde(skip)]
    pub start_unix_ns: u64,
    /// The machine's name for its site-wide operator lease: `machine-<address>` for a real
    /// machine, which sessions on several servers may drive; empty for a simulated one, which
    /// only its session drives (the site names it by server and session).
    #[serde(skip)]
    pub lease_key: String,
}

/// A machine's operator handle: its range and which task coordinate each axis commands.
#[derive(Clone, Debug, Serialize)]
pub struct HandleInfo {
    /// Translation range of x, y, z, ± m.
    pub translation_range_m: f64,
    /// Rotation range of rx, ry, rz, ± rad.
    pub rotation_range_rad: f64,
    /// Deadband per axis (m or rad), in `x, y, z, rx, ry, rz` order.
    pub deadband: [f64; 6],
    /// The mapped axes.
    pub axes: Vec<HandleAxis>,
}

/// One mapped handle axis.
#[derive(Clone, Debug, Serialize)]
pub struct HandleAxis {
    /// `x`, `y`, `z`, `rx`, `ry` or `rz`.
    pub axis: &'static str,
    /// The task coordinate it commands (`r`, `theta`, `z`, `bucket_angle`, `pitch`, `roll`).
    pub task: &'static str,
    /// Rate at full deflection, m/s or rad/s (negative: inverted).
    pub full_scale_rate: f64,
}

impl HandleInfo {
    /// The handle of `machine`.
    pub fn of(machine: &control_core::machine::Machine) -> Self {
        let j = &machine.joystick;
        Self {
            translation_range_m: j.translation_range_m,
            rotation_range_rad: j.rotation_range_rad,
            deadband: j.gains.map(|g| g.deadband),
            axes: machine
                .axis_map
                .iter()
                .map(|m| HandleAxis {
                    axis: control_core::machine::JOYSTICK_AXES
                        .get(m.joystick_axis)
                        .copied()
                        .unwrap_or("?"),
                    task: m.task.name(),
                    full_scale_rate: m.full_scale_rate,
                })
                .collect(),
        }
    }
}

/// The session's control and reflection modes, as last set.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Modes {
    /// `rate` or `position`.
    pub control_mode: String,
    /// Reflection mode name.
    pub reflection: String,
    /// The force estimate's free-motion model, `dynamic` or `static` (`recorded`: a replay).
    pub load_model: String,
}

/// Where a session's frames come from.
#[allow(
    clippy::large_enum_variant,
    reason = "one per session, made once and moved into its bridge thread"
)]
pub enum Source {
    /// A running loop: publish every `stream_every`-th snapshot, record every
    /// `record_every`-th to the recorder (never waiting: a full queue drops).
    Live {
        /// The loop.
        handle: SessionHandle,
        /// Ticks per streamed frame.
        stream_every: u64,
        /// The recorder and ticks per recorded frame, or why there is none (`Ok(None)`: not
        /// recorded, by configuration).
        recording: Result<Option<(Recorder, u64)>, String>,
        /// Where the machine's events go (the event log).
        events: EventSink,
        /// Where the session's own notes go (the event log): `(action, outcome)`.
        notes: NoteSink,
        /// The machine's URDF links, posed on `/tf`.
        frames: Frames,
        /// The machine and its world on `/scene`.
        scene: hydrotwin_sim::described::Scene,
        /// A scenario session's attempt, scored as it is driven.
        attempt: Option<crate::attempt::LiveAttempt>,
    },
    /// An MCAP recording played at `speed` × its recorded pace, once.
    Replay {
        /// The file.
        path: PathBuf,
        /// Playback speed (1 = as recorded).
        speed: f64,
    },
}

/// How the bridge thread ended a session's source.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Finished {
    /// Messages the recorder wrote (live) or the replay published.
    pub messages: u64,
    /// Messages the recorder dropped.
    pub dropped: u64,
}

/// A running session.
pub struct LiveSession {
    /// What it is.
    pub info: SessionInfo,
    /// Sends commands to its loop (`None`: a replay, which cannot be driven).
    pub commander: Option<Commander>,
    /// The operator lease: who drives it.
    pub lease: super::lease::LeaseSlot,
    /// Its modes.
    pub modes: Arc<Mutex<Modes>>,
    /// Its joystick gains (`None`: a replay).
    pub parameters: Option<super::parameters::Parameters>,
    /// A replay's controls (`None`: a live session).
    replay: Option<std::sync::mpsc::Sender<ReplayControl>>,
    /// The latest published state and frame.
    published: Arc<Mutex<Published>>,
    /// Dropped at close, so that every receiver sees the stream end.
    frames: Arc<Mutex<Option<broadcast::Sender<Arc<Frame>>>>>,
    stop: Arc<AtomicBool>,
    bridge: Mutex<Option<std::thread::JoinHandle<Finished>>>,
    /// Its WebSocket clients by role.
    pub clients: ClientCounts,
    /// A scenario session's attempt: where it stands ([`crate::attempt::LiveAttempt`]) and
    /// where an instructor's controls and notes go.
    attempt: Option<(Arc<Mutex<Value>>, crate::attempt::Instructor)>,
}

/// A live snapshot on every streamed topic (`/machine/pump` only from a simulated machine).
/// A machine event as a frame of its own on `/events` (a `foxglove.Log` stamped at
/// `start_unix_ns` plus its session time), at the session time it happened; `events` logs it
/// and gives its kind and detail.
fn event_frame(e: &SessionEvent, events: &mut EventSink, start_unix_ns: u64) -> Frame {
    use hydrotwin_record::topics::{Log, Message as _};
    let (kind, detail) = events(e);
    let timestamp_ns = (e.time_s.max(0.0) * 1e9).round() as u64;
    Frame {
        timestamp_ns,
        messages: vec![(
            Topic::Events,
            Log::event(&kind, &detail, start_unix_ns.saturating_add(timestamp_ns)).encode(),
        )],
    }
}

/// What a live session's frames are made with besides a snapshot: the estimate's
/// coordinates, the URDF's links for `/tf`, the machine in its world for `/scene` and the
/// session's time 0 (Unix ns).
struct FrameShape {
    coordinates: Vec<String>,
    frames: Frames,
    scene: hydrotwin_sim::described::Scene,
    start_unix_ns: u64,
    /// The session's modes as last set, and the scenario whose world it runs in.
    modes: Arc<Mutex<Modes>>,
    scenario: Option<String>,
}

fn frame(s: &Snapshot, shape: &FrameShape) -> Frame {
    use hydrotwin_record::topics::{self as t, Message, readings};
    let n = s.dof;
    let coordinates = &shape.coordinates;
    let timestamp_ns = (s.time_s * 1e9).round() as u64;
    let laws = &s.joystick_laws;
    let modes = shape.modes.lock().ok().map(|m| m.clone());
    fn pair<M: Message>(m: &M) -> (Topic, Vec<u8>) {
        (M::TOPIC, m.encode())
    }
    let mut messages = vec![
        // The simulator's truth where there is one (a real machine's is not known).
        pair(&t::Joints {
            measured_rad: readings(&s.joints_rad[..n]),
            true_rad: s.truth.map(|t| readings(&t.joints_rad[..n])),
            rate_rad_per_s: s.truth.map(|t| readings(&t.rates_rad_per_s[..n])),
        }),
        pair(&t::Pressures {
            measured_pa: t::reading_pairs(&s.pressures_pa[..n]),
            true_pa: s.truth.map(|t| t::reading_pairs(&t.pressures_pa[..n])),
        }),
        pair(&t::ContactEstimate {
            force: readings(&s.force[..n]),
            coordinates: coordinates.to_vec(),
            condition: s.estimate.map(|e| e.condition).filter(|c| c.is_finite()),
            damped: s.estimate.map(|e| e.damped),
            saturated: s.estimate.map(|e| e.saturated),
        }),
        pair(&t::JoystickStiffness {
            stiffness: laws.map(|l| l[0]),
            damping: laws.map(|l| l[1]),
            offset: laws.map(|l| l[2]),
            band: Some(s.joystick_bands),
        }),
        pair(&t::ControlCommand {
            setpoints_rad: readings(&s.setpoints_rad[..n]),
            target: readings(&s.target[..n]),
            target_rate: s.estimate.map(|_| readings(&s.target_rate[..n])),
        }),
        pair(&t::ControlMode {
            mode: modes.as_ref().map(|m| m.control_mode.clone()),
            reflection: modes.as_ref().map(|m| vec![m.reflection.clone(); 6]),
            scenario: shape.scenario.clone(),
            safety: Some(s.safety),
            faulted: Some(s.faulted),
            sensor_faults: Some(channel_names(s.dof, s.sensor_faults)),
            fallen: Some(s.fallen),
        }),
        pair(&t::LoopTiming {
            tick: s.tick,
            time_s: Some(s.time_s),
            unix_time_ns: Some(s.unix_time_ns),
            period_s: Some(s.period_s),
            compute_us: Some(s.compute_us).filter(|c| c.is_finite()),
            commands_applied: Some(s.commands_applied),
            since_start: Some(t::PeriodErrors::from(&s.timing)),
            recent: Some(s.timing_recent),
        }),
        pair(&t::Tip {
            position_m: s.truth.map(|t| t.tool_m.map(t::Reading)),
            tip_over_margin_m: t::Reading(s.tip_over_margin_m),
            base: s.base_tilt.as_ref().map(t::BaseTilt::from),
        }),
        pair(&t::ContactTrue {
            force_n: s.truth.map(|t| t.contact_n),
            point_m: s.truth.map(|t| t.contact_point_m),
            operator: readings(&s.true_force[..n]),
        }),
        pair(&t::JoystickState {
            pose: s.joystick.pose,
            velocity: s.joystick.velocity,
        }),
    ];
    if let Some(pump) = &s.pump {
        messages.push(pair(&t::Pump::from(pump)));
    }
    let base = s
        .base_tilt
        .as_ref()
        .map(|b| (b.roll_rad, b.pitch_rad, b.heave_m));
    let stamp_ns = shape.start_unix_ns.saturating_add(timestamp_ns);
    messages.push(pair(&hydrotwin_sim::described::transforms(
        &shape.frames,
        &s.joints_rad[..n],
        base,
        stamp_ns,
    )));
    let overlays = shape
        .scene
        .overlays(&s.joints_rad[..n], &s.force[..n], &s.target[..n]);
    messages.push(pair(&shape.scene.moving(
        &s.joints_rad[..n],
        &overlays,
        stamp_ns,
    )));
    Frame {
        timestamp_ns,
        messages,
    }
}

/// The WebSocket clients of a session by role, counted while they are connected.
#[derive(Debug, Default)]
pub struct ClientCounts([AtomicI64; 4]);

/// A connected client, counted until dropped.
pub struct Counted<'a>(&'a AtomicI64);

impl Drop for Counted<'_> {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::Relaxed);
    }
}

/// The roles in the order [`ClientCounts`] keeps them, with their label values.
const ROLES: [(crate::auth::Role, &str); 4] = [
    (crate::auth::Role::Anonymous, "anonymous"),
    (crate::auth::Role::Supervisor, "supervisor"),
    (crate::auth::Role::Operator, "operator"),
    (crate::auth::Role::Trainer, "trainer"),
];

impl ClientCounts {
    /// Counts a client of `role` while the guard lives.
    pub fn join(&self, role: crate::auth::Role) -> Counted<'_> {
        let i = ROLES.iter().position(|(r, _)| *r == role).unwrap_or(0);
        self.0[i].fetch_add(1, Ordering::Relaxed);
        Counted(&self.0[i])
    }

    /// Each role's label and its clients now.
    pub(crate) fn now(&self) -> [(&'static str, i64); 4] {
        std::array::from_fn(|i| (ROLES[i].1, self.0[i].load(Ordering::Relaxed)))
    }
}

/// What `/metrics` reads of a live session, as its bridge last published it (at the stream
/// rate): the loop's own figures from its latest snapshot, the queues' drops and the
/// recording's counts. Never asked of the loop.
#[derive(Clone, Copy, Debug, Default)]
pub struct LoopFigures {
    /// Period error and overruns so far.
    pub timing: hydrotwin_session::timing::TimingSummary,
    /// The period error's histogram so far.
    pub period_errors: hydrotwin_session::timing::PeriodErrorHistogram,
    /// The loop runs under SCHED_FIFO.
    pub realtime: bool,
    /// The machine link (hardware backend).
    pub machine_link: Option<hydrotwin_session::link::LinkReport>,
    /// The joystick gateway's link.
    pub joystick_link: Option<hydrotwin_session::link::LinkReport>,
    /// Snapshots the bridge's queue had no room for.
    pub dropped_snapshots: u64,
    /// Machine events likewise.
    pub dropped_events: u64,
    /// The recording, where one is configured.
    pub recording: Option<RecordingFigures>,
}

/// A live session's recording in numbers.
#[derive(Clone, Copy, Debug, Default)]
pub struct RecordingFigures {
    /// Messages queued for the writer.
    pub messages: u64,
    /// Their JSON payloads' bytes.
    pub payload_bytes: u64,
    /// Messages dropped.
    pub dropped: u64,
    /// It failed (at start, or its writer stopped).
    pub failed: bool,
}

/// What the bridge last published.
#[derive(Default)]
struct Published {
    /// A live session's figures for `/metrics` (`None`: a replay, or before the first
    /// snapshot).
    figures: Option<LoopFigures>,
    /// Safety, faulted, time, loop timing (live) or the replay's progress (JSON).
    status: Value,
    /// The latest frame.
    frame: Option<Arc<Frame>>,
    /// `/scene`'s machine and world (a replay's: its recording's first `/scene` message).
    fixed_scene: Option<Arc<Vec<u8>>>,
}

fn status_of(s: &Snapshot) -> Value {
    json!({
        "safety": s.safety,
        "faulted": s.faulted,
        "fallen": s.fallen,
        "machine_fault": s.machine_fault,
        "sensor_faults": channel_names(s.dof, s.sensor_faults),
        "time_s": s.time_s,
        "tick": s.tick,
        "timing": {
            "period_error_p50_us": s.timing.period_error_p50_us,
            "period_error_p99_us": s.timing.period_error_p99_us,
            "period_error_max_us": s.timing.period_error_max_us,
            "overruns": s.timing.overruns,
        },
        "timing_recent": s.timing_recent,
        "realtime": s.realtime,
        "links": {"machine": s.machine_link, "joystick": s.joystick_link},
        "tip_over_margin_m": hydrotwin_record::topics::Reading(s.tip_over_margin_m),
        "unix_time_ns": s.unix_time_ns,
    })
}

/// Takes what a live machine did (off the loop's thread).
pub type EventSink = Box<dyn FnMut(&SessionEvent) -> (String, String) + Send>;

/// Takes what the session itself has to say: `(action, outcome)` (a recording that failed).
pub type NoteSink = Box<dyn FnMut(&str, &str) + Send>;

/// Where a live session's recording stands, as its status says it: `recording` (with the
/// messages dropped so far), `off` (not configured) or `failed` with why (it could not start,
/// or its writer stopped: a full disk) — the session goes on, not recording.
fn recording_status(failed_at_start: Option<&str>, recorder: Option<&Recorder>) -> Value {
    match (failed_at_start, recorder) {
        (Some(why), _) => json!({"state": "failed", "error": why}),
        (None, Some(r)) => match r.failure() {
            Some(why) => json!({"state": "failed", "error": why, "dropped": r.dropped()}),
            None => json!({"state": "recording", "dropped": r.dropped()}),
        },
        (None, None) => json!({"state": "off"}),
    }
}

/// Publishes a live session's latest state: its status, its frame and its figures.
fn publish_live(
    published: &Mutex<Published>,
    s: &Snapshot,
    frame: &Arc<Frame>,
    handle: &SessionHandle,
    (failed_at_start, recorder): (Option<&str>, Option<&Recorder>),
) {
    let Ok(mut p) = published.lock() else { return };
    p.status = status_of(s);
    if let Some(o) = p.status.as_object_mut() {
        o.insert(
            "recording".into(),
            recording_status(failed_at_start, recorder),
        );
    }
    p.frame = Some(Arc::clone(frame));
    p.figures = Some(LoopFigures {
        timing: s.timing,
        period_errors: s.period_errors,
        realtime: s.realtime,
        machine_link: s.machine_link,
        joystick_link: s.joystick_link,
        dropped_snapshots: handle.dropped_snapshots(),
        dropped_events: handle.dropped_events(),
        recording: recording_figures(failed_at_start.is_some(), recorder),
    });
}

/// The recording's numbers: `None` when none is configured.
fn recording_figures(
    failed_at_start: bool,
    recorder: Option<&Recorder>,
) -> Option<RecordingFigures> {
    match recorder {
        Some(r) => {
            let (messages, payload_bytes) = r.queued();
            Some(RecordingFigures {
                messages,
                payload_bytes,
                dropped: r.dropped(),
                failed: r.failure().is_some(),
            })
        }
        None => failed_at_start.then(|| RecordingFigures {
            failed: true,
            ..RecordingFigures::default()
        }),
    }
}

/// The commands the loop applied, to the attempt's input log (when there is an attempt: the
/// queue is otherwise left to drop what it cannot hold).
fn drain_applied(handle: &SessionHandle, pending: &mut std::collections::VecDeque<Applied>) {
    while let Ok(a) = handle.applied.try_recv() {
        pending.push_back(a);
    }
}

/// The session's attempt at the bridge's end: the commands of the ticks the bridge saw
/// (a later tick's were not part of it), then kept as it stands (what the loop did after
/// the bridge's last snapshot is not part of it either).
fn close_attempt(
    attempt: &mut crate::attempt::LiveAttempt,
    handle: &SessionHandle,
    applied: &mut std::collections::VecDeque<Applied>,
) {
    drain_applied(handle, applied);
    let seen = attempt.last_tick();
    while let Some(a) = applied
        .front()
        .filter(|a| seen.is_some_and(|t| a.tick <= t))
        .copied()
    {
        applied.pop_front();
        attempt.applied(&a);
    }
    attempt.close(handle.dropped_snapshots());
}

/// A tick to the attempt, after the commands the loop applied before it (in the loop's
/// order, as its replay applies them: the loop may run ahead of the bridge, and a command of
/// a later tick must not reach the attempt before this tick does), and the scenario's faults
/// it says are due to the loop.
fn feed_attempt(
    attempt: Option<&mut crate::attempt::LiveAttempt>,
    pending: &mut std::collections::VecDeque<Applied>,
    s: &Snapshot,
    handle: &mut SessionHandle,
) {
    let Some(attempt) = attempt else {
        pending.clear();
        return;
    };
    while let Some(a) = pending.front().filter(|a| a.tick <= s.tick).copied() {
        pending.pop_front();
        attempt.applied(&a);
    }
    for command in attempt.snapshot(s, handle.dropped_snapshots()) {
        if let Err(why) = handle.send(command) {
            tracing::warn!(error = %why, "the scenario's fault was not injected");
        }
    }
}

/// Publishes a live loop's snapshots until `stop`, passing its machine events to `events`;
/// stops the loop and closes the recording.
#[allow(
    clippy::too_many_arguments,
    reason = "the bridge's inputs and outputs, each its own thing"
)]
fn bridge_live(
    mut handle: SessionHandle,
    stream_every: u64,
    recording: Result<Option<(Recorder, u64)>, String>,
    (mut events, mut notes, mut attempt): (
        EventSink,
        NoteSink,
        Option<crate::attempt::LiveAttempt>,
    ),
    shape: &FrameShape,
    tx: &broadcast::Sender<Arc<Frame>>,
    published: &Mutex<Published>,
    stop: &AtomicBool,
) -> Finished {
    let every = stream_every.max(1);
    let failed_at_start = recording.as_ref().err().cloned();
    if let Some(why) = &failed_at_start {
        notes("recording_failed", &format!("not recording: {why}"));
    }
    let mut failure_noted = false;
    let recording = recording.unwrap_or(None);
    let record_every = recording.as_ref().map_or(1, |(_, k)| (*k).max(1));
    // The first tick of each period is streamed (recorded): a late loop skips tick numbers
    // (`run_fixed_rate`), and then the next tick stands in for the skipped one.
    let (mut stream_from, mut record_from) = (0u64, 0u64);
    let mut last_mode: Option<Vec<u8>> = None;
    // The recording's `/scene` machine and world: first, then every so often (a player that
    // seeks shows the latest message of each topic).
    let mut fixed_scene_due_ns = 0u64;
    if let Ok(mut p) = published.lock() {
        p.fixed_scene = Some(Arc::new(shape.scene.fixed(shape.start_unix_ns).encode()));
    }
    // What the loop applied, waiting for the snapshot of its tick.
    let mut applied = std::collections::VecDeque::with_capacity(64);
    while !stop.load(Ordering::Relaxed) {
        let next = handle.snapshots.recv_timeout(Duration::from_millis(100));
        drain_applied(&handle, &mut applied);
        while let Ok(e) = handle.machine_events.try_recv() {
            if let Some(attempt) = &mut attempt {
                attempt.event(&e);
            }
            let event = Arc::new(event_frame(&e, &mut events, shape.start_unix_ns));
            if let Some((recorder, _)) = &recording {
                for (topic, payload) in &event.messages {
                    recorder.try_record_json(*topic, event.timestamp_ns, payload);
                }
            }
            // Streamed on its own, not kept as the latest frame.
            let _ = tx.send(event);
        }
        let s = match next {
            Ok(s) => s,
            Err(RecvTimeoutError::Timeout) => continue,
            Err(RecvTimeoutError::Disconnected) => break,
        };
        feed_attempt(attempt.as_mut(), &mut applied, &s, &mut handle);
        let streamed = s.tick >= stream_from;
        if streamed {
            stream_from = (s.tick / every + 1) * every;
        }
        let recorded = recording.is_some() && s.tick >= record_from;
        if recorded {
            record_from = (s.tick / record_every + 1) * record_every;
        }
        if !(streamed || recorded) {
            continue;
        }
        let frame = Arc::new(frame(&s, shape));
        if let Some((recorder, _)) = recording.as_ref().filter(|_| recorded) {
            if frame.timestamp_ns >= fixed_scene_due_ns {
                let stamp_ns = shape.start_unix_ns.saturating_add(frame.timestamp_ns);
                recorder.try_record_json(
                    Topic::Scene,
                    frame.timestamp_ns,
                    &shape.scene.fixed(stamp_ns).encode(),
                );
                fixed_scene_due_ns = frame
                    .timestamp_ns
                    .saturating_add(hydrotwin_sim::described::Scene::FIXED_EVERY_NS);
            }
            for (topic, payload) in &frame.messages {
                // `/control/mode` only when it changes, as a scenario run records it.
                if *topic == Topic::ControlMode {
                    if last_mode.as_ref() == Some(payload) {
                        continue;
                    }
                    last_mode = Some(payload.clone());
                }
                recorder.try_record_json(*topic, frame.timestamp_ns, payload);
            }
            if let Some(why) = recorder.failure().filter(|_| !failure_noted) {
                failure_noted = true;
                tracing::error!(error = why, "the recording failed; the session goes on");
                notes(
                    "recording_failed",
                    &format!("not recording from {:.3} s: {why}", s.time_s),
                );
            }
        }
        if streamed {
            let recorder = recording.as_ref().map(|(r, _)| r);
            publish_live(
                published,
                &s,
                &frame,
                &handle,
                (failed_at_start.as_deref(), recorder),
            );
            // No receivers is fine: nobody is watching.
            let _ = tx.send(frame);
        }
    }
    let _ = handle.stop();
    if let Some(attempt) = &mut attempt {
        close_attempt(attempt, &handle, &mut applied);
    }
    // What the loop did up to its last tick.
    while let Ok(e) = handle.machine_events.try_recv() {
        let event = event_frame(&e, &mut events, shape.start_unix_ns);
        if let Some((recorder, _)) = &recording {
            for (topic, payload) in &event.messages {
                recorder.try_record_json(*topic, event.timestamp_ns, payload);
            }
        }
    }
    if handle.dropped_events() > 0 {
        tracing::warn!(
            dropped = handle.dropped_events(),
            "machine events dropped: their queue was full"
        );
    }
    match recording {
        Some((recorder, _)) => recorder.finish().map_or(Finished::default(), |r| Finished {
            messages: r.messages,
            dropped: r.dropped,
        }),
        None => Finished::default(),
    }
}

/// What a trainer does to a replay.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ReplayControl {
    /// Go on from where it is (from the start once it has ended).
    Play,
    /// Hold where it is.
    Pause,
    /// Jump to this many seconds after the recording's first message (and show that frame,
    /// paused or not).
    Seek {
        /// Seconds from the start.
        t_s: f64,
    },
    /// Play at this multiple of the recorded pace.
    Speed(f64),
}

/// A replay's clock: recording time (ns from its first message) advancing at `speed` while
/// playing.
struct Playback {
    anchor_ns: u64,
    anchor_wall: std::time::Instant,
    speed: f64,
    playing: bool,
}

impl Playback {
    fn now_ns(&self) -> u64 {
        if self.playing {
            self.anchor_ns + (self.anchor_wall.elapsed().as_secs_f64() * self.speed * 1e9) as u64
        } else {
            self.anchor_ns
        }
    }

    fn set(&mut self, at_ns: u64) {
        self.anchor_ns = at_ns;
        self.anchor_wall = std::time::Instant::now();
    }

    /// Takes a control; a seek moves the clock there and returns where to restart, ns.
    fn apply(&mut self, control: ReplayControl) -> Option<u64> {
        let now = self.now_ns();
        match control {
            ReplayControl::Play => self.playing = true,
            ReplayControl::Pause => self.playing = false,
            ReplayControl::Speed(v) => self.speed = v,
            ReplayControl::Seek { t_s } => {
                let at = (t_s.max(0.0) * 1e9) as u64;
                self.set(at);
                return Some(at);
            }
        }
        self.set(now);
        None
    }
}

/// An MCAP file's messages grouped by log time into frames, timed since the recording's
/// start `start_ns` (topics the stream does not know are left out).
struct FramesOf<'a> {
    stream: mcap::MessageStream<'a>,
    pending: Option<Frame>,
    start_ns: u64,
}

impl Iterator for FramesOf<'_> {
    type Item = Frame;

    fn next(&mut self) -> Option<Frame> {
        for message in self.stream.by_ref() {
            let Ok(m) = message else { break };
            let Some(topic) = Topic::from_name(&m.channel.topic) else {
                continue;
            };
            let payload = m.data.into_owned();
            let at = m.log_time.saturating_sub(self.start_ns);
            match &mut self.pending {
                Some(f) if f.timestamp_ns == at => f.messages.push((topic, payload)),
                _ => {
                    let next = Frame {
                        timestamp_ns: at,
                        messages: vec![(topic, payload)],
                    };
                    if let Some(done) = self.pending.replace(next) {
                        return Some(done);
                    }
                }
            }
        }
        self.pending.take()
    }
}

/// Publishes a recording's frames (timed from its time 0, `start_ns`, as the session's info
/// read it) at `speed` × their recorded pace, following the trainer's controls; at the end it
/// holds there (a seek or play starts it again) until stopped.
#[allow(
    clippy::too_many_lines,
    reason = "the player's one loop (play on the clock, wait under the controls, hold at the end; a seek restarts it at `'play`) reads best whole"
)]
fn bridge_replay(
    path: &std::path::Path,
    start_ns: u64,
    speed: f64,
    controls: &std::sync::mpsc::Receiver<ReplayControl>,
    tx: &broadcast::Sender<Arc<Frame>>,
    published: &Mutex<Published>,
    stop: &AtomicBool,
) -> Finished {
    let set_status = |v: Value| {
        if let Ok(mut p) = published.lock() {
            p.status = v;
        }
    };
    let failed = |e: String| {
        set_status(json!({"replay": "failed", "error": format!("{}: {e}", path.display())}));
        Finished::default()
    };
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) => return failed(e.to_string()),
    };
    let open = || {
        mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into())
            .map(|stream| FramesOf {
                stream,
                pending: None,
                start_ns,
            })
    };
    let first_ns = match open() {
        Ok(mut frames) => frames.next().map_or(0, |f| f.timestamp_ns),
        Err(e) => return failed(e.to_string()),
    };
    // The recording's machine and world: its first `/scene` message.
    let fixed_scene = open().ok().and_then(|frames| {
        frames
            .flat_map(|f| f.messages)
            .find_map(|(topic, payload)| (topic == Topic::Scene).then_some(payload))
    });
    if let Ok(mut p) = published.lock() {
        p.fixed_scene = fixed_scene.map(Arc::new);
    }
    let duration_s = mcap::Summary::read(&bytes)
        .ok()
        .flatten()
        .and_then(|s| s.stats)
        .map(|st| {
            let end_ns = st.message_end_time.saturating_sub(start_ns);
            end_ns.saturating_sub(first_ns) as f64 * 1e-9
        });
    let mut clock = Playback {
        anchor_ns: 0,
        anchor_wall: std::time::Instant::now(),
        speed: if speed.is_finite() && speed > 0.0 {
            speed
        } else {
            1.0
        },
        playing: true,
    };
    let status = |state: &str, clock: &Playback| {
        json!({"replay": state, "time_s": clock.now_ns() as f64 * 1e-9,
               "speed": clock.speed, "duration_s": duration_s})
    };
    let mut sent = 0u64;
    // Where to start (ns from the first message), and whether to show that frame at once.
    let mut from_ns = 0u64;
    let mut show_next = false;
    'play: loop {
        let Ok(frames) = open() else {
            return failed("cannot be read again".into());
        };
        for frame in frames {
            let at = frame.timestamp_ns.saturating_sub(first_ns);
            if at < from_ns {
                // Skipped by a seek: its machine events still go out, as they were, so that
                // a client knows what had happened by then (the trees felled).
                let events: Vec<_> = frame
                    .messages
                    .into_iter()
                    .filter(|(topic, _)| *topic == Topic::Events)
                    .collect();
                if !events.is_empty() {
                    let _ = tx.send(Arc::new(Frame {
                        timestamp_ns: frame.timestamp_ns,
                        messages: events,
                    }));
                }
                continue;
            }
            // Wait until it is due, taking the controls meanwhile.
            loop {
                if stop.load(Ordering::Relaxed) {
                    return Finished {
                        messages: sent,
                        dropped: 0,
                    };
                }
                while let Ok(c) = controls.try_recv() {
                    if let Some(at) = clock.apply(c) {
                        from_ns = at;
                        show_next = true;
                        continue 'play;
                    }
                }
                if show_next || (clock.playing && clock.now_ns() >= at) {
                    break;
                }
                if !clock.playing {
                    set_status(status("paused", &clock));
                }
                let wait_ns = at.saturating_sub(clock.now_ns()) as f64 / clock.speed;
                std::thread::sleep(Duration::from_secs_f64((wait_ns * 1e-9).clamp(0.0, 0.02)));
            }
            show_next = false;
            sent += frame.messages.len() as u64;
            let frame = Arc::new(frame);
            if let Ok(mut p) = published.lock() {
                p.status = status(if clock.playing { "playing" } else { "paused" }, &clock);
                p.frame = Some(Arc::clone(&frame));
            }
            let _ = tx.send(frame);
        }
        // The end: hold until a seek or play (from the start), or stop.
        let end_ns = clock.now_ns();
        clock.playing = false;
        clock.set(end_ns);
        set_status(status("ended", &clock));
        loop {
            if stop.load(Ordering::Relaxed) {
                return Finished {
                    messages: sent,
                    dropped: 0,
                };
            }
            match controls.recv_timeout(Duration::from_millis(50)) {
                Ok(ReplayControl::Play) => {
                    // From the start again.
                    from_ns = 0;
                    clock.playing = true;
                    clock.set(0);
                    continue 'play;
                }
                Ok(c) => {
                    if let Some(at) = clock.apply(c) {
                        from_ns = at;
                        show_next = true;
                        continue 'play;
                    }
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => {
                    return Finished {
                        messages: sent,
                        dropped: 0,
                    };
                }
            }
        }
    }
}

impl LiveSession {
    /// Starts the bridge thread of `source` for a session described by `info`.
    pub fn new(
        info: SessionInfo,
        modes: Modes,
        parameters: Option<super::parameters::Parameters>,
        source: Source,
    ) -> std::io::Result<Self> {
        let modes = Arc::new(Mutex::new(modes));
        let (frames, _) = broadcast::channel(CLIENT_QUEUE_FRAMES);
        let stop = Arc::new(AtomicBool::new(false));
        let published = Arc::new(Mutex::new(Published::default()));
        let attempt = match &source {
            Source::Live {
                attempt: Some(a), ..
            } => Some((a.progress(), a.instructor())),
            _ => None,
        };
        let (commander, replay, controls) = match &source {
            Source::Live { handle, .. } => (Some(handle.commander()), None, None),
            Source::Replay { .. } => {
                let (tx, rx) = std::sync::mpsc::channel();
                (None, Some(tx), Some(rx))
            }
        };
        let (tx, flag, latest, names) = (
            frames.clone(),
            Arc::clone(&stop),
            Arc::clone(&published),
            info.coordinates.clone(),
        );
        let (shared_modes, scenario) = (Arc::clone(&modes), info.scenario.clone());
        let start_unix_ns = info.start_unix_ns;
        let frames = Arc::new(Mutex::new(Some(frames)));
        let ends = Arc::clone(&frames);
        let bridge = std::thread::Builder::new()
            .name(format!("bridge-{}", info.id))
            .spawn(move || {
                let finished = match source {
                    Source::Live {
                        handle,
                        stream_every,
                        recording,
                        events,
                        notes,
                        frames,
                        scene,
                        attempt,
                    } => bridge_live(
                        handle,
                        stream_every,
                        recording,
                        (events, notes, attempt),
                        &FrameShape {
                            coordinates: names,
                            frames,
                            scene,
                            start_unix_ns,
                            modes: shared_modes,
                            scenario,
                        },
                        &tx,
                        &latest,
                        &flag,
                    ),
                    Source::Replay { path, speed } => match &controls {
                        Some(controls) => bridge_replay(
                            &path,
                            start_unix_ns,
                            speed,
                            controls,
                            &tx,
                            &latest,
                            &flag,
                        ),
                        None => Finished::default(),
                    },
                };
                // The source is over: the stream ends for every receiver.
                if let Ok(mut f) = ends.lock() {
                    f.take();
                }
                finished
            })?;
        Ok(Self {
            info,
            commander,
            lease: super::lease::LeaseSlot::new(super::lease::DEFAULT_LEASE_TIMEOUT),
            modes,
            parameters,
            replay,
            published,
            frames,
            stop,
            bridge: Mutex::new(Some(bridge)),
            clients: ClientCounts::default(),
            attempt,
        })
    }

    /// With its operator lease expiring after `timeout` without the holder's activity.
    pub fn with_lease_timeout(mut self, timeout: Duration) -> Self {
        self.lease = super::lease::LeaseSlot::new(timeout);
        self
    }

    /// Its id.
    pub fn id(&self) -> &str {
        &self.info.id
    }

    /// A new receiver of frames (bounded: a receiver that falls behind is told it lagged);
    /// `None` once the session is closed.
    pub fn subscribe(&self) -> Option<broadcast::Receiver<Arc<Frame>>> {
        self.frames
            .lock()
            .ok()?
            .as_ref()
            .map(broadcast::Sender::subscribe)
    }

    /// Steers a replay (play, pause, seek, speed); `Err` for a live session.
    pub fn control_replay(&self, control: ReplayControl) -> Result<(), String> {
        match &self.replay {
            Some(tx) => tx
                .send(control)
                .map_err(|_| "the replay has stopped".to_owned()),
            None => Err("this is a live session, not a replay".into()),
        }
    }

    /// `/scene`'s machine and its world (the links' models, the ground, rocks and trees),
    /// which a client that subscribes to `/scene` is sent first; `None` before the bridge
    /// has it (a replay whose recording has no `/scene`).
    pub fn fixed_scene(&self) -> Option<Arc<Vec<u8>>> {
        self.published.lock().ok()?.fixed_scene.clone()
    }

    /// Its latest figures for `/metrics` (`None`: a replay, or before its first snapshot).
    pub fn figures(&self) -> Option<LoopFigures> {
        self.published.lock().ok()?.figures
    }

    /// The latest published frame, if any.
    pub fn latest_frame(&self) -> Option<Arc<Frame>> {
        self.published.lock().ok()?.frame.clone()
    }

    /// The REST description: what it is, its modes, operator and latest state.
    pub fn describe(&self) -> Value {
        let mut v = serde_json::to_value(&self.info).unwrap_or(Value::Null);
        if let Some(o) = v.as_object_mut() {
            if let Ok(m) = self.modes.lock() {
                o.insert("control_mode".into(), json!(m.control_mode));
                o.insert("reflection".into(), json!(m.reflection));
                o.insert("load_model".into(), json!(m.load_model));
            }
            let operator = self.lease.holder().map(|l| l.name);
            o.insert("operator".into(), json!(operator));
            if let Some(p) = &self.parameters {
                o.insert("gain_profile".into(), json!(p.current().profile));
                let margin = p.stability_margin();
                o.insert(
                    "stability_margin".into(),
                    if margin.is_finite() {
                        json!(margin)
                    } else {
                        Value::Null
                    },
                );
            }
            let status = self
                .published
                .lock()
                .map(|p| p.status.clone())
                .unwrap_or(Value::Null);
            o.insert("status".into(), status);
            if let Some((attempt, _)) = &self.attempt {
                let progress = attempt.lock().map(|p| p.clone()).unwrap_or(Value::Null);
                o.insert("attempt".into(), progress);
            }
        }
        v
    }

    /// Gives its attempt an instructor's control or note from `by`; `Err` where it has no
    /// attempt or has stopped.
    pub fn instruct(
        &self,
        instruction: crate::attempt::Instruction,
        by: &str,
    ) -> Result<(), String> {
        use crate::attempt::{AttemptControl, Instruction};
        let (_, instructor) = self
            .attempt
            .as_ref()
            .ok_or("this session is no attempt at a scenario")?;
        // A paused attempt's machine halts and holds (the operator enables again to go on);
        // a restarted scenario's machine and world are as at the start, disabled.
        let command = match instruction {
            Instruction::Control(AttemptControl::Pause) => Some(SessionCommand::Disable),
            Instruction::Control(AttemptControl::Restart) => Some(SessionCommand::Restart),
            _ => None,
        };
        instructor
            .send((instruction, by.to_owned()))
            .map_err(|_| "the session has stopped".to_owned())?;
        if let (Some(command), Some(commander)) = (command, &self.commander) {
            commander.send(command).map_err(|why| why.to_string())?;
        }
        Ok(())
    }

    /// Stops its source (the loop, the recording, the replay), ends every client's stream
    /// and says what it wrote (the first time; later calls find nothing to stop).
    pub fn close(&self) -> Finished {
        self.stop.store(true, Ordering::Relaxed);
        let bridge = self.bridge.lock().ok().and_then(|mut b| b.take());
        let finished = bridge.and_then(|b| b.join().ok()).unwrap_or_default();
        if let Ok(mut frames) = self.frames.lock() {
            frames.take();
        }
        finished
    }
}

impl Drop for LiveSession {
    fn drop(&mut self) {
        self.close();
    }
}
