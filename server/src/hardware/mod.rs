//! The hardware backend's link to the machine and the joystick gateway
//! (`docs/hardware-protocol.md`).

pub mod protocol;
