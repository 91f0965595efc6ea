//! Shared helpers for the cross-crate integration tests in `tests/tests/`.

pub mod golden;

use control_core::kinematics::{Excavator, FellerBuncher, wrapped_difference};
use control_core::machine::{Arm, Machine};

/// The built-in excavator, loaded through the real file loader.
pub fn excavator_machine() -> Machine {
    match hydrotwin::machines::load("excavator-cat215") {
        Ok(machine) => machine,
        Err(error) => panic!("built-in excavator does not load: {error}"),
    }
}

/// The built-in feller-buncher, loaded through the real file loader.
pub fn feller_buncher_machine() -> Machine {
    match hydrotwin::machines::load("feller-buncher-cat325") {
        Ok(machine) => machine,
        Err(error) => panic!("built-in feller-buncher does not load: {error}"),
    }
}

/// The excavator's kinematics.
pub fn excavator() -> Excavator {
    match excavator_machine().arm {
        Arm::Excavator(arm) => arm,
        Arm::FellerBuncher(_) => panic!("excavator-cat215 is not an excavator"),
    }
}

/// The feller-buncher's kinematics.
pub fn feller_buncher() -> FellerBuncher {
    match feller_buncher_machine().arm {
        Arm::FellerBuncher(arm) => arm,
        Arm::Excavator(_) => panic!("feller-buncher-cat325 is not a feller-buncher"),
    }
}

/// `true` when every angle of `a` equals that of `b` modulo 2π within `tolerance_rad`.
pub fn same_angles(a: &[f64], b: &[f64], tolerance_rad: f64) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| wrapped_difference(*x, *y).abs() <= tolerance_rad)
}
