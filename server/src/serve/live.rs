//! A session as the web side sees it: its description, a command sender, and a broadcast of
//! frames (every topic's JSON at the streaming rate) fed by a bridge thread that owns the
//! session's loop handle.

use crate::record::{Recorder, Topic};
use crate::session::live::{Commander, SessionHandle, Snapshot};
use serde_json::{Value, json};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::RecvTimeoutError;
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

/// The topics a live session streams.
pub const STREAMED: [Topic; 7] = [
    Topic::Joints,
    Topic::Pressures,
    Topic::ContactEstimate,
    Topic::JoystickStiffness,
    Topic::ControlCommand,
    Topic::ControlMode,
    Topic::LoopTiming,
];

/// Frames a slow client may fall behind before it is dropped.
pub const CLIENT_QUEUE_FRAMES: usize = 64;

/// A running session.
pub struct LiveSession {
    /// Its id.
    pub id: String,
    /// Machine id.
    pub machine: String,
    /// `sim`, `hardware` or `replay`.
    pub backend: String,
    /// Operator coordinates of its force estimate.
    pub coordinates: Vec<String>,
    /// Sends commands to its loop.
    pub commander: Commander,
    /// The connection holding the operator lease, if any.
    pub lease: std::sync::Mutex<Option<u64>>,
    frames: broadcast::Sender<Arc<Frame>>,
    stop: Arc<AtomicBool>,
    bridge: Option<std::thread::JoinHandle<()>>,
}

fn finite_or_null(values: &[f64]) -> Value {
    values
        .iter()
        .map(|v| if v.is_finite() { json!(v) } else { Value::Null })
        .collect()
}

fn frame(s: &Snapshot, coordinates: &[String]) -> Frame {
    let n = s.dof;
    let laws = &s.joystick_laws;
    let bytes = |v: Value| serde_json::to_vec(&v).unwrap_or_default();
    let safety = serde_json::to_value(s.safety).unwrap_or(Value::Null);
    let messages = vec![
        (
            Topic::Joints,
            bytes(json!({"measured_rad": finite_or_null(&s.joints_rad[..n])})),
        ),
        (
            Topic::Pressures,
            bytes(
                json!({"measured_pa": s.pressures_pa[..n].iter().map(|p| finite_or_null(p)).collect::<Vec<_>>()}),
            ),
        ),
        (
            Topic::ContactEstimate,
            bytes(json!({"force": finite_or_null(&s.force[..n]), "coordinates": coordinates})),
        ),
        (
            Topic::JoystickStiffness,
            bytes(json!({
                "stiffness": laws.map(|l| l[0]),
                "damping": laws.map(|l| l[1]),
                "offset": laws.map(|l| l[2]),
            })),
        ),
        (
            Topic::ControlCommand,
            bytes(
                json!({"setpoints_rad": finite_or_null(&s.setpoints_rad[..n]), "target": finite_or_null(&s.target[..n])}),
            ),
        ),
        (
            Topic::ControlMode,
            bytes(
                json!({"safety": safety, "faulted": s.faulted, "commands_applied": s.commands_applied}),
            ),
        ),
        (
            Topic::LoopTiming,
            bytes(json!({
                "tick": s.tick,
                "time_s": s.time_s,
                "period_error_p50_us": s.timing.period_error_p50_us,
                "period_error_p99_us": s.timing.period_error_p99_us,
                "period_error_max_us": s.timing.period_error_max_us,
                "overruns": s.timing.overruns,
            })),
        ),
    ];
    Frame {
        timestamp_ns: (s.time_s * 1e9).round() as u64,
        messages,
    }
}

impl LiveSession {
    /// Wraps a started session; a bridge thread publishes every `every`-th snapshot and
    /// records every `record_every`-th to `recorder` (never waiting: a full queue drops).
    pub fn new(
        id: String,
        machine: String,
        backend: String,
        coordinates: Vec<String>,
        handle: SessionHandle,
        every: u64,
        recording: Option<(Recorder, u64)>,
    ) -> std::io::Result<Self> {
        let (frames, _) = broadcast::channel(CLIENT_QUEUE_FRAMES);
        let stop = Arc::new(AtomicBool::new(false));
        let commander = handle.commander();
        let (tx, flag, names) = (frames.clone(), Arc::clone(&stop), coordinates.clone());
        let bridge = std::thread::Builder::new()
            .name(format!("bridge-{id}"))
            .spawn(move || {
                let every = every.max(1);
                while !flag.load(Ordering::Relaxed) {
                    let s = match handle.snapshots.recv_timeout(Duration::from_millis(100)) {
                        Ok(s) => s,
                        Err(RecvTimeoutError::Timeout) => continue,
                        Err(RecvTimeoutError::Disconnected) => break,
                    };
                    let streamed = s.tick % every == 0;
                    let recorded = recording
                        .as_ref()
                        .is_some_and(|(_, k)| s.tick % (*k).max(1) == 0);
                    if !(streamed || recorded) {
                        continue;
                    }
                    let frame = Arc::new(frame(&s, &names));
                    if let Some((recorder, _)) = recording.as_ref().filter(|_| recorded) {
                        for (topic, payload) in &frame.messages {
                            recorder.try_record_json(*topic, frame.timestamp_ns, payload.clone());
                        }
                    }
                    if streamed {
                        // No receivers is fine: nobody is watching.
                        let _ = tx.send(frame);
                    }
                }
                let _ = handle.stop();
                if let Some((recorder, _)) = recording {
                    let _ = recorder.finish();
                }
            })?;
        Ok(Self {
            id,
            machine,
            backend,
            coordinates,
            commander,
            lease: std::sync::Mutex::new(None),
            frames,
            stop,
            bridge: Some(bridge),
        })
    }

    /// A new receiver of frames (bounded: a receiver that falls behind is told it lagged).
    pub fn subscribe(&self) -> broadcast::Receiver<Arc<Frame>> {
        self.frames.subscribe()
    }

    /// The REST description.
    pub fn describe(&self) -> Value {
        json!({"id": self.id, "machine": self.machine, "backend": self.backend, "coordinates": self.coordinates})
    }
}

impl Drop for LiveSession {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(bridge) = self.bridge.take() {
            let _ = bridge.join();
        }
    }
}
