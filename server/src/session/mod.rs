//! Live sessions: the control loop on its own OS thread at a fixed rate.

pub mod timing;
