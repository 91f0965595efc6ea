//! What is drawn besides the machine — the force arrow, the target ghost, the stiffness
//! gauge — and the session state they come from, decoded from the streamed or recorded
//! topics.

use hydrotwin_record::topics::{self, Message, Topic, values};
use nalgebra::{Point3, Vector3};

/// What to draw besides the machine.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Overlays {
    /// The contact force at the tool in the world (base) frame, N: drawn as an arrow.
    pub force_n: Option<Vector3<f64>>,
    /// The commanded tool position in the base frame C0, m: drawn as a ghost marker.
    pub target_m: Option<Point3<f64>>,
    /// Joystick stiffness as a share of its range, 0 (K_min) … 1 (K_max): the gauge.
    pub stiffness: Option<f64>,
}

/// A session's state as its streamed (or recorded) messages carry it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StreamedState {
    /// `/machine/joints` `measured_rad`.
    pub joints_rad: Vec<f64>,
    /// `/contact/estimate` `force` (operator coordinates).
    pub force: Vec<f64>,
    /// `/control/command` `target` (task coordinates).
    pub target: Vec<f64>,
    /// `/joystick/stiffness` `stiffness` per axis, as laws `[K, 0, 0]`.
    pub laws: Option<[[f64; 3]; 6]>,
}

impl StreamedState {
    /// From the latest message of each of those topics that `latest` has (any may be
    /// missing, or not of its topic's shape: then left empty; nulls read as NaN).
    pub fn from_latest(latest: impl Fn(Topic) -> Option<serde_json::Value>) -> StreamedState {
        fn decoded<M: Message>(latest: &impl Fn(Topic) -> Option<serde_json::Value>) -> Option<M> {
            M::decode(&latest(M::TOPIC)?).ok()
        }
        let joints = decoded::<topics::Joints>(&latest);
        let contact = decoded::<topics::ContactEstimate>(&latest);
        let command = decoded::<topics::ControlCommand>(&latest);
        let stiffness = decoded::<topics::JoystickStiffness>(&latest);
        StreamedState {
            joints_rad: joints.map_or_else(Vec::new, |j| values(&j.measured_rad)),
            force: contact.map_or_else(Vec::new, |c| values(&c.force)),
            target: command.map_or_else(Vec::new, |c| values(&c.target)),
            laws: stiffness.map(|k| k.stiffness.map(|kp| [kp, 0.0, 0.0])),
        }
    }

    /// Its overlays on `machine`.
    pub fn overlays(&self, machine: &control_core::machine::Machine) -> Overlays {
        Overlays::from_state(
            machine,
            &self.joints_rad,
            &self.force,
            &self.target,
            self.laws.as_ref(),
        )
    }
}

impl Overlays {
    /// The overlays of a session's state: the force estimate in operator coordinates
    /// (`r, θ, z, …`: the first three, N, turned into a Cartesian force at the tool with
    /// `F = F_r·r̂ + F_θ·θ̂ + F_z·ẑ` at the swing angle `joints_rad[0]`), the task target
    /// (`r, θ, z, …` → `(r cos θ, r sin θ, z)` in C0) and the joystick laws (the stiffest
    /// translation axis's share of its `K_min … K_max`).
    pub fn from_state(
        machine: &control_core::machine::Machine,
        joints_rad: &[f64],
        force: &[f64],
        target: &[f64],
        laws: Option<&[[f64; 3]; 6]>,
    ) -> Overlays {
        let swing = joints_rad.first().copied().unwrap_or(0.0);
        let (s, c) = swing.sin_cos();
        let force_n = (force.len() >= 3).then(|| {
            Vector3::new(c, s, 0.0) * force[0]
                + Vector3::new(-s, c, 0.0) * force[1]
                + Vector3::z() * force[2]
        });
        let target_m = (target.len() >= 3).then(|| {
            Point3::new(
                target[0] * target[1].cos(),
                target[0] * target[1].sin(),
                target[2],
            )
        });
        let stiffness = laws.map(|laws| {
            (0..3)
                .map(|a| {
                    let g = &machine.joystick.gains[a];
                    let span = (g.kp_max - g.kp_min).max(f64::MIN_POSITIVE);
                    ((laws[a][0] - g.kp_min) / span).clamp(0.0, 1.0)
                })
                .fold(0.0, f64::max)
        });
        Overlays {
            force_n: force_n.filter(|f| f.iter().all(|v| v.is_finite())),
            target_m: target_m.filter(|t| t.iter().all(|v| v.is_finite())),
            stiffness,
        }
    }
}
