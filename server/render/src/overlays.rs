//! The session state that what is drawn besides the machine — the force arrow, the target
//! ghost, the stiffness gauge ([`Overlays`], `hydrotwin_scene`) — comes from, decoded from
//! the streamed or recorded topics.

use hydrotwin_record::topics::{self, Message, Topic, values};
pub use hydrotwin_scene::Overlays;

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
