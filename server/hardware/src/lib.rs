//! The hardware backend's link to the machine and the joystick gateway
//! (`docs/hardware-protocol.md`), and the rig that simulates a machine behind it.

pub mod gateway;
pub mod machine_link;
pub mod protocol;
pub mod rig;
