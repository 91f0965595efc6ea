//! A live session's control loop: on its own OS thread at a fixed rate, it applies the
//! commands that have arrived (never waiting for one), measures, steps the controller under
//! the safety state, drives the backend, and offers a snapshot to the streaming side
//! (dropped, and counted, when nobody keeps up). It never waits on the network, a client or
//! the disk.

use super::backend::{JoystickDevice, MachineBackend, Measured, Valves};
use super::link::LinkReport;
use super::plausibility::SensorMonitor;
use super::safety::{MachineFault, Safety, SafetyRefusal, SafetyState};
use super::timing::{PeriodErrorHistogram, TimingStats, TimingSummary, run_fixed_rate};
use control_core::controller::{ControlMode, Controller, Inputs, ReflectionMode, TaskSpace};
use control_core::dynamics::{FreeMotion, LoadModel};
use control_core::kinematics::OperatorJacobian;
use control_core::machine::AxisGains;
use control_core::master::MasterState;
use control_core::sim::{BaseTilt, Channel, EnergyAudit, FaultKind, MachineEvent, PumpState};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// What clients ask of a session (serialised as a scored attempt's input log keeps it).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum SessionCommand {
    /// Latch the e-stop: valves neutral from this tick.
    EStop,
    /// Unlatch the e-stop (stays disabled).
    Reset,
    /// Enable (refused while the e-stop is latched).
    Enable,
    /// Disable: halt and hold.
    Disable,
    /// The operator's joystick: pose (m, rad), velocity, deadman.
    Joystick {
        /// Handle pose per axis.
        pose: [f64; 6],
        /// Its rates.
        velocity: [f64; 6],
        /// The deadman is held.
        deadman: bool,
    },
    /// Rate or position control.
    SetMode(ControlMode),
    /// Every axis's reflection mode.
    SetReflection(ReflectionMode),
    /// The free-motion model the force estimate subtracts (refused where the session has none
    /// of that kind for its machine).
    SetLoadModel(FreeMotion),
    /// One joystick axis's gains (refused, and left as they were, when they break the
    /// stability certificate 4.14 and are not forced).
    SetGains {
        /// Joystick axis, in `JOYSTICK_AXES` order.
        axis: usize,
        /// The new gains.
        gains: AxisGains,
        /// Applied even when uncertified (a trainer's knowing choice, logged; the session
        /// then reports itself uncertified).
        force: bool,
    },
    /// A trainer's sensor fault on a simulated machine, from now for `duration_s`.
    InjectFault {
        /// The sensor.
        channel: Channel,
        /// How it fails.
        kind: FaultKind,
        /// For how long, s.
        duration_s: f64,
    },
    /// The operator works the felling head (a simulated feller-buncher among trees).
    Head(HeadAction),
    /// The simulated machine and its world back as they were at the start, disabled (a
    /// trainer restarts a scenario).
    Restart,
}

/// What an operator does with a felling head: close the grab arms on the nearest standing
/// tree within reach, run or stop the saw (it cuts a held tree through), open the arms (a
/// carried tree drops on the bunch). The world says what came of it as a machine event.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum HeadAction {
    /// Close the grab arms.
    Grab,
    /// Run the saw.
    SawOn,
    /// Stop the saw.
    SawOff,
    /// Open the grab arms.
    Release,
}

/// What the loop did with a command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Applied {
    /// How many commands the loop has applied, this one included (in the order applied: a
    /// safety request overtakes what waits in the queue).
    pub number: u64,
    /// The command.
    pub command: SessionCommand,
    /// The tick that applied it.
    pub tick: u64,
    /// The loop's clock when it did, ns since the loop started.
    pub now_ns: u64,
    /// A refusal, if any.
    pub refused: Option<SafetyRefusal>,
}

/// Most joints a snapshot carries.
pub const MAX_JOINTS: usize = 8;

/// `values` in a fixed array, the rest NaN.
fn padded<const N: usize>(values: &[f64; N]) -> [f64; MAX_JOINTS] {
    std::array::from_fn(|j| values.get(j).copied().unwrap_or(f64::NAN))
}

/// A simulated machine's true state in a tick, padded as the snapshot's arrays are.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrueState {
    /// The true joint angles, rad.
    pub joints_rad: [f64; MAX_JOINTS],
    /// The true joint rates, rad/s.
    pub rates_rad_per_s: [f64; MAX_JOINTS],
    /// The true `[head, rod]` pressures, Pa.
    pub pressures_pa: [[f64; 2]; MAX_JOINTS],
    /// The tool point in C0, m.
    pub tool_m: [f64; 3],
    /// The force on the tool from outside the arm, C0, N.
    pub contact_n: [f64; 3],
    /// Where it acts, C0, m.
    pub contact_point_m: [f64; 3],
    /// The valve spools, −1 … 1.
    pub spools: [f64; MAX_JOINTS],
    /// Each cylinder at a stop: −1 retracted, 1 extended, 0 free.
    pub at_stop: [f64; MAX_JOINTS],
    /// Mass carried at the tool, kg.
    pub payload_kg: f64,
    /// The energy audit's books since the simulation started.
    pub energy: EnergyAudit,
    /// Energy the environment holds now (soil, rocks, slings), J.
    pub environment_held_j: f64,
}

/// How the force estimate was solved this tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EstimateState {
    /// Condition number of the Jacobian it was solved with.
    pub condition: f64,
    /// Damped near a singularity.
    pub damped: bool,
    /// Clipped to what the machine can react.
    pub saturated: bool,
}

/// One tick's state, for streaming and recording (fixed size: the loop allocates nothing).
/// Per-joint and per-coordinate arrays hold `dof` values, then NaN.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Snapshot {
    /// Joints (and task coordinates) of the machine.
    pub dof: usize,
    /// Tick number.
    pub tick: u64,
    /// The loop's clock when the tick began, ns since the loop started (what the safety
    /// timeouts are judged by).
    pub loop_ns: u64,
    /// Seconds since the session started (nominal: tick × period).
    pub time_s: f64,
    /// The loop's period, s.
    pub period_s: f64,
    /// The tick's work, from its start to this snapshot, µs (NaN where not measured).
    pub compute_us: f64,
    /// The safety state this tick ran under.
    pub safety: SafetyState,
    /// Commands applied so far.
    pub commands_applied: u64,
    /// Measured joints, rad.
    pub joints_rad: [f64; MAX_JOINTS],
    /// Measured `[head, rod]` pressures, Pa.
    pub pressures_pa: [[f64; 2]; MAX_JOINTS],
    /// Joint set-points sent, rad (the measured joints while neutral).
    pub setpoints_rad: [f64; MAX_JOINTS],
    /// The controller's task target.
    pub target: [f64; MAX_JOINTS],
    /// Its rate (NaN when the controller did not run).
    pub target_rate: [f64; MAX_JOINTS],
    /// How the force estimate was solved (`None` when the controller did not run).
    pub estimate: Option<EstimateState>,
    /// The force estimate per operator coordinate (NaN when none).
    pub force: [f64; MAX_JOINTS],
    /// The true contact force per operator coordinate (simulated machines; NaN otherwise).
    pub true_force: [f64; MAX_JOINTS],
    /// The tip-over margin, m (simulated machines; NaN otherwise).
    pub tip_over_margin_m: f64,
    /// The pump's working point (simulated machines).
    pub pump: Option<PumpState>,
    /// The base's tilt on its tracks (simulated machines).
    pub base_tilt: Option<BaseTilt>,
    /// What the simulator knows that no transducer tells (simulated machines).
    pub truth: Option<TrueState>,
    /// The operator's handle: pose x, y, z (m), rx, ry, rz (rad), and its rates.
    pub joystick: MasterState,
    /// The joystick laws: `[stiffness, damping, offset]` per axis.
    pub joystick_laws: [[f64; 3]; 6],
    /// Each axis's stiffness band as set, `[K_min, K_max]` (N/m or N·m/rad): what the laws'
    /// stiffness moves between (4.1).
    pub joystick_bands: [[f64; 2]; 6],
    /// The backend could not measure or take the command this tick.
    pub faulted: bool,
    /// Transducers whose readings are implausible, a bit per channel
    /// ([`super::plausibility::channel_bit`]): their last plausible readings are held.
    pub sensor_faults: u32,
    /// The loop's period error and overruns so far (refreshed every 100 ticks).
    pub timing: TimingSummary,
    /// The same over the last 5 to 10 s (since the last mark, taken every 5 s).
    pub timing_recent: TimingSummary,
    /// The period error's histogram so far (refreshed with `timing`).
    pub period_errors: PeriodErrorHistogram,
    /// Wall clock when the tick began, ns since the Unix epoch (for clients' staleness and
    /// latency).
    pub unix_time_ns: u64,
    /// The loop thread runs under real-time scheduling (SCHED_FIFO).
    pub realtime: bool,
    /// The link to the machine (hardware backend): frames accepted, lost, stale, invalid,
    /// and its health.
    pub machine_link: Option<LinkReport>,
    /// The link to the joystick gateway, where there is one.
    pub joystick_link: Option<LinkReport>,
    /// The machine has fallen over (simulated machines): its e-stop stays latched.
    pub fallen: bool,
    /// The machine's latched fault (hardware), the cause of [`SafetyState::MachineFault`].
    pub machine_fault: Option<MachineFault>,
}

/// Something the machine did, and when.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SessionEvent {
    /// Seconds since the session started (the tick's nominal time).
    pub time_s: f64,
    /// What.
    pub event: MachineEvent,
}

/// The running session, from outside its thread.
pub struct SessionHandle {
    commands: Commander,
    sent: u64,
    /// Snapshots, newest last; dropped when full.
    pub snapshots: Receiver<Snapshot>,
    /// What became of each command.
    pub applied: Receiver<Applied>,
    /// What the machine did (stops, tip-overs, a fall), oldest first; kept apart from the
    /// snapshots so that none is lost when snapshots are dropped (it holds 256; the loop
    /// drops, and counts, what finds it full).
    pub machine_events: Receiver<SessionEvent>,
    dropped_events: Arc<AtomicU64>,
    dropped: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<TimingSummary>>,
}

/// Why a command could not be sent.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SendError {
    /// The loop's command queue is full (it applies up to its capacity per tick).
    #[error("the session's command queue is full")]
    Full,
    /// The session has stopped.
    #[error("the session has stopped")]
    Stopped,
}

/// The safety requests that do not wait in the command queue: latched flags that the loop
/// takes once a tick, after the queue (so an e-stop or a disable wins over anything queued
/// in the same tick), and that a flood of input cannot refuse.
#[derive(Debug, Default)]
struct SafetyRequests {
    estop: AtomicBool,
    disable: AtomicBool,
}

impl SafetyRequests {
    /// The flag of `command` if it is a safety request.
    fn flag(&self, command: SessionCommand) -> Option<&AtomicBool> {
        match command {
            SessionCommand::EStop => Some(&self.estop),
            SessionCommand::Disable => Some(&self.disable),
            _ => None,
        }
    }
}

/// Raises its flag when dropped.
struct RaisedOnDrop(Arc<AtomicBool>);

impl Drop for RaisedOnDrop {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Release);
    }
}

/// A clonable sender of commands to a session (for the web side, while another thread owns
/// the [`SessionHandle`]).
#[derive(Clone)]
pub struct Commander {
    commands: SyncSender<SessionCommand>,
    safety: Arc<SafetyRequests>,
    stopped: Arc<AtomicBool>,
}

impl Commander {
    /// Queues a command without waiting. An e-stop or a disable is never queued: it raises
    /// its flag, which the loop applies within its next tick whatever waits in the queue
    /// ([`SendError::Full`] is never the answer to one).
    pub fn send(&self, command: SessionCommand) -> Result<(), SendError> {
        if let Some(flag) = self.safety.flag(command) {
            if self.stopped.load(Ordering::Acquire) {
                return Err(SendError::Stopped);
            }
            flag.store(true, Ordering::Release);
            return Ok(());
        }
        self.queue(command)
    }

    /// Queues a command behind those sent before it, a disable included (a new lease
    /// holder's disable must come before the enable it sends next); refused when the queue
    /// is full.
    pub fn queue(&self, command: SessionCommand) -> Result<(), SendError> {
        match self.commands.try_send(command) {
            Ok(()) => Ok(()),
            Err(TrySendError::Full(_)) => Err(SendError::Full),
            Err(TrySendError::Disconnected(_)) => Err(SendError::Stopped),
        }
    }
}

impl SessionHandle {
    /// A sender of commands that can live elsewhere.
    pub fn commander(&self) -> Commander {
        self.commands.clone()
    }

    /// Queues a command without waiting (a safety request raises its flag:
    /// [`Commander::send`]); returns how many this handle has sent.
    pub fn send(&mut self, command: SessionCommand) -> Result<u64, SendError> {
        self.commands.send(command)?;
        self.sent += 1;
        Ok(self.sent)
    }

    /// Snapshots dropped because the streaming side did not keep up.
    pub fn dropped_snapshots(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Machine events dropped because their queue was full.
    pub fn dropped_events(&self) -> u64 {
        self.dropped_events.load(Ordering::Relaxed)
    }

    /// Stops the loop and returns its timing (the queues stay readable: what the loop sent
    /// before it stopped can still be taken).
    pub fn stop(&mut self) -> Option<TimingSummary> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.take()?.join().ok()
    }
}

impl Drop for SessionHandle {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// Ticks between refreshes of the timing summary in the snapshots.
const TIMING_EVERY: u64 = 100;
/// Seconds between the marks the recent timing window starts from.
const RECENT_WINDOW_S: f64 = 5.0;

/// Queue sizes of a session.
const COMMAND_QUEUE: usize = 256;
const SNAPSHOT_QUEUE: usize = 1024;
const EVENT_QUEUE: usize = 256;

/// Real-time priority of the loop threads (SCHED_FIFO, 1–99): above every ordinary thread,
/// below the kernel's own.
const LOOP_PRIORITY: u8 = 50;

/// Asks for SCHED_FIFO at [`LOOP_PRIORITY`] for the calling thread: granted with CAP_SYS_NICE
/// (root, or `setcap cap_sys_nice+ep`), so that the web side and other load cannot delay a
/// tick. Refused, the loop runs at normal priority (and says so in its snapshots).
fn raise_priority() -> bool {
    use thread_priority::{
        RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
    };
    let Ok(value) = ThreadPriorityValue::try_from(LOOP_PRIORITY) else {
        return false;
    };
    let granted = thread_priority::set_thread_priority_and_policy(
        thread_priority::thread_native_id(),
        ThreadPriority::Crossplatform(value),
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    )
    .is_ok();
    if !granted {
        tracing::warn!(
            "the control loop runs at normal priority (SCHED_FIFO needs CAP_SYS_NICE or a real-time limit, RLIMIT_RTPRIO, of at least 50): its timing may suffer under load"
        );
    }
    granted
}

/// One session's control tick on the caller's clock: the commands that have arrived, then
/// measure, step the controller under the safety state, drive the backend. The loop thread
/// ([`spawn`]) drives it against wall-clock deadlines; the fault campaigns drive it on a
/// simulated clock, faster than real time. Allocation-free per tick.
pub trait SessionTick: Send {
    /// Applies `command` at `now_ns` (ns since the session started) in tick `tick`.
    fn apply(&mut self, command: SessionCommand, tick: u64, now_ns: u64) -> Applied;
    /// Runs tick `tick` at `now_ns`; the snapshot's timing fields are left at their defaults
    /// (the loop thread fills them).
    fn step(&mut self, tick: u64, now_ns: u64) -> Snapshot;
    /// The control period, s.
    fn period_s(&self) -> f64;
    /// The oldest machine event not taken yet.
    fn take_event(&mut self) -> Option<MachineEvent> {
        None
    }
}

/// The [`SessionTick`] of a machine with `N` joints: its controller, backend and joystick
/// device, and the loop's state between ticks.
pub struct SessionCore<const N: usize, T, A> {
    controller: Controller<N, T, A>,
    backend: Box<dyn MachineBackend<N>>,
    device: Option<Box<dyn JoystickDevice>>,
    dt_s: f64,
    safety: Safety,
    /// The transducers' plausibility; faulted channels held at their last good reading.
    sensors: SensorMonitor<N>,
    joystick: MasterState,
    applied: u64,
    was_running: bool,
    last: Option<Measured<N>>,
    /// Where a disabled session holds the machine: the joints when it was disabled.
    hold: Option<[f64; N]>,
    /// The machine has fallen over (simulated machines): the e-stop is held latched.
    fallen: bool,
    /// The kind of free-motion model the estimate uses, and the other kind built beside it
    /// (`None`: the machine has none), so that a switch allocates nothing in the loop.
    models: Option<(FreeMotion, Option<Box<dyn LoadModel<N>>>)>,
}

impl<const N: usize, T, A> SessionCore<N, T, A>
where
    T: TaskSpace<N> + 'static,
    A: OperatorJacobian<N> + 'static,
{
    /// A session driving `backend` at `rate_hz`; the operator's joystick is `device` when the
    /// session has one at the machine's side (a gateway), else the
    /// [`SessionCommand::Joystick`] commands. It starts disabled.
    pub fn new(
        controller: Controller<N, T, A>,
        backend: Box<dyn MachineBackend<N>>,
        device: Option<Box<dyn JoystickDevice>>,
        rate_hz: f64,
    ) -> std::io::Result<Self> {
        if N > MAX_JOINTS {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("{N} joints: a session carries at most {MAX_JOINTS}"),
            ));
        }
        Ok(Self {
            controller,
            backend,
            device,
            dt_s: 1.0 / rate_hz.clamp(1.0, 10_000.0),
            safety: Safety::default(),
            sensors: SensorMonitor::default(),
            joystick: MasterState::default(),
            applied: 0,
            was_running: false,
            last: None,
            hold: None,
            fallen: false,
            models: None,
        })
    }

    /// Its controller estimating with a model of kind `in_use`, and `spare`, the other kind
    /// (`None`: none for this machine), for [`SessionCommand::SetLoadModel`] to swap in.
    pub fn with_spare_model(
        mut self,
        in_use: FreeMotion,
        spare: Option<Box<dyn LoadModel<N>>>,
    ) -> Self {
        self.models = Some((in_use, spare));
        self
    }
}

impl<const N: usize, T, A> SessionTick for SessionCore<N, T, A>
where
    T: TaskSpace<N> + 'static,
    A: OperatorJacobian<N> + 'static,
{
    fn period_s(&self) -> f64 {
        self.dt_s
    }

    fn take_event(&mut self) -> Option<MachineEvent> {
        self.backend.take_event()
    }

    fn apply(&mut self, command: SessionCommand, tick: u64, now_ns: u64) -> Applied {
        self.applied += 1;
        let mut refused = None;
        match command {
            SessionCommand::EStop => {
                self.safety.estop();
                // A stop stops the saw too.
                let _ = self.backend.head(HeadAction::SawOff);
            }
            SessionCommand::Reset | SessionCommand::Enable if self.fallen => {
                refused = Some(SafetyRefusal::MachineFallen);
            }
            SessionCommand::Reset => self.safety.reset(),
            SessionCommand::Enable => {
                refused = self.safety.enable().err();
                if refused.is_none() {
                    self.controller.clear_oscillation();
                }
            }
            SessionCommand::Disable => self.safety.disable(),
            SessionCommand::Joystick {
                pose,
                velocity,
                deadman,
            } => {
                self.joystick = MasterState { pose, velocity };
                self.safety.operator_input(now_ns, deadman);
            }
            SessionCommand::SetMode(mode) => self.controller.set_mode(mode),
            SessionCommand::SetReflection(mode) => {
                for axis in 0..6 {
                    self.controller.set_reflection(axis, mode);
                }
            }
            SessionCommand::InjectFault {
                channel,
                kind,
                duration_s,
            } => {
                if !self.backend.inject_fault(channel, kind, duration_s) {
                    refused = Some(SafetyRefusal::NotInjectable);
                }
            }
            SessionCommand::SetLoadModel(kind) => match &mut self.models {
                Some((in_use, _)) if *in_use == kind => {}
                // Two kinds: the spare is the one asked for.
                Some((in_use, Some(spare))) => {
                    self.controller.swap_load_model(spare);
                    *in_use = kind;
                }
                _ => refused = Some(SafetyRefusal::NoSuchModel),
            },
            SessionCommand::Restart => {
                if self.backend.restart() {
                    self.safety.disable();
                    self.hold = None;
                    self.fallen = false;
                    self.last = None;
                    self.was_running = false;
                    // The machine is somewhere else now: its transducers' history and the
                    // controller's set-points, target and filters start again where it is
                    // (a disabled loop holds its set-points, so stale ones would drive it
                    // back to where it was before the restart).
                    self.sensors = SensorMonitor::default();
                    if let Ok(m) = self.backend.measure() {
                        self.controller.reseed(&m.joints_rad);
                    }
                } else {
                    refused = Some(SafetyRefusal::NotRestartable);
                }
            }
            SessionCommand::Head(action) => {
                if self.safety.estop_latched() {
                    refused = Some(SafetyRefusal::EStopLatched);
                } else if !self.backend.head(action) {
                    refused = Some(SafetyRefusal::NoHead);
                }
            }
            SessionCommand::SetGains { axis, gains, force } => {
                if self.controller.set_gains(axis, gains, force).is_err() {
                    refused = Some(SafetyRefusal::Uncertified);
                }
            }
        }
        Applied {
            number: self.applied,
            command,
            tick,
            now_ns,
            refused,
        }
    }

    #[allow(
        clippy::too_many_lines,
        reason = "the loop's one tick in the order it runs (input, truth, safety, measure, control or neutral, laws, snapshot) reads best whole"
    )]
    fn step(&mut self, tick: u64, now_ns: u64) -> Snapshot {
        let dt = self.dt_s;
        if let Some(input) = self.device.as_mut().and_then(|d| d.poll()) {
            self.joystick = MasterState {
                pose: input.pose,
                velocity: input.velocity,
            };
            self.safety.operator_input(now_ns, input.deadman);
        }
        // What the simulator knows now (the base's tilt, the true contact, a fall), read with
        // the measurement below, so that what a tick publishes describes one instant; a fall
        // in the last step latches the e-stop before this tick drives anything.
        let truth = self.backend.truth();
        if truth.is_some_and(|t| t.fallen) && !self.fallen {
            self.fallen = true;
        }
        if self.fallen {
            // A machine on its side drives nothing again: the e-stop stays latched (a reset
            // since the last tick is undone before it could enable anything).
            self.safety.estop();
        }
        self.safety.machine_condition(self.backend.machine_fault());
        let state = self.safety.state(now_ns);
        let mut sensor_faults = 0;
        let measured = self.backend.measure().ok().map(|raw| {
            let (held, bits) = self.sensors.check(raw);
            sensor_faults = bits;
            held
        });
        let mut faulted = measured.is_none();
        if let Some(m) = measured {
            self.last = Some(m);
        }
        let running = state == SafetyState::Running && measured.is_some();
        // Coming back to driving: start from where the machine is, so nothing jumps.
        if running
            && !self.was_running
            && let Some(m) = &self.last
        {
            self.controller.reseed(&m.joints_rad);
        }
        self.was_running = running;
        let (setpoints, target, force, laws, (target_rate, estimate)) = match (&self.last, state) {
            (
                Some(m),
                SafetyState::Running
                | SafetyState::TimedOut
                | SafetyState::StreamLost
                | SafetyState::Unstable
                | SafetyState::Disabled,
            ) if measured.is_some() => {
                let out = self.controller.step(
                    &Inputs {
                        joints_rad: m.joints_rad,
                        pressures_pa: m.pressures_pa,
                        joystick: self.joystick,
                        enabled: running,
                    },
                    dt,
                );
                if out.flags.oscillating {
                    // Halted from the next tick, held until the operator enables again.
                    self.safety.loop_unstable();
                }
                let held = if state == SafetyState::Disabled {
                    Some(*self.hold.get_or_insert(m.joints_rad))
                } else {
                    self.hold = None;
                    None
                };
                let valves = match &held {
                    Some(q) => Valves::Track(q),
                    None => Valves::Track(&out.joint_setpoints_rad),
                };
                faulted |= self.backend.command(valves, dt).is_err();
                let force = out.force.map_or([f64::NAN; N], |f| f.force);
                let laws = out.master.axes.map(|a| [a.stiffness, a.damping, a.offset]);
                let setpoints = held.unwrap_or(out.joint_setpoints_rad);
                let estimate = EstimateState {
                    condition: out.force.map_or(f64::NAN, |f| f.condition),
                    damped: out.flags.force_damped,
                    saturated: out.flags.force_saturated,
                };
                (
                    setpoints,
                    out.target,
                    force,
                    laws,
                    (out.target_rate, Some(estimate)),
                )
            }
            _ => {
                // E-stop or no measurement: valves neutral.
                self.hold = None;
                faulted |= self.backend.command(Valves::Neutral, dt).is_err();
                let joints = self.last.map_or([f64::NAN; N], |m| m.joints_rad);
                (
                    joints,
                    [f64::NAN; N],
                    [f64::NAN; N],
                    [[0.0; 3]; 6],
                    ([f64::NAN; N], None),
                )
            }
        };
        if let Some(d) = self.device.as_mut() {
            d.command(&laws);
        }
        let true_force = match (&truth, &self.last) {
            (Some(t), Some(m)) => self
                .controller
                .operator_force(&m.joints_rad, &t.contact_joint_torque),
            _ => [f64::NAN; N],
        };
        let m = self.last.unwrap_or(Measured {
            joints_rad: [f64::NAN; N],
            pressures_pa: [[f64::NAN; 2]; N],
        });
        Snapshot {
            dof: N,
            tick,
            loop_ns: now_ns,
            time_s: tick as f64 * dt,
            period_s: dt,
            compute_us: f64::NAN,
            safety: state,
            commands_applied: self.applied,
            joints_rad: padded(&m.joints_rad),
            pressures_pa: std::array::from_fn(|j| {
                m.pressures_pa.get(j).copied().unwrap_or([f64::NAN; 2])
            }),
            setpoints_rad: padded(&setpoints),
            target: padded(&target),
            target_rate: padded(&target_rate),
            estimate,
            force: padded(&force),
            true_force: padded(&true_force),
            tip_over_margin_m: truth.map_or(f64::NAN, |t| t.tip_over_margin_m),
            pump: truth.map(|t| t.pump),
            base_tilt: truth.map(|t| t.base_tilt),
            truth: truth.map(|t| TrueState {
                joints_rad: padded(&t.joints_rad),
                rates_rad_per_s: padded(&t.rates_rad_per_s),
                pressures_pa: std::array::from_fn(|j| {
                    t.pressures_pa.get(j).copied().unwrap_or([f64::NAN; 2])
                }),
                tool_m: t.tool_m,
                contact_n: t.contact.force_n.into(),
                contact_point_m: t.contact.point_m.into(),
                spools: padded(&t.spools),
                at_stop: padded(&t.at_stop),
                payload_kg: t.payload_kg,
                energy: t.energy,
                environment_held_j: t.environment_held_j,
            }),
            joystick: self.joystick,
            joystick_laws: laws,
            joystick_bands: self.controller.gains().map(|g| [g.kp_min, g.kp_max]),
            faulted,
            sensor_faults,
            timing: TimingSummary::default(),
            timing_recent: TimingSummary::default(),
            period_errors: PeriodErrorHistogram::default(),
            unix_time_ns: 0,
            realtime: false,
            machine_link: self.backend.link(),
            joystick_link: self.device.as_ref().and_then(|d| d.link()),
            fallen: self.fallen,
            machine_fault: self.safety.machine_fault(),
        }
    }
}

/// Starts a session's loop on a new thread, ticking `core` at its rate against absolute
/// deadlines.
pub fn spawn(mut core: Box<dyn SessionTick>) -> std::io::Result<SessionHandle> {
    let (command_tx, command_rx) = sync_channel::<SessionCommand>(COMMAND_QUEUE);
    let safety = Arc::new(SafetyRequests::default());
    let stopped = Arc::new(AtomicBool::new(false));
    let (safety_loop, stopped_loop) = (Arc::clone(&safety), Arc::clone(&stopped));
    let (snapshot_tx, snapshot_rx) = sync_channel::<Snapshot>(SNAPSHOT_QUEUE);
    let (applied_tx, applied_rx) = sync_channel::<Applied>(COMMAND_QUEUE);
    let (event_tx, event_rx) = sync_channel::<SessionEvent>(EVENT_QUEUE);
    let stop = Arc::new(AtomicBool::new(false));
    let dropped = Arc::new(AtomicU64::new(0));
    let dropped_events = Arc::new(AtomicU64::new(0));
    let (stop_loop, dropped_loop) = (Arc::clone(&stop), Arc::clone(&dropped));
    let dropped_events_loop = Arc::clone(&dropped_events);
    let period = Duration::from_secs_f64(core.period_s());
    let dt = period.as_secs_f64();
    let thread = std::thread::Builder::new()
        .name("session-loop".into())
        .spawn(move || {
            // Raised however the loop ends (a panic included): safety requests answer
            // `Stopped` from then on.
            let _stopped = RaisedOnDrop(stopped_loop);
            let realtime = raise_priority();
            let started = Instant::now();
            let mut timing = TimingSummary::default();
            let mut timing_recent = TimingSummary::default();
            let mut period_errors = PeriodErrorHistogram::default();
            // Allocated once, here: the loop copies into them.
            let (mut mark, mut next_mark) = (TimingStats::default(), TimingStats::default());
            let window_ticks = ((RECENT_WINDOW_S / dt).round() as u64).max(TIMING_EVERY);
            let summary = run_fixed_rate(period, &stop_loop, |tick, stats| {
                if tick % TIMING_EVERY == 0 {
                    timing = stats.summary();
                    timing_recent = stats.summary_since(&mark);
                    period_errors = stats.histogram();
                }
                if tick % window_ticks == 0 {
                    // The recent window runs from the mark before last: 5 to 10 s long.
                    mark.copy_from(&next_mark);
                    next_mark.copy_from(stats);
                }
                let began = Instant::now();
                let now_ns = started.elapsed().as_nanos() as u64;
                let unix_time_ns = std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map_or(0, |d| d.as_nanos() as u64);
                // At most a queue's worth a tick, so that a flood cannot hold the tick here;
                // then the safety requests, whatever the queue held.
                for command in command_rx.try_iter().take(COMMAND_QUEUE) {
                    let _ = applied_tx.try_send(core.apply(command, tick, now_ns));
                }
                for command in [SessionCommand::Disable, SessionCommand::EStop] {
                    if safety_loop
                        .flag(command)
                        .is_some_and(|f| f.swap(false, Ordering::AcqRel))
                    {
                        let _ = applied_tx.try_send(core.apply(command, tick, now_ns));
                    }
                }
                let mut snapshot = Snapshot {
                    timing,
                    timing_recent,
                    period_errors,
                    unix_time_ns,
                    realtime,
                    ..core.step(tick, now_ns)
                };
                snapshot.compute_us = began.elapsed().as_secs_f64() * 1e6;
                while let Some(event) = core.take_event() {
                    let sent = event_tx.try_send(SessionEvent {
                        time_s: snapshot.time_s,
                        event,
                    });
                    if sent.is_err() {
                        dropped_events_loop.fetch_add(1, Ordering::Relaxed);
                    }
                }
                if snapshot_tx.try_send(snapshot).is_err() {
                    dropped_loop.fetch_add(1, Ordering::Relaxed);
                }
                true
            });
            summary.summary()
        })?;
    Ok(SessionHandle {
        commands: Commander {
            commands: command_tx,
            safety,
            stopped,
        },
        sent: 0,
        snapshots: snapshot_rx,
        applied: applied_rx,
        machine_events: event_rx,
        dropped_events,
        dropped,
        stop,
        thread: Some(thread),
    })
}
