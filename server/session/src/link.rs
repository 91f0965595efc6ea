//! What a session knows of one of its links (to the machine's I/O computer, to a joystick
//! gateway): its counters and its health, whatever carries it (`hardware::protocol` counts
//! them).

/// The health of a link.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkHealth {
    /// Nothing fresh yet.
    Waiting,
    /// Fresh frames are arriving.
    Healthy,
    /// None for the stale time: hold the last values.
    Stale,
    /// None for the watchdog time: valves neutral, fault.
    Lost,
}

/// Counters of a link.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct LinkStats {
    /// Fresh frames accepted.
    pub accepted: u64,
    /// Frames missing in the sequence.
    pub lost: u64,
    /// Duplicates, late and replayed frames dropped.
    pub stale: u64,
    /// Datagrams that were not frames of this link (all of the below included).
    pub invalid: u64,
    /// Of those, frames whose MAC did not match the key.
    pub unauthenticated: u64,
    /// Of those, frames of another protocol version (version 1 included).
    pub other_version: u64,
    /// Hellos: authenticated frames that did not name this end's epoch.
    pub hellos: u64,
    /// Restarts of the peer (a fresh frame of a new epoch).
    pub restarts: u64,
}

/// What a session reports of one of its links: the counters and its health now.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct LinkReport {
    /// The counters.
    #[serde(flatten)]
    pub stats: LinkStats,
    /// The health.
    pub health: LinkHealth,
}
