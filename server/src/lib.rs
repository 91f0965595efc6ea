//! hydrotwin: the server and command-line tools around `control-core`.
//!
//! Only this crate knows file and wire formats: it reads machine descriptions (TOML) and
//! speaks JSON, converting to and from the core's SI types.

pub mod catalog;
pub mod cli;
pub mod fuzzing;
pub mod hardware;
pub mod identify;
pub mod input;
pub mod machines;
pub mod record;
pub mod render;
pub mod scenario;
pub mod scene;
pub mod serve;
pub mod session;
pub mod stream;
pub mod topics;
