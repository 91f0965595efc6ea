//! Pure, deterministic math and control for hydrotwin.
//!
//! No I/O, no async, no allocation per tick. SI units inside (m, rad, N, N·m, Pa, s); the
//! thesis's table units (mm, in², N/mm, kN) are converted once, in [`description`].
#![warn(missing_docs)]

pub mod analysis;
pub mod arm;
pub mod controller;
pub mod description;
pub mod dynamics;
pub mod estimation;
pub mod hydraulics;
pub mod kinematics;
pub mod machine;
pub mod master;
pub mod signal;
pub mod sim;
pub mod trig;
