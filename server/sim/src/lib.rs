//! hydrotwin's offline layer: the machine files, the scenarios that run them in simulation
//! with their metrics, and parameter identification from recordings.

pub mod described;
pub mod failure;
pub mod identify;
pub mod input;
pub mod machines;
pub mod scenario;
