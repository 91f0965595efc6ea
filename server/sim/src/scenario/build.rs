//! What a scenario's file builds for its run: the world ([`environment`]), the sensor
//! faults ([`fault`], [`parse_fault`]) and the operator ([`operator`]: a scripted hand, a
//! trainee, set-points or random motion).

#![allow(
    clippy::needless_range_loop,
    reason = "joints, coordinates and axes are indexed together"
)]

use super::ScenarioError;
use super::file::{FaultFile, FaultKindName, OperatorFile, OperatorKind, ScenarioFile};
use crate::input::FileError;
use control_core::machine::{JOYSTICK_AXES, Machine};
use control_core::sim::{
    Channel, Environment, Fault, FaultKind, Grip, Ground, Load, Rng, Rock, ScriptedHand, Trainee,
    Tree, TreeState,
};
use nalgebra::{Vector2, Vector3};

/// The fault of a file entry on a machine with `dof` joints (`usize::MAX`: any).
pub fn fault(f: &FaultFile, dof: usize) -> Result<Fault, String> {
    let (channel, kind) = parse_fault(&f.channel, f.kind, f.amplitude, dof)?;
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
    kind: FaultKindName,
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
        FaultKindName::Stuck => FaultKind::Stuck,
        FaultKindName::Nan => FaultKind::NotANumber,
        FaultKindName::Dropout => FaultKind::Dropout,
        FaultKindName::Spike => FaultKind::Spike {
            amplitude: amplitude
                .filter(|a| a.is_finite())
                .ok_or("a spike needs a finite amplitude")?,
        },
    };
    Ok((channel, kind))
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
