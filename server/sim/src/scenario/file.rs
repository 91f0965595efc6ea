//! The scenario file form (`assets/scenarios/*.toml`): one thesis experiment with its
//! machine, modes, environment, operator, actions, faults and metrics.

use control_core::controller::{ControlMode, ReflectionMode};
use serde::Deserialize;

/// A whole scenario file.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// Stable name, e.g. `line-up`.
    pub name: String,
    /// One line for humans.
    pub title: String,
    /// The thesis experiment it reproduces (figures).
    pub reproduces: String,
    /// Machine ID or file.
    pub machine: String,
    /// Simulated seconds.
    pub duration_s: f64,
    /// Controller rate, Hz.
    #[serde(default = "default_rate")]
    pub control_rate_hz: f64,
    /// `rate` (default) or `position`.
    #[serde(default = "default_mode")]
    pub mode: ControlMode,
    /// Reflection mode of every joystick axis (`none`, `stiffness` (default), `direct`,
    /// `coordinating`, `transparent-rate`, `impedance`).
    #[serde(default = "default_reflection")]
    pub reflection: ReflectionMode,
    /// The force estimate's free-motion model: `dynamic` (default: rigid body and friction
    /// from the machine file) or `static` (the thesis's `g(q)`, 6.5–6.9).
    #[serde(default = "default_load_model")]
    pub load_model: String,
    /// Direct force feedback gain K_f for every axis (hand N per tool N), when given.
    pub force_gain: Option<f64>,
    /// Rate control's anti-windup in contact: the target leads the tool into (or out of) a
    /// contact by at most 5 mm (default false; `ControllerConfig::hold_at_contact`).
    #[serde(default)]
    pub hold_at_contact: bool,
    /// Feller-buncher IK approach (1 or 2).
    #[serde(default = "default_approach")]
    pub approach: u8,
    /// Start pose, degrees (default: the machine's home).
    pub start_joints_deg: Option<Vec<f64>>,
    /// Seed of sensor noise and trainee tremor.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// `realistic` (default: quantised resolvers, noisy transducers) or `ideal`.
    #[serde(default)]
    pub sensors: SensorQuality,
    /// The world.
    #[serde(default)]
    pub environment: EnvironmentFile,
    /// Who drives.
    pub operator: OperatorFile,
    /// Timed actions.
    #[serde(default)]
    pub actions: Vec<ActionFile>,
    /// Injected sensor faults.
    #[serde(default)]
    pub faults: Vec<FaultFile>,
    /// What to measure, with the expected bounds.
    #[serde(default)]
    pub metrics: Vec<MetricFile>,
}

fn default_rate() -> f64 {
    1000.0
}
fn default_mode() -> ControlMode {
    ControlMode::Rate
}
fn default_reflection() -> ReflectionMode {
    ReflectionMode::Stiffness
}
fn default_load_model() -> String {
    "dynamic".into()
}
fn default_approach() -> u8 {
    1
}
fn default_seed() -> u64 {
    1
}

/// How the simulated sensors read.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorQuality {
    /// Quantised resolvers, noisy transducers.
    #[default]
    Realistic,
    /// Exact readings.
    Ideal,
}

/// The environment of a scenario.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvironmentFile {
    /// Soil at the track ground.
    #[serde(default)]
    pub ground: bool,
    /// Soil normal stiffness, N/m (default 2e6).
    pub soil_stiffness_n_per_m: Option<f64>,
    /// Rocks.
    #[serde(default)]
    pub rocks: Vec<RockFile>,
    /// Trees.
    #[serde(default)]
    pub trees: Vec<TreeFile>,
    /// Loads resting on the ground, hooked to the tool by a sling from the start.
    #[serde(default)]
    pub loads: Vec<LoadFile>,
    /// Mass carried at the tool point from the start (a full bucket), kg.
    pub payload_kg: Option<f64>,
}

/// A load on the ground hooked to the tool.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoadFile {
    /// Where it rests, C0 x–y, m.
    pub position_m: [f64; 2],
    /// Its mass, kg.
    pub mass_kg: f64,
    /// The sling's length, m.
    pub sling_m: f64,
    /// The sling's stiffness in tension, N/m (default 5e5: a 2 m polyester round sling).
    pub sling_stiffness_n_per_m: Option<f64>,
}

/// A rock: a stiff sphere.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RockFile {
    /// Centre in C0, m.
    pub centre_m: [f64; 3],
    /// Radius, m.
    pub radius_m: f64,
    /// Contact stiffness, N/m (default 2e7: bare rock on steel; lower it for the compliance
    /// of the tool and its mounting in series).
    pub stiffness_n_per_m: Option<f64>,
}

/// A standing tree.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TreeFile {
    /// Base in C0 x–y, m.
    pub base_m: [f64; 2],
    /// Diameter, m.
    pub diameter_m: f64,
    /// Height, m.
    pub height_m: f64,
}

/// Who drives the machine.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatorFile {
    /// `script`, `trainee`, `setpoints` or `random`.
    pub kind: OperatorKind,
    /// script: keyframes of hand force per joystick axis.
    #[serde(default)]
    pub keyframes: Vec<KeyframeFile>,
    /// trainee: the joystick axis worked (`x` … `rz`).
    pub axis: Option<String>,
    /// trainee: what is tracked: `force:<coordinate>` (the estimate on the display),
    /// `felt` (the force the handle pushes back with) or `coordinate:<name>`.
    pub track: Option<String>,
    /// trainee: the reference `[[t_s, value], …]`.
    #[serde(default)]
    pub profile: Vec<[f64; 2]>,
    /// trainee: push per unit of error (N per N, N per m, …).
    pub gain: Option<f64>,
    /// trainee: largest push, N.
    pub max_force_n: Option<f64>,
    /// trainee: reaction delay, s (default 0.25).
    pub delay_s: Option<f64>,
    /// trainee: time constant of the low-pass on the seen error, s (default 0).
    pub perception_s: Option<f64>,
    /// trainee: errors this small are left alone (default 0).
    pub tolerance: Option<f64>,
    /// trainee: the push that reaches the joystick deadband's edge, N (default 0).
    pub deadband_push_n: Option<f64>,
    /// trainee: lead on the seen error, s (default 0), to cancel the handle's lag.
    pub lead_s: Option<f64>,
    /// trainee: steer by the handle's position through a grip this stiff, N/mm (a translation
    /// axis; `gain` and `deadband_push_n` then do not apply, `max_force_n` still caps the push).
    pub grip_stiffness_n_per_mm: Option<f64>,
    /// trainee with a grip: the deflection wanted once the error exceeds the tolerance, mm.
    pub reach_mm: Option<f64>,
    /// trainee with a grip: further deflection per unit of error, mm per unit.
    pub reach_gain_mm: Option<f64>,
    /// setpoints: joint steps `{t_s, joint, delta_deg}` from the start pose.
    #[serde(default)]
    pub steps: Vec<StepFile>,
    /// random: amplitude per joint, degrees.
    #[serde(default)]
    pub amplitude_deg: Vec<f64>,
    /// random: the slowest period, s.
    pub period_s: Option<f64>,
    /// random: the amplitude ramps in over this long, s (default the slowest period).
    pub ramp_s: Option<f64>,
    /// random: a sweep on top of the sines, per joint, degrees per second (default none):
    /// the joint turns this fast one way for `sweep_half_period_s`, then back.
    #[serde(default)]
    pub sweep_deg_per_s: Vec<f64>,
    /// random: how long the sweep turns each way, s.
    pub sweep_half_period_s: Option<f64>,
}

/// Who the operator is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OperatorKind {
    /// A scripted hand: keyframes of force per joystick axis.
    Script,
    /// A trainee model tracking a reference.
    Trainee,
    /// Joint set-point steps, no joystick.
    Setpoints,
    /// Random joint motion (sines, a sweep), no joystick.
    Random,
}

/// A keyframe of the scripted hand.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KeyframeFile {
    /// Time, s.
    pub t_s: f64,
    /// Force (N) and torque (N·m) per joystick axis.
    pub force: [f64; 6],
    /// The hand lets go from here.
    #[serde(default)]
    pub release: bool,
}

/// A joint set-point step.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepFile {
    /// Time, s.
    pub t_s: f64,
    /// Joint index from 0.
    pub joint: usize,
    /// Step from the start pose, degrees.
    pub delta_deg: f64,
}

/// A timed action.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionFile {
    /// Time, s.
    pub t_s: f64,
    /// What happens.
    pub action: Action,
}

/// Something a scenario does at a time.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Action {
    /// The felling head's clamp closes on the tree at the tool.
    Grab,
    /// It opens.
    Release,
    /// The saw runs.
    SawOn,
    /// The saw stops.
    SawOff,
    /// The operator enables the machine.
    Enable,
    /// The operator disables it.
    Disable,
}

impl Action {
    /// Its name in files and event logs.
    pub fn name(self) -> &'static str {
        match self {
            Self::Grab => "grab",
            Self::Release => "release",
            Self::SawOn => "saw_on",
            Self::SawOff => "saw_off",
            Self::Enable => "enable",
            Self::Disable => "disable",
        }
    }
}

/// An injected sensor fault.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultFile {
    /// `joint:<i>` or `pressure:<i>:head|rod`.
    pub channel: String,
    /// What the transducer does.
    pub kind: FaultKindName,
    /// Spike size (rad or Pa).
    pub amplitude: Option<f64>,
    /// From, s.
    pub start_s: f64,
    /// Until, s.
    pub end_s: f64,
}

/// What a faulted transducer does (a fault's `kind` in files and requests).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKindName {
    /// Holds its last reading.
    Stuck,
    /// Reads NaN.
    Nan,
    /// Reads 0 (a broken wire).
    Dropout,
    /// Adds the fault's amplitude.
    Spike,
}

/// A metric and its expected bounds.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetricFile {
    /// Its name in the output.
    pub name: String,
    /// What it measures ([`MetricKind`]: `deviation`, `travel`, `mean`, `rms_error`,
    /// `estimate_error_rms`, `contact_share`, `contact_estimate_error`, `peak_to_peak`,
    /// `reversals`, `settling_time`, `events`, `identification`, …).
    pub kind: MetricKind,
    /// The signal: `coordinate:<name>`, `target:<name>`, `joint:<i>`, `pressure:<i>:head|rod`,
    /// `force:<coordinate>` (estimate), `true_force:<coordinate>`, `joystick:<axis>`,
    /// `stiffness:<axis>`, `tip_margin`; for `events` the event kind; for a parameter's
    /// `identification` quantity `<model>:<parameter>`.
    #[serde(default)]
    pub signal: String,
    /// Window start, s (default 0).
    #[serde(default)]
    pub from_s: f64,
    /// Window end, s (default: the end).
    pub to_s: Option<f64>,
    /// rms_error: the reference `[[t_s, value], …]`; settling_time: tolerance in `value`.
    #[serde(default)]
    pub profile: Vec<[f64; 2]>,
    /// settling_time: tolerance around the final value.
    pub tolerance: Option<f64>,
    /// identification: `relative_error`, `error`, `error_over_std` (of the parameter that
    /// `signal` names: `static:P1`, `dynamic:actuator1.coulomb`, `base:link4.Ixy` for a base
    /// parameter by its leading one), `static_free_torque_rms_nm`, `dynamic_free_torque_rms_nm`.
    pub quantity: Option<Quantity>,
    /// Expected upper bound.
    pub max: Option<f64>,
    /// Expected lower bound.
    pub min: Option<f64>,
}

/// The built-in scenarios: `(name, text)`.
pub const BUILTIN: [(&str, &str); 20] = [
    (
        "line-up",
        include_str!("../../../../assets/scenarios/line-up.toml"),
    ),
    (
        "line-down",
        include_str!("../../../../assets/scenarios/line-down.toml"),
    ),
    (
        "line-out",
        include_str!("../../../../assets/scenarios/line-out.toml"),
    ),
    (
        "line-in",
        include_str!("../../../../assets/scenarios/line-in.toml"),
    ),
    (
        "ground-force-stiffness",
        include_str!("../../../../assets/scenarios/ground-force-stiffness.toml"),
    ),
    (
        "ground-force-direct",
        include_str!("../../../../assets/scenarios/ground-force-direct.toml"),
    ),
    (
        "rock-tracking-reflection",
        include_str!("../../../../assets/scenarios/rock-tracking-reflection.toml"),
    ),
    (
        "rock-tracking-visual",
        include_str!("../../../../assets/scenarios/rock-tracking-visual.toml"),
    ),
    (
        "tree-cutting",
        include_str!("../../../../assets/scenarios/tree-cutting.toml"),
    ),
    (
        "step-boom",
        include_str!("../../../../assets/scenarios/step-boom.toml"),
    ),
    (
        "step-stick",
        include_str!("../../../../assets/scenarios/step-stick.toml"),
    ),
    (
        "step-tilt",
        include_str!("../../../../assets/scenarios/step-tilt.toml"),
    ),
    (
        "slow-machine-position",
        include_str!("../../../../assets/scenarios/slow-machine-position.toml"),
    ),
    (
        "slow-machine-rate",
        include_str!("../../../../assets/scenarios/slow-machine-rate.toml"),
    ),
    (
        "identification",
        include_str!("../../../../assets/scenarios/identification.toml"),
    ),
    (
        "identification-feller-buncher",
        include_str!("../../../../assets/scenarios/identification-feller-buncher.toml"),
    ),
    (
        "rate-force-instability",
        include_str!("../../../../assets/scenarios/rate-force-instability.toml"),
    ),
    (
        "rate-force-stiffness",
        include_str!("../../../../assets/scenarios/rate-force-stiffness.toml"),
    ),
    (
        "lift-visual",
        include_str!("../../../../assets/scenarios/lift-visual.toml"),
    ),
    (
        "lift-stiffness",
        include_str!("../../../../assets/scenarios/lift-stiffness.toml"),
    ),
];

/// What a metric measures (its `kind` in scenario files and results).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MetricKind {
    /// The tool path's largest distance from the line through its ends, m.
    Deviation,
    /// A signal's change over the window (`tool`: the straight distance moved).
    Travel,
    /// A signal's mean.
    Mean,
    /// Its least value.
    Minimum,
    /// Its greatest value.
    Maximum,
    /// Its largest magnitude.
    MaxAbs,
    /// Greatest minus least.
    PeakToPeak,
    /// Root mean square.
    Rms,
    /// RMS from the profile.
    RmsError,
    /// RMS of the estimate's error from the true force along a coordinate.
    EstimateErrorRms,
    /// Share of the window in contact along a coordinate.
    ContactShare,
    /// The estimate's error as a share of the true force, over the ticks in contact.
    ContactEstimateError,
    /// Reversals of the signal's direction beyond the tolerance.
    Reversals,
    /// When the signal last enters its final value's tolerance band, s.
    SettlingTime,
    /// How many events of the kind the signal names.
    Events,
    /// An identification quantity.
    Identification,
    /// How far a coordinate ran ahead of its target in the way the run travels, m.
    Lead,
    /// A coordinate's largest retreat from the furthest point it reached, m.
    RunBack,
    /// The energy books' unexplained share at the window's end.
    EnergyBalance,
}

/// An identification metric's quantity.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Quantity {
    /// A parameter's error relative to the machine file's value.
    RelativeError,
    /// Its error in its unit.
    Error,
    /// Its error in standard deviations of its reported uncertainty.
    ErrorOverStd,
    /// The static model's free-motion torque error, RMS over the joints, N·m.
    StaticFreeTorqueRmsNm,
    /// The dynamic model's, N·m.
    DynamicFreeTorqueRmsNm,
}

impl Quantity {
    /// Its name in the identification report.
    pub fn name(self) -> &'static str {
        match self {
            Self::RelativeError => "relative_error",
            Self::Error => "error",
            Self::ErrorOverStd => "error_over_std",
            Self::StaticFreeTorqueRmsNm => "static_free_torque_rms_nm",
            Self::DynamicFreeTorqueRmsNm => "dynamic_free_torque_rms_nm",
        }
    }

    /// Whether it is one parameter's, named by the metric's signal `<model>:<name>`
    /// (`base:<leading parameter>` for a base parameter of the full fit's rigid body).
    pub fn per_parameter(self) -> bool {
        matches!(self, Self::RelativeError | Self::Error | Self::ErrorOverStd)
    }
}
