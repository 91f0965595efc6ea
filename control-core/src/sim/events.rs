//! What the machine did, as a log says it: the step's events with the state they happened
//! in, one shape for a scenario's event list and a live session's event log.

use super::{BaseTilt, MachineSim, StepEvents, StrokeEnd, WorldEvent};
use crate::machine::Machine;

/// Something the simulated machine did, with what a log needs to say it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MachineEvent {
    /// A track lifted more than [`super::TIP_OVER_LIFT_M`].
    TipOver {
        /// The base's tilt then.
        tilt: BaseTilt,
        /// The static tip-over margin then, m.
        margin_m: f64,
    },
    /// Every track is back on the ground.
    TipOverCleared,
    /// A cylinder came to press on a stop.
    EndStop {
        /// The joint.
        joint: usize,
        /// Which end.
        end: StrokeEnd,
        /// The joint's angle then, rad.
        joint_rad: f64,
    },
    /// The machine fell over ([`MachineSim::fallen`]).
    FellOver {
        /// The base's tilt then.
        tilt: BaseTilt,
    },
    /// A tree was grabbed, cut or bunched, with the tool point then (C0, m): where the head
    /// held it, or dropped it on the bunch.
    World {
        /// What happened to which tree.
        event: WorldEvent,
        /// The tool point, C0, m.
        tool_m: [f64; 3],
    },
}

impl MachineEvent {
    /// The events of a step just taken, in the order a log lists them.
    pub fn of_step<const N: usize>(
        sim: &MachineSim<N>,
        stepped: &StepEvents,
    ) -> impl Iterator<Item = MachineEvent> {
        [
            stepped.tip_over.then(|| MachineEvent::TipOver {
                tilt: sim.base_tilt(),
                margin_m: sim.tip_over().margin_m,
            }),
            stepped.end_stop.map(|(joint, end)| MachineEvent::EndStop {
                joint,
                end,
                joint_rad: sim.joints_rad()[joint],
            }),
            stepped
                .tip_over_cleared
                .then_some(MachineEvent::TipOverCleared),
            stepped.world.map(|event| MachineEvent::World {
                event,
                tool_m: sim.tool_point().into(),
            }),
            stepped.fell_over.then(|| MachineEvent::FellOver {
                tilt: sim.base_tilt(),
            }),
        ]
        .into_iter()
        .flatten()
    }

    /// Its kind: `tip_over`, `tip_over_cleared`, `end_stop`, `fell_over`, `grabbed`, `cut`,
    /// `bunched`.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::TipOver { .. } => "tip_over",
            Self::TipOverCleared => "tip_over_cleared",
            Self::EndStop { .. } => "end_stop",
            Self::FellOver { .. } => "fell_over",
            Self::World { event, .. } => match event {
                WorldEvent::Grabbed(_) => "grabbed",
                WorldEvent::Cut(_) => "cut",
                WorldEvent::Bunched(_) => "bunched",
            },
        }
    }

    /// What happened, in words (joints named as `machine` names them).
    pub fn detail(&self, machine: &Machine) -> String {
        match self {
            Self::TipOver { tilt, margin_m } => format!(
                "a track lifted {:.0} mm (pitch {:.2}°, roll {:.2}°; static margin {margin_m:.3} m)",
                tilt.track_lift_m * 1e3,
                tilt.pitch_rad.to_degrees(),
                tilt.roll_rad.to_degrees(),
            ),
            Self::TipOverCleared => String::new(),
            Self::EndStop {
                joint,
                end,
                joint_rad,
            } => format!(
                "{} cylinder {} (its joint at {:.2}°)",
                machine.joints.get(*joint).map_or("?", |j| j.name.as_str()),
                match end {
                    StrokeEnd::Retracted => "fully retracted",
                    StrokeEnd::Extended => "fully extended",
                },
                joint_rad.to_degrees()
            ),
            Self::FellOver { tilt } => format!(
                "the machine fell over: its centre of mass passed the footprint's edge (pitch \
                 {:.1}°, roll {:.1}°, a track {:.0} mm up)",
                tilt.pitch_rad.to_degrees(),
                tilt.roll_rad.to_degrees(),
                tilt.track_lift_m * 1e3
            ),
            Self::World {
                event: WorldEvent::Grabbed(i) | WorldEvent::Cut(i) | WorldEvent::Bunched(i),
                tool_m: [x, y, z],
            } => format!("tree {i}, the head at ({x:.2}, {y:.2}, {z:.2}) m in C0"),
        }
    }
}
