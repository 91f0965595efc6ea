//! Live sessions: the control loop on its own OS thread at a fixed rate, its backends and
//! its safety functions.

pub mod backend;
pub mod link;
pub mod live;
pub mod plausibility;
pub mod safety;
pub mod timing;
