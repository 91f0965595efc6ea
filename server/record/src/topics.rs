//! What flows: the topics and one struct for each one's messages, in which unit and frame.
//!
//! The stream (`serve::session`), the recorder (`scenario::run`, the sessions' bridges), the
//! renderer and the CLI encode and decode only through these structs; the JSON Schema that
//! the wire's `advertise` and the recordings' schema records carry is generated from them
//! ([`Topic::schema`], schemars), under one name per topic ([`Topic::schema_name`]). The
//! topics in one of Foxglove's well-known shapes (`/tf`, `/scene`, `/events`) carry
//! Foxglove's own name and JSON Schema instead, as `@foxglove/schemas` publishes it
//! (`schemas/foxglove/`), so that its panels recognise them.
//! A field that only some producers fill is an `Option`, left out when `None` (live sessions
//! do not know the true joint angles; the simulator does).

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// A topic.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Topic {
    /// `/machine/joints`: [`Joints`].
    Joints,
    /// `/machine/pressures`: [`Pressures`].
    Pressures,
    /// `/machine/tip`: [`Tip`].
    Tip,
    /// `/machine/pump`: [`Pump`] (simulated machines).
    Pump,
    /// `/contact/estimate`: [`ContactEstimate`].
    ContactEstimate,
    /// `/contact/true`: [`ContactTrue`].
    ContactTrue,
    /// `/joystick/state`: [`JoystickState`].
    JoystickState,
    /// `/joystick/stiffness`: [`JoystickStiffness`].
    JoystickStiffness,
    /// `/control/command`: [`ControlCommand`].
    ControlCommand,
    /// `/control/mode`: [`ControlMode`].
    ControlMode,
    /// `/events`: [`Log`] (`foxglove.Log`).
    Events,
    /// `/loop/timing`: [`LoopTiming`].
    LoopTiming,
    /// `/tf`: [`FrameTransforms`] (`foxglove.FrameTransforms`).
    Transforms,
    /// `/scene`: [`SceneUpdate`] (`foxglove.SceneUpdate`).
    Scene,
}

impl Topic {
    /// Every topic in channel order.
    pub const ALL: [Topic; 14] = [
        Self::Joints,
        Self::Pressures,
        Self::Tip,
        Self::Pump,
        Self::ContactEstimate,
        Self::ContactTrue,
        Self::JoystickState,
        Self::JoystickStiffness,
        Self::ControlCommand,
        Self::ControlMode,
        Self::Events,
        Self::LoopTiming,
        Self::Transforms,
        Self::Scene,
    ];

    /// The topic name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Joints => "/machine/joints",
            Self::Pressures => "/machine/pressures",
            Self::Tip => "/machine/tip",
            Self::Pump => "/machine/pump",
            Self::ContactEstimate => "/contact/estimate",
            Self::ContactTrue => "/contact/true",
            Self::JoystickState => "/joystick/state",
            Self::JoystickStiffness => "/joystick/stiffness",
            Self::ControlCommand => "/control/command",
            Self::ControlMode => "/control/mode",
            Self::Events => "/events",
            Self::LoopTiming => "/loop/timing",
            Self::Transforms => "/tf",
            Self::Scene => "/scene",
        }
    }

    /// By name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.iter().copied().find(|t| t.name() == name)
    }

    /// The name of its messages' schema, on the wire and in recordings: `hydrotwin.` and the
    /// struct's name (`hydrotwin.Joints`), or for a topic in one of Foxglove's well-known
    /// shapes Foxglove's name (`foxglove.FrameTransforms`), which its panels recognise.
    pub fn schema_name(self) -> String {
        self.advertised().0.clone()
    }

    /// The JSON Schema of its messages: generated from their struct (draft 2020-12), or for a
    /// topic in one of Foxglove's shapes Foxglove's own.
    pub fn schema(self) -> Value {
        self.advertised().1.clone()
    }

    /// [`Self::schema`] as JSON text, made once per process: what a recording's schema
    /// record and a connection's advertisement hold (a recording advertises every topic, and
    /// `/scene`'s schema alone is 50 kB).
    pub fn schema_json(self) -> &'static str {
        &self.advertised().2
    }

    /// For a topic in one of Foxglove's well-known shapes: the shape's name and its JSON
    /// Schema as `@foxglove/schemas` 2.1.0 publishes it (`schemas/foxglove/`, checked against
    /// the package by `tests/serve_recording.rs`).
    pub fn foxglove(self) -> Option<(&'static str, &'static str)> {
        match self {
            Self::Transforms => Some((
                "FrameTransforms",
                include_str!("../schemas/foxglove/FrameTransforms.json"),
            )),
            Self::Events => Some(("Log", include_str!("../schemas/foxglove/Log.json"))),
            Self::Scene => Some((
                "SceneUpdate",
                include_str!("../schemas/foxglove/SceneUpdate.json"),
            )),
            _ => None,
        }
    }

    /// Its schema's name, schema and schema as JSON text, made once per process (every
    /// connection and recording advertises them).
    fn advertised(self) -> &'static (String, Value, String) {
        static ADVERTISED: std::sync::OnceLock<Vec<(String, Value, String)>> =
            std::sync::OnceLock::new();
        let all = ADVERTISED.get_or_init(|| {
            Topic::ALL
                .iter()
                .map(|t| {
                    let (name, schema) = t.describe();
                    let json = schema.to_string();
                    (name, schema, json)
                })
                .collect()
        });
        let at = Topic::ALL.iter().position(|t| *t == self).unwrap_or(0);
        &all[at]
    }

    /// Its schema's name and schema: Foxglove's for one of its shapes, else `hydrotwin.` and
    /// the struct's name with the schema generated from the struct.
    fn describe(self) -> (String, Value) {
        fn of<M: JsonSchema>() -> (String, Value) {
            (
                M::schema_name().into_owned(),
                schemars::schema_for!(M).into(),
            )
        }
        if let Some((name, text)) = self.foxglove() {
            return (
                format!("foxglove.{name}"),
                serde_json::from_str(text).unwrap_or_default(),
            );
        }
        let (name, schema) = match self {
            Self::Joints => of::<Joints>(),
            Self::Pressures => of::<Pressures>(),
            Self::Tip => of::<Tip>(),
            Self::Pump => of::<Pump>(),
            Self::ContactEstimate => of::<ContactEstimate>(),
            Self::ContactTrue => of::<ContactTrue>(),
            Self::JoystickState => of::<JoystickState>(),
            Self::JoystickStiffness => of::<JoystickStiffness>(),
            Self::ControlCommand => of::<ControlCommand>(),
            Self::ControlMode => of::<ControlMode>(),
            Self::LoopTiming => of::<LoopTiming>(),
            // Foxglove's shapes, answered above.
            Self::Events | Self::Transforms | Self::Scene => (String::new(), Value::Null),
        };
        (format!("hydrotwin.{name}"), schema)
    }
}

/// A topic's message.
pub trait Message: Serialize + for<'de> Deserialize<'de> + JsonSchema {
    /// Its topic.
    const TOPIC: Topic;

    /// As JSON bytes.
    fn encode(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }

    /// From a recorded or streamed JSON value.
    fn decode(value: &Value) -> Result<Self, serde_json::Error> {
        Self::deserialize(value)
    }
}

/// A reading that may be missing (a sensor fault, an estimate not available): NaN in memory,
/// `null` in JSON.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reading(pub f64);

impl Serialize for Reading {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        if self.0.is_finite() {
            serializer.serialize_f64(self.0)
        } else {
            serializer.serialize_none()
        }
    }
}

impl<'de> Deserialize<'de> for Reading {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        Ok(Self(
            Option::<f64>::deserialize(deserializer)?.unwrap_or(f64::NAN),
        ))
    }
}

impl JsonSchema for Reading {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "Reading".into()
    }

    fn inline_schema() -> bool {
        true
    }

    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({
            "type": ["number", "null"],
            "description": "null: not available (a sensor fault, no estimate)"
        })
    }
}

/// `values` as readings.
pub fn readings(values: &[f64]) -> Vec<Reading> {
    values.iter().copied().map(Reading).collect()
}

/// `values` as `[head, rod]` reading pairs.
pub fn reading_pairs(values: &[[f64; 2]]) -> Vec<[Reading; 2]> {
    values.iter().map(|p| p.map(Reading)).collect()
}

/// `readings` as numbers (NaN where missing).
pub fn values(readings: &[Reading]) -> Vec<f64> {
    readings.iter().map(|r| r.0).collect()
}

/// `/machine/joints`: joint angles (rad) and rates (rad/s), joint order of the machine file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Joints {
    /// As measured (resolvers), rad.
    pub measured_rad: Vec<Reading>,
    /// The simulator's true angles, rad.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub true_rad: Option<Vec<Reading>>,
    /// The simulator's true rates, rad/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate_rad_per_s: Option<Vec<Reading>>,
}

impl Message for Joints {
    const TOPIC: Topic = Topic::Joints;
}

/// `/machine/pressures`: each joint's cylinder `[head, rod]` pressures, Pa.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Pressures {
    /// As measured (transducers), Pa.
    pub measured_pa: Vec<[Reading; 2]>,
    /// The simulator's true pressures, Pa.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub true_pa: Option<Vec<[Reading; 2]>>,
}

impl Message for Pressures {
    const TOPIC: Topic = Topic::Pressures;
}

/// The base's tilt on its tracks (simulated machines).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct BaseTilt {
    /// About the track direction, rad.
    pub roll_rad: f64,
    /// About the axis across the tracks, rad.
    pub pitch_rad: f64,
    /// Heave of the base, m.
    pub heave_m: f64,
    /// How far the lighter track's edge has lifted, m.
    pub track_lift_m: f64,
}

impl From<&control_core::sim::BaseTilt> for BaseTilt {
    fn from(t: &control_core::sim::BaseTilt) -> Self {
        Self {
            roll_rad: t.roll_rad,
            pitch_rad: t.pitch_rad,
            heave_m: t.heave_m,
            track_lift_m: t.track_lift_m,
        }
    }
}

/// `/machine/tip`: the tool point, the tip-over margin and the base's tilt as the joints and
/// pressures were measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Tip {
    /// The tool point in C0, m (simulated runs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position_m: Option<[Reading; 3]>,
    /// Distance of the centre of pressure inside the tipping lines, m.
    pub tip_over_margin_m: Reading,
    /// The base's tilt (simulated machines; `null` otherwise).
    pub base: Option<BaseTilt>,
}

impl Message for Tip {
    const TOPIC: Topic = Topic::Tip;
}

/// What limits the pump's flow.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum PumpLimit {
    /// Nothing: every function gets what it asks.
    None,
    /// The pump's displacement.
    Flow,
    /// The engine's power.
    Power,
    /// The relief pressure.
    Pressure,
}

/// `/machine/pump`: the load-sensing pump (simulated machines).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Pump {
    /// Pump pressure, Pa.
    pub pressure_pa: f64,
    /// Flow delivered, m³/s.
    pub flow_m3_per_s: f64,
    /// Flow the valves ask for, m³/s.
    pub demand_m3_per_s: f64,
    /// Flow the pump can give at this pressure, m³/s.
    pub available_m3_per_s: f64,
    /// The share of its demand each function gets, 0 to 1.
    pub share: f64,
    /// Hydraulic power, W.
    pub power_w: f64,
    /// What limits the flow.
    pub limit: PumpLimit,
}

impl From<&control_core::sim::PumpState> for Pump {
    fn from(p: &control_core::sim::PumpState) -> Self {
        use control_core::sim::PumpLimit as L;
        Self {
            pressure_pa: p.pressure_pa,
            flow_m3_per_s: p.flow_m3_per_s,
            demand_m3_per_s: p.demand_m3_per_s,
            available_m3_per_s: p.available_m3_per_s,
            share: p.share,
            power_w: p.power_w(),
            limit: match p.limit {
                L::None => PumpLimit::None,
                L::Flow => PumpLimit::Flow,
                L::Power => PumpLimit::Power,
                L::Pressure => PumpLimit::Pressure,
            },
        }
    }
}

impl Message for Pump {
    const TOPIC: Topic = Topic::Pump;
}

/// `/contact/estimate`: the endpoint force estimate in operator coordinates (N, N·m).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ContactEstimate {
    /// One per coordinate, N or N·m.
    pub force: Vec<Reading>,
    /// The operator coordinates' names (`r`, `theta`, `z`, …).
    pub coordinates: Vec<String>,
    /// Condition number of the Jacobian the estimate was solved with.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub condition: Option<f64>,
    /// Whether the solve was damped (near a singularity).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub damped: Option<bool>,
    /// Whether the estimate was clipped to what the machine can react.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub saturated: Option<bool>,
}

impl Message for ContactEstimate {
    const TOPIC: Topic = Topic::ContactEstimate;
}

/// `/contact/true`: the simulator's true contact.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ContactTrue {
    /// Force of the environment on the tool, in C0, N (simulated runs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub force_n: Option<[f64; 3]>,
    /// Where it acts, in C0, m (simulated runs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub point_m: Option<[f64; 3]>,
    /// The tool's force in operator coordinates, N or N·m.
    pub operator: Vec<Reading>,
}

impl Message for ContactTrue {
    const TOPIC: Topic = Topic::ContactTrue;
}

/// `/joystick/state`: the handle's pose (m, rad) and velocity (m/s, rad/s), axes
/// `x, y, z, rx, ry, rz`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct JoystickState {
    /// Pose, m and rad.
    pub pose: [f64; 6],
    /// Velocity, m/s and rad/s.
    pub velocity: [f64; 6],
}

impl Message for JoystickState {
    const TOPIC: Topic = Topic::JoystickState;
}

/// `/joystick/stiffness`: each axis's law `F = −K·(x − offset) − B·ẋ`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct JoystickStiffness {
    /// K per axis, N/m or N·m/rad.
    pub stiffness: [f64; 6],
    /// B per axis, N·s/m or N·m·s/rad.
    pub damping: [f64; 6],
    /// The law's centre per axis, m or rad.
    pub offset: [f64; 6],
    /// Each axis's stiffness band as set, `[K_min, K_max]` (N/m or N·m/rad): what the
    /// stiffness moves between (4.1), so that a recording shows its share as it was.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub band: Option<[[f64; 2]; 6]>,
}

impl Message for JoystickStiffness {
    const TOPIC: Topic = Topic::JoystickStiffness;
}

/// `/control/command`: what the controller asks of the machine.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ControlCommand {
    /// Joint set-points, rad.
    pub setpoints_rad: Vec<Reading>,
    /// The task target in operator coordinates (m, rad).
    pub target: Vec<Reading>,
    /// Its rate (m/s, rad/s; where the controller ran).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target_rate: Option<Vec<Reading>>,
}

impl Message for ControlCommand {
    const TOPIC: Topic = Topic::ControlCommand;
}

/// `/control/mode`: the modes a run was set to (scenario recordings write it at the start)
/// and the session's safety state (live sessions, every frame).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ControlMode {
    /// `rate` or `position`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mode: Option<String>,
    /// Each axis's force reflection.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reflection: Option<Vec<String>>,
    /// The scenario run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scenario: Option<String>,
    /// The safety state (`running`, `disabled`, `e_stopped`, …).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub safety: Option<hydrotwin_session::safety::SafetyState>,
    /// Whether a fault halted the loop.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub faulted: Option<bool>,
    /// Sensor channels faulted now (`joint:1`, `pressure:2:rod`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor_faults: Option<Vec<String>>,
    /// Whether the machine has tipped over.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fallen: Option<bool>,
}

impl Message for ControlMode {
    const TOPIC: Topic = Topic::ControlMode;
}

/// `/events`: what happened — a scenario's actions, faults and the estimate's state, the
/// machine's events (a stop reached, a tip-over, a tree cut) — as a `foxglove.Log`, which
/// Foxglove's Log panel reads: `name` the kind (`end_stop`, `fault_start`, …), `message`
/// what exactly, the level by kind.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Log {
    /// When it happened (Unix time).
    pub timestamp: Time,
    /// 2 info; 3 warning (a fault, a tip-over, the estimate lost, gains uncertified); 4 error
    /// (the machine fell over).
    pub level: u8,
    /// What exactly.
    pub message: String,
    /// What kind (`action`, `fault_start`, `end_stop`, …).
    pub name: String,
    /// Foxglove's source file field: empty.
    pub file: String,
    /// Foxglove's source line field: 0.
    pub line: u32,
}

impl Log {
    /// The event `kind` with `detail` at Unix time `stamp_ns`, its level by kind.
    pub fn event(kind: &str, detail: &str, stamp_ns: u64) -> Self {
        let level = match kind {
            "fell_over" => 4,
            "tip_over" | "fault_start" | "estimate_lost" | "uncertified" => 3,
            _ => 2,
        };
        Self {
            timestamp: Time::from_unix_ns(stamp_ns),
            level,
            message: detail.to_owned(),
            name: kind.to_owned(),
            file: String::new(),
            line: 0,
        }
    }
}

impl Message for Log {
    const TOPIC: Topic = Topic::Events;
}

/// `/loop/timing`: the loop's tick and timing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LoopTiming {
    /// The tick.
    pub tick: u64,
    /// Session time, s (live sessions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_s: Option<f64>,
    /// Wall clock of the tick, ns since the Unix epoch (live sessions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unix_time_ns: Option<u64>,
    /// The loop's period, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub period_s: Option<f64>,
    /// The tick's compute time, µs (a live session's: from the tick's start to its
    /// snapshot).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub compute_us: Option<f64>,
    /// Commands the loop has applied, the operator's included (live sessions; on
    /// `/loop/timing`, not `/control/mode`, which a recording writes when it changes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub commands_applied: Option<u64>,
    /// The period error since the start (live sessions).
    #[serde(default, skip_serializing_if = "Option::is_none", flatten)]
    pub since_start: Option<PeriodErrors>,
    /// The same over the last 5 to 10 s (live sessions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recent: Option<hydrotwin_session::timing::TimingSummary>,
}

/// A loop's period error, µs, and its overruns.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PeriodErrors {
    /// Median, µs.
    pub period_error_p50_us: u64,
    /// 99th percentile, µs.
    pub period_error_p99_us: u64,
    /// Largest, µs.
    pub period_error_max_us: u64,
    /// Ticks whose work outlasted the period.
    pub overruns: u64,
}

impl From<&hydrotwin_session::timing::TimingSummary> for PeriodErrors {
    fn from(t: &hydrotwin_session::timing::TimingSummary) -> Self {
        Self {
            period_error_p50_us: t.period_error_p50_us,
            period_error_p99_us: t.period_error_p99_us,
            period_error_max_us: t.period_error_max_us,
            overruns: t.overruns,
        }
    }
}

impl Message for LoopTiming {
    const TOPIC: Topic = Topic::LoopTiming;
}

/// A time as Foxglove's schemas write it: whole seconds and nanoseconds since the Unix epoch.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Time {
    /// Seconds.
    pub sec: u32,
    /// Nanoseconds within the second.
    pub nsec: u32,
}

impl Time {
    /// `ns` since the Unix epoch (saturating at 2106).
    pub fn from_unix_ns(ns: u64) -> Self {
        Self {
            sec: u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX),
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// A vector as Foxglove's schemas write it, m.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// A rotation as Foxglove's schemas write it, a unit quaternion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

/// One link's frame in its parent's (`foxglove.FrameTransform`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FrameTransform {
    /// When it held.
    pub timestamp: Time,
    /// The parent frame: a URDF link (`ground`, `undercarriage`, a joint's link).
    pub parent_frame_id: String,
    /// The child frame.
    pub child_frame_id: String,
    /// The child's origin in the parent, m.
    pub translation: Vector3,
    /// The child's orientation in the parent.
    pub rotation: Quaternion,
}

/// `/tf`: every link of the machine's URDF posed by the measured joints and the base's tilt,
/// one tree rooted at `ground` (`foxglove.FrameTransforms`, which Foxglove's 3D panel reads).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FrameTransforms {
    /// The transforms, parents before children.
    pub transforms: Vec<FrameTransform>,
}

impl Message for FrameTransforms {
    const TOPIC: Topic = Topic::Transforms;
}

/// A position and orientation as Foxglove's schemas write them (`foxglove.Pose`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Pose {
    /// The origin, m.
    pub position: Vector3,
    /// The orientation.
    pub orientation: Quaternion,
}

/// A colour, linear RGBA from 0 to 1 (`foxglove.Color`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Color {
    /// Red.
    pub r: f64,
    /// Green.
    pub g: f64,
    /// Blue.
    pub b: f64,
    /// Opacity.
    pub a: f64,
}

/// A span of time as Foxglove's schemas write it (`duration`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Duration {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds within the second.
    pub nsec: u32,
}

/// An arrow along its pose's +X (`foxglove.ArrowPrimitive`), m.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ArrowPrimitive {
    /// Its tail and direction.
    pub pose: Pose,
    /// Shaft length, m.
    pub shaft_length: f64,
    /// Shaft diameter, m.
    pub shaft_diameter: f64,
    /// Head length, m.
    pub head_length: f64,
    /// Head diameter, m.
    pub head_diameter: f64,
    /// Colour.
    pub color: Color,
}

/// A box or an ellipsoid about its pose (`foxglove.CubePrimitive`, `foxglove.SpherePrimitive`:
/// the same fields).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SolidPrimitive {
    /// Its centre and orientation.
    pub pose: Pose,
    /// Its extent along its axes, m.
    pub size: Vector3,
    /// Colour.
    pub color: Color,
}

/// A cylinder or cone along its pose's Z, centred on it (`foxglove.CylinderPrimitive`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CylinderPrimitive {
    /// Its centre and axis (Z).
    pub pose: Pose,
    /// Diameters along X and Y at scale 1, and the length along Z, m.
    pub size: Vector3,
    /// Scale of the diameters at −Z.
    pub bottom_scale: f64,
    /// Scale of the diameters at +Z.
    pub top_scale: f64,
    /// Colour.
    pub color: Color,
}

/// A label (`foxglove.TextPrimitive`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TextPrimitive {
    /// Where.
    pub pose: Pose,
    /// Whether it always faces the camera.
    pub billboard: bool,
    /// Its size: px when `scale_invariant`, else m.
    pub font_size: f64,
    /// Whether its size is in screen pixels.
    pub scale_invariant: bool,
    /// Colour.
    pub color: Color,
    /// The text.
    pub text: String,
}

/// A 3D model with its file embedded (`foxglove.ModelPrimitive`): a GLB in `data`, base64 in
/// JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ModelPrimitive {
    /// Its origin in the entity's frame.
    pub pose: Pose,
    /// Scale along each axis.
    pub scale: Vector3,
    /// The colour used instead of the model's materials when `override_color`.
    pub color: Color,
    /// Whether to use `color`.
    pub override_color: bool,
    /// Where the file is (empty: it is in `data`).
    pub url: String,
    /// The file's media type (`model/gltf-binary`).
    pub media_type: String,
    /// The file.
    #[serde(with = "base64_bytes")]
    #[schemars(with = "String")]
    pub data: Vec<u8>,
}

/// Bytes as base64 text, as Foxglove's JSON schemas write a `bytes` field.
mod base64_bytes {
    use base64::Engine as _;
    use base64::engine::general_purpose::STANDARD;

    pub fn serialize<S: serde::Serializer>(bytes: &[u8], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&STANDARD.encode(bytes))
    }

    pub fn deserialize<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
        let text = <String as serde::Deserialize>::deserialize(d)?;
        STANDARD.decode(text).map_err(serde::de::Error::custom)
    }
}

/// A key and its value (`foxglove.KeyValuePair`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct KeyValuePair {
    /// The key.
    pub key: String,
    /// Its value.
    pub value: String,
}

/// One thing in the 3D scene, made of primitives in one frame (`foxglove.SceneEntity`); it
/// replaces the entity of the same `id` sent before.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SceneEntity {
    /// When it held.
    pub timestamp: Time,
    /// The frame its primitives are in: a URDF link of `/tf`.
    pub frame_id: String,
    /// Its id (`link/boom`, `world/trees`, `force`, …).
    pub id: String,
    /// How long it shows (0: until replaced).
    pub lifetime: Duration,
    /// Whether it moves with its frame (`true`) or stays where the frame was.
    pub frame_locked: bool,
    /// What it is, in words.
    pub metadata: Vec<KeyValuePair>,
    /// Arrows.
    pub arrows: Vec<ArrowPrimitive>,
    /// Boxes.
    pub cubes: Vec<SolidPrimitive>,
    /// Spheres and ellipsoids.
    pub spheres: Vec<SolidPrimitive>,
    /// Cylinders and cones.
    pub cylinders: Vec<CylinderPrimitive>,
    /// Lines (none sent).
    pub lines: Vec<Value>,
    /// Triangle lists (none sent).
    pub triangles: Vec<Value>,
    /// Labels.
    pub texts: Vec<TextPrimitive>,
    /// Models.
    pub models: Vec<ModelPrimitive>,
}

impl SceneEntity {
    /// An entity `id` in `frame_id` at `timestamp` that moves with its frame and shows until
    /// replaced, described by `metadata`, with no primitives yet.
    pub fn new(id: &str, frame_id: &str, timestamp: Time, metadata: &[(&str, &str)]) -> Self {
        Self {
            timestamp,
            frame_id: frame_id.to_owned(),
            id: id.to_owned(),
            lifetime: Duration::default(),
            frame_locked: true,
            metadata: metadata
                .iter()
                .map(|(key, value)| KeyValuePair {
                    key: (*key).to_owned(),
                    value: (*value).to_owned(),
                })
                .collect(),
            arrows: Vec::new(),
            cubes: Vec::new(),
            spheres: Vec::new(),
            cylinders: Vec::new(),
            lines: Vec::new(),
            triangles: Vec::new(),
            texts: Vec::new(),
            models: Vec::new(),
        }
    }
}

/// An entity to take away (`foxglove.SceneEntityDeletion`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SceneEntityDeletion {
    /// When.
    pub timestamp: Time,
    /// 0: the entity `id`; 1: every entity.
    #[serde(rename = "type")]
    pub kind: u8,
    /// The entity (with `kind` 0).
    pub id: String,
}

/// `/scene`: what Foxglove's 3D panel draws besides the frames (`foxglove.SceneUpdate`). A
/// stream or recording first sends the machine and its world (each URDF link's model,
/// frame-locked to the link; the ground, rocks and trees), then with every frame what moves
/// besides the links: the cylinders and the bucket's four-bar, the contact-force arrow and
/// the commanded target's ghost (`hydrotwin_sim::described::Scene`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SceneUpdate {
    /// Entities to take away.
    pub deletions: Vec<SceneEntityDeletion>,
    /// Entities to add or replace.
    pub entities: Vec<SceneEntity>,
}

impl Message for SceneUpdate {
    const TOPIC: Topic = Topic::Scene;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_readings_are_null_and_read_back_as_nan() {
        let joints = Joints {
            measured_rad: readings(&[0.5, f64::NAN, f64::INFINITY]),
            true_rad: None,
            rate_rad_per_s: None,
        };
        let text = String::from_utf8(joints.encode()).unwrap_or_default();
        assert_eq!(text, r#"{"measured_rad":[0.5,null,null]}"#);
        let back = Joints::decode(&serde_json::from_str(&text).unwrap_or_default());
        let back = values(&back.map(|j| j.measured_rad).unwrap_or_default());
        assert_eq!(back[0], 0.5);
        assert!(back[1].is_nan() && back[2].is_nan());
    }

    #[test]
    fn every_topic_has_a_named_object_schema() {
        for topic in Topic::ALL {
            let schema = topic.schema();
            assert_eq!(schema["type"], "object", "{topic:?}: {schema}");
            let text: Value = serde_json::from_str(topic.schema_json()).unwrap_or_default();
            assert_eq!(text, schema, "{topic:?}: its JSON text is its schema");
            assert!(schema["properties"].is_object(), "{topic:?}");
            // Ours, or Foxglove's for a topic in one of its well-known shapes.
            let name = topic.schema_name();
            assert!(
                name.starts_with("hydrotwin.") || name.starts_with("foxglove."),
                "{name}"
            );
        }
        let joints = Topic::Joints.schema();
        assert_eq!(joints["required"], serde_json::json!(["measured_rad"]));
        assert_eq!(
            joints["properties"]["measured_rad"]["items"]["type"],
            serde_json::json!(["number", "null"])
        );
    }
}
