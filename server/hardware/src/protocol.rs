//! The hardware link's wire format (`docs/hardware-protocol.md`, version 2): frames, their
//! encoding under the link's key (HMAC-SHA-256) and decoding, and one end of a link
//! ([`LinkEnd`]: its epoch, its sequence, the pairing with the peer's epoch, loss, replays,
//! staleness). Pure but for the key's file and the epoch's randomness: no sockets and no
//! clock; the caller passes bytes and times.

use hmac::{Hmac, Mac};
use sha2::Sha256;

/// `"HT"`.
pub const MAGIC: [u8; 2] = [0x48, 0x54];
/// Protocol version.
pub const VERSION: u8 = 2;
/// Largest frame, bytes.
pub const MAX_FRAME_BYTES: usize = 1024;
/// Header bytes before the payload.
const HEADER_BYTES: usize = 38;
/// MAC bytes after the payload (HMAC-SHA-256, untruncated).
pub const MAC_BYTES: usize = 32;
/// Sensor status bit 0: the valves are powered (driven from a fresh enabled command).
pub const STATUS_VALVES_POWERED: u8 = 1;
/// Sensor status bit 1: the machine's own e-stop is pressed.
pub const STATUS_MACHINE_ESTOP: u8 = 2;
/// Command flag bit 0: enable (the machine drives its valves only from fresh frames with it).
pub const COMMAND_ENABLE: u8 = 1;
/// Command flag bit 1: valves neutral now.
pub const COMMAND_NEUTRAL: u8 = 2;

/// Past peer epochs an end remembers, so that a replay of an earlier run of its peer is
/// refused.
const RETIRED_EPOCHS: usize = 8;

/// A link's shared secret, 32 bytes, kept in the machine's and the server's configuration
/// (a file of 64 hex digits, readable by its owner only). Its `Debug` shows no byte.
#[derive(Clone, PartialEq, Eq)]
pub struct LinkKey([u8; 32]);

impl std::fmt::Debug for LinkKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("LinkKey(..)")
    }
}

impl LinkKey {
    /// The key of 32 bytes.
    pub fn new(bytes: [u8; 32]) -> Self {
        Self(bytes)
    }

    /// A new random key from the operating system.
    pub fn generate() -> Result<Self, String> {
        let mut bytes = [0u8; 32];
        getrandom::fill(&mut bytes).map_err(|e| format!("no randomness: {e}"))?;
        Ok(Self(bytes))
    }

    /// From 64 hex digits (surrounding white space ignored).
    pub fn from_hex(text: &str) -> Result<Self, String> {
        let text = text.trim();
        if text.len() != 64 || !text.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(format!(
                "a link key is 64 hex digits, not {} characters",
                text.len()
            ));
        }
        let mut bytes = [0u8; 32];
        for (i, byte) in bytes.iter_mut().enumerate() {
            *byte = u8::from_str_radix(&text[2 * i..2 * i + 2], 16)
                .map_err(|_| "a link key is 64 hex digits".to_string())?;
        }
        Ok(Self(bytes))
    }

    /// As 64 hex digits.
    pub fn to_hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }

    /// Reads a key file; refused when others than its owner may read it (Unix).
    pub fn read(path: &std::path::Path) -> Result<Self, String> {
        let shown = path.display();
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(path)
                .map_err(|e| format!("link key {shown}: {e}"))?
                .permissions()
                .mode();
            if mode & 0o077 != 0 {
                return Err(format!(
                    "link key {shown} is readable by others (mode {:o}): chmod 600 it",
                    mode & 0o777
                ));
            }
        }
        let text = std::fs::read_to_string(path).map_err(|e| format!("link key {shown}: {e}"))?;
        Self::from_hex(&text).map_err(|e| format!("link key {shown}: {e}"))
    }

    /// Writes a new random key to `path` (which must not exist), readable by its owner only.
    pub fn write_new(path: &std::path::Path) -> Result<Self, String> {
        use std::io::Write;
        let key = Self::generate()?;
        let mut options = std::fs::OpenOptions::new();
        options.write(true).create_new(true);
        #[cfg(unix)]
        std::os::unix::fs::OpenOptionsExt::mode(&mut options, 0o600);
        let mut file = options
            .open(path)
            .map_err(|e| format!("link key {}: {e}", path.display()))?;
        writeln!(file, "{}", key.to_hex())
            .map_err(|e| format!("link key {}: {e}", path.display()))?;
        Ok(key)
    }

    fn mac(&self) -> Hmac<Sha256> {
        // HMAC takes a key of any length; 32 bytes never fail.
        <Hmac<Sha256> as Mac>::new_from_slice(&self.0).unwrap_or_else(|_| unreachable!())
    }
}

/// A random epoch for one run of a link's end (never 0, which means "none").
pub fn new_epoch() -> Result<u64, String> {
    let mut bytes = [0u8; 8];
    getrandom::fill(&mut bytes).map_err(|e| format!("no randomness: {e}"))?;
    Ok(u64::from_le_bytes(bytes).max(1))
}

/// What a frame carries.
#[derive(Clone, Debug, PartialEq)]
pub enum Payload {
    /// Machine → server: measured joints (rad), `[head, rod]` pressures (Pa), status bits.
    Sensor {
        /// Joint angles, rad.
        joints_rad: Vec<f64>,
        /// Pressures per joint, Pa.
        pressures_pa: Vec<[f64; 2]>,
        /// Bit 0 valves powered, bit 1 machine e-stop pressed.
        status: u8,
    },
    /// Server → machine: joint set-points (rad) and flags.
    Command {
        /// Set-points, rad.
        setpoints_rad: Vec<f64>,
        /// Bit 0 enable, bit 1 valves neutral.
        flags: u8,
    },
    /// Gateway → server: the handle's pose and velocity per axis, buttons.
    JoystickState {
        /// x, y, z (m), rx, ry, rz (rad).
        pose: [f64; 6],
        /// Their rates.
        velocity: [f64; 6],
        /// Bit 0 deadman held.
        buttons: u8,
    },
    /// Server → gateway: stiffness, damping, offset per axis.
    JoystickCommand {
        /// `[stiffness, damping, offset]` per axis.
        axes: [[f64; 3]; 6],
    },
}

impl Payload {
    /// Its joints (0 for the joystick's kinds).
    pub fn joints(&self) -> usize {
        match self {
            Self::Sensor { joints_rad, .. } => joints_rad.len(),
            Self::Command { setpoints_rad, .. } => setpoints_rad.len(),
            Self::JoystickState { .. } | Self::JoystickCommand { .. } => 0,
        }
    }

    /// The kind byte.
    pub fn kind(&self) -> u8 {
        match self {
            Self::Sensor { .. } => 1,
            Self::Command { .. } => 2,
            Self::JoystickState { .. } => 3,
            Self::JoystickCommand { .. } => 4,
        }
    }
}

/// A frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// The sender's epoch: random for each run of it, never 0.
    pub epoch: u64,
    /// The receiver's epoch as the sender last heard it (0: not yet). A frame that does not
    /// name the receiver's own epoch is only a hello: it drives nothing.
    pub peer_epoch: u64,
    /// +1 per frame from this sender in its epoch, from 1.
    pub sequence: u64,
    /// The sender's monotonic clock, ns.
    pub timestamp_ns: u64,
    /// What it carries.
    pub payload: Payload,
}

/// Why bytes are not a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Shorter than a header and MAC, or longer than [`MAX_FRAME_BYTES`].
    #[error("{0} bytes is not a frame size")]
    Size(usize),
    /// Not `"HT"`.
    #[error("bad magic")]
    Magic,
    /// Another protocol version (version 1, without a MAC, included).
    #[error("version {0} (this is {VERSION})")]
    Version(u8),
    /// The MAC does not match the link's key: not from the peer, or altered.
    #[error("not authenticated by the link's key")]
    Mac,
    /// Unknown kind.
    #[error("unknown kind {0}")]
    Kind(u8),
    /// The payload length field disagrees with the datagram.
    #[error("payload length {declared} in a datagram with room for {actual}")]
    Length {
        /// Declared.
        declared: usize,
        /// Present.
        actual: usize,
    },
    /// The payload's size is wrong for its kind (or joint count).
    #[error("payload of {0} bytes does not fit its kind")]
    Payload(usize),
    /// A non-finite number.
    #[error("a non-finite number")]
    NotFinite,
    /// Too many joints to encode.
    #[error("{0} joints (at most 16)")]
    Joints(usize),
    /// A frame this link does not carry: another kind, or another joint count than the
    /// machine's.
    #[error("a kind {kind} frame of {joints} joints on a link that carries {expected}")]
    Unexpected {
        /// Its kind byte.
        kind: u8,
        /// Its joints (0 for the joystick's kinds).
        joints: usize,
        /// What the link carries, in words.
        expected: &'static str,
    },
}

/// Most joints a frame carries.
const MAX_JOINTS: usize = 16;

/// Appends finite numbers; a non-finite one is an error.
fn put_f64s(out: &mut Vec<u8>, values: impl IntoIterator<Item = f64>) -> Result<(), FrameError> {
    for v in values {
        if !v.is_finite() {
            return Err(FrameError::NotFinite);
        }
        out.extend_from_slice(&v.to_le_bytes());
    }
    Ok(())
}

/// Encodes a frame under `key`. Errors only for more than 16 joints or a non-finite number.
pub fn encode(frame: &Frame, key: &LinkKey) -> Result<Vec<u8>, FrameError> {
    let mut out = Vec::with_capacity(256);
    encode_into(frame, key, &mut out)?;
    Ok(out)
}

/// Encodes a frame under `key` into `out` (cleared first; its capacity is reused, so a sender
/// that keeps one buffer allocates nothing per frame). On an error `out` holds no frame.
pub fn encode_into(frame: &Frame, key: &LinkKey, out: &mut Vec<u8>) -> Result<(), FrameError> {
    let header = FrameHeader {
        epoch: frame.epoch,
        peer_epoch: frame.peer_epoch,
        sequence: frame.sequence,
        timestamp_ns: frame.timestamp_ns,
    };
    encode_parts(&header, &frame.payload, key, out)
}

/// A frame's fields but its payload.
struct FrameHeader {
    epoch: u64,
    peer_epoch: u64,
    sequence: u64,
    timestamp_ns: u64,
}

fn encode_parts(
    header: &FrameHeader,
    payload: &Payload,
    key: &LinkKey,
    out: &mut Vec<u8>,
) -> Result<(), FrameError> {
    out.clear();
    out.extend_from_slice(&MAGIC);
    out.push(VERSION);
    out.push(payload.kind());
    out.extend_from_slice(&header.epoch.to_le_bytes());
    out.extend_from_slice(&header.peer_epoch.to_le_bytes());
    out.extend_from_slice(&header.sequence.to_le_bytes());
    out.extend_from_slice(&header.timestamp_ns.to_le_bytes());
    out.extend_from_slice(&[0, 0]); // the payload length, written below
    let written = encode_payload(payload, out);
    if let Err(e) = written {
        out.clear();
        return Err(e);
    }
    let length = (out.len() - HEADER_BYTES) as u16;
    out[HEADER_BYTES - 2..HEADER_BYTES].copy_from_slice(&length.to_le_bytes());
    let mut mac = key.mac();
    mac.update(out);
    out.extend_from_slice(&mac.finalize().into_bytes());
    Ok(())
}

fn encode_payload(payload: &Payload, out: &mut Vec<u8>) -> Result<(), FrameError> {
    match payload {
        Payload::Sensor {
            joints_rad,
            pressures_pa,
            status,
        } => {
            let n = joints_rad.len();
            if n > MAX_JOINTS || pressures_pa.len() != n {
                return Err(FrameError::Joints(n.max(pressures_pa.len())));
            }
            out.push(n as u8);
            put_f64s(out, joints_rad.iter().copied())?;
            put_f64s(out, pressures_pa.iter().flatten().copied())?;
            out.push(*status);
        }
        Payload::Command {
            setpoints_rad,
            flags,
        } => {
            if setpoints_rad.len() > MAX_JOINTS {
                return Err(FrameError::Joints(setpoints_rad.len()));
            }
            out.push(setpoints_rad.len() as u8);
            put_f64s(out, setpoints_rad.iter().copied())?;
            out.push(*flags);
        }
        Payload::JoystickState {
            pose,
            velocity,
            buttons,
        } => {
            put_f64s(out, pose.iter().chain(velocity).copied())?;
            out.push(*buttons);
        }
        Payload::JoystickCommand { axes } => {
            put_f64s(out, axes.iter().flatten().copied())?;
        }
    }
    Ok(())
}

/// Reads little-endian fields from a payload.
struct Cursor<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Cursor<'_> {
    fn u8(&mut self) -> Option<u8> {
        let v = *self.bytes.get(self.at)?;
        self.at += 1;
        Some(v)
    }

    fn f64(&mut self) -> Option<f64> {
        let chunk = self.bytes.get(self.at..self.at + 8)?;
        self.at += 8;
        let v = f64::from_le_bytes(chunk.try_into().ok()?);
        v.is_finite().then_some(v)
    }

    fn f64s<const K: usize>(&mut self) -> Option<[f64; K]> {
        let mut out = [0.0; K];
        for v in &mut out {
            *v = self.f64()?;
        }
        Some(out)
    }
}

/// Decodes one datagram under `key`: its size, magic and version, then its MAC (compared in
/// constant time) before anything else of it is read.
pub fn decode(bytes: &[u8], key: &LinkKey) -> Result<Frame, FrameError> {
    let size = bytes.len();
    if !(HEADER_BYTES + MAC_BYTES..=MAX_FRAME_BYTES).contains(&size) {
        return Err(FrameError::Size(size));
    }
    if bytes[0..2] != MAGIC {
        return Err(FrameError::Magic);
    }
    if bytes[2] != VERSION {
        return Err(FrameError::Version(bytes[2]));
    }
    let (body, tag) = bytes.split_at(size - MAC_BYTES);
    let mut mac = key.mac();
    mac.update(body);
    mac.verify_slice(tag).map_err(|_| FrameError::Mac)?;
    decode_authenticated(body)
}

/// The frame of bytes whose MAC has been checked (the datagram less its MAC). Public for the
/// fuzzers, which cannot forge a MAC; a link reads frames through [`decode`] only.
pub fn decode_authenticated(body: &[u8]) -> Result<Frame, FrameError> {
    let size = body.len() + MAC_BYTES;
    if body.len() < HEADER_BYTES || size > MAX_FRAME_BYTES {
        return Err(FrameError::Size(size));
    }
    let bytes = body;
    let kind = bytes[3];
    if !(1..=4).contains(&kind) {
        return Err(FrameError::Kind(kind));
    }
    let declared = usize::from(u16::from_le_bytes([bytes[36], bytes[37]]));
    let actual = body.len() - HEADER_BYTES;
    if declared != actual {
        return Err(FrameError::Length { declared, actual });
    }
    let word = |at: usize| {
        let mut w = [0u8; 8];
        w.copy_from_slice(&bytes[at..at + 8]);
        u64::from_le_bytes(w)
    };
    let (epoch, peer_epoch, sequence, timestamp_ns) = (word(4), word(12), word(20), word(28));
    let payload_bytes = &body[HEADER_BYTES..];
    let mut c = Cursor {
        bytes: payload_bytes,
        at: 0,
    };
    let wrong = || FrameError::Payload(actual);
    let expected_len = |n: usize| match kind {
        1 => 1 + 8 * 3 * n + 1,
        2 => 1 + 8 * n + 1,
        3 => 8 * 12 + 1,
        _ => 8 * 18,
    };
    let n = if kind <= 2 {
        usize::from(*payload_bytes.first().ok_or_else(wrong)?)
    } else {
        0
    };
    if n > MAX_JOINTS || actual != expected_len(n) {
        return Err(wrong());
    }
    let payload = match kind {
        1 => {
            c.u8();
            let joints_rad = (0..n).map(|_| c.f64()).collect::<Option<Vec<_>>>();
            let pressures_pa = (0..n).map(|_| c.f64s::<2>()).collect::<Option<Vec<_>>>();
            match (joints_rad, pressures_pa, c.u8()) {
                (Some(joints_rad), Some(pressures_pa), Some(status)) => Payload::Sensor {
                    joints_rad,
                    pressures_pa,
                    status,
                },
                _ => return Err(FrameError::NotFinite),
            }
        }
        2 => {
            c.u8();
            let setpoints_rad = (0..n).map(|_| c.f64()).collect::<Option<Vec<_>>>();
            match (setpoints_rad, c.u8()) {
                (Some(setpoints_rad), Some(flags)) => Payload::Command {
                    setpoints_rad,
                    flags,
                },
                _ => return Err(FrameError::NotFinite),
            }
        }
        3 => match (c.f64s::<6>(), c.f64s::<6>(), c.u8()) {
            (Some(pose), Some(velocity), Some(buttons)) => Payload::JoystickState {
                pose,
                velocity,
                buttons,
            },
            _ => return Err(FrameError::NotFinite),
        },
        _ => {
            let mut axes = [[0.0; 3]; 6];
            for axis in &mut axes {
                *axis = c.f64s::<3>().ok_or(FrameError::NotFinite)?;
            }
            Payload::JoystickCommand { axes }
        }
    };
    Ok(Frame {
        epoch,
        peer_epoch,
        sequence,
        timestamp_ns,
        payload,
    })
}

/// What [`LinkEnd::accept`] did with a datagram.
#[derive(Clone, Debug, PartialEq)]
pub enum Received {
    /// A fresh frame of the paired peer: authenticated, naming this end's epoch, newer than
    /// the last of its epoch; `lost` frames were skipped before it. `restarted`: the first of
    /// a new epoch of a peer this end was paired with (the peer restarted).
    Frame {
        /// The frame.
        frame: Frame,
        /// Frames missing between the previous accepted one and this.
        lost: u64,
        /// The peer's new run: its earlier epoch retired.
        restarted: bool,
    },
    /// An authenticated frame that does not name this end's epoch: a peer that has not heard
    /// this run of it yet (or a replay of an earlier run). It drives nothing and feeds no
    /// watchdog; while no fresh frame arrives, its epoch is what this end names.
    Hello {
        /// The sender's epoch.
        epoch: u64,
    },
    /// Not newer than the last fresh frame of its epoch, or of a retired epoch: a duplicate,
    /// reordered or replayed.
    Stale,
    /// Not a frame of this link: unauthenticated, another version, malformed, or of a kind
    /// or shape the link does not carry.
    Invalid(FrameError),
}

pub use hydrotwin_session::link::{LinkHealth, LinkReport, LinkStats};

/// The frames a link carries: one kind, and for the machine's kinds its joint count.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Carries {
    /// Sensor frames of this many joints (the server's side of a machine link).
    Sensor(usize),
    /// Command frames of this many joints (the machine's side).
    Command(usize),
    /// Joystick state frames (the server's side of a gateway link).
    JoystickState,
    /// Joystick command frames (the gateway's side).
    JoystickCommand,
}

impl Carries {
    fn admits(self, payload: &Payload) -> bool {
        match (self, payload) {
            (Self::Sensor(n), Payload::Sensor { joints_rad, .. }) => joints_rad.len() == n,
            (Self::Command(n), Payload::Command { setpoints_rad, .. }) => setpoints_rad.len() == n,
            (Self::JoystickState, Payload::JoystickState { .. })
            | (Self::JoystickCommand, Payload::JoystickCommand { .. }) => true,
            _ => false,
        }
    }

    fn words(self) -> &'static str {
        match self {
            Self::Sensor(_) => "the machine's sensor frames",
            Self::Command(_) => "the machine's command frames",
            Self::JoystickState => "joystick state frames",
            Self::JoystickCommand => "joystick command frames",
        }
    }
}

/// The peer an end is paired with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Peer {
    epoch: u64,
    last_sequence: u64,
}

/// One end of a link: its key, its own epoch and sequence for what it sends, and what it
/// knows of its peer for what it receives — the pairing and the watchdog, on the caller's
/// clock (ns). A frame counts only when authenticated, of the kind and shape the link
/// carries, naming this end's epoch (so a recording of an earlier run is no use), and newer
/// than the last of its sender's epoch (so a replay of this run is none either). A peer's
/// new epoch, naming this end's, is its restart: the earlier one is retired.
#[derive(Clone, Debug)]
pub struct LinkEnd {
    key: LinkKey,
    carries: Carries,
    epoch: u64,
    sequence: u64,
    peer: Option<Peer>,
    /// The epoch of the newest hello heard while no fresh frame arrives.
    hello: Option<u64>,
    retired: [u64; RETIRED_EPOCHS],
    retired_next: usize,
    last_fresh_ns: Option<u64>,
    /// No fresh frame for this long: [`LinkHealth::Stale`], ns.
    pub stale_after_ns: u64,
    /// No fresh frame for this long: [`LinkHealth::Lost`], ns.
    pub lost_after_ns: u64,
    stats: LinkStats,
}

impl LinkEnd {
    /// An end under `key` receiving what `carries` names, in its run `epoch` (non-zero;
    /// [`new_epoch`]); stale after 20 ms, lost after 100 ms.
    pub fn new(key: LinkKey, carries: Carries, epoch: u64) -> Self {
        Self {
            key,
            carries,
            epoch: epoch.max(1),
            sequence: 0,
            peer: None,
            hello: None,
            retired: [0; RETIRED_EPOCHS],
            retired_next: 0,
            last_fresh_ns: None,
            stale_after_ns: 20_000_000,
            lost_after_ns: 100_000_000,
            stats: LinkStats::default(),
        }
    }

    /// This end's epoch.
    pub fn epoch(&self) -> u64 {
        self.epoch
    }

    /// The peer's epoch this end names in what it sends: the newest hello's heard since the
    /// last fresh frame (one heard only while the link was not healthy: a peer's new run),
    /// else the paired peer's, else 0.
    pub fn peer_epoch(&self) -> u64 {
        self.hello.or(self.peer.map(|p| p.epoch)).unwrap_or(0)
    }

    /// Encodes `payload` made at `now_ns` as this end's next frame into `out` (its capacity
    /// reused).
    pub fn seal_into(
        &mut self,
        payload: &Payload,
        now_ns: u64,
        out: &mut Vec<u8>,
    ) -> Result<(), FrameError> {
        self.sequence += 1;
        let header = FrameHeader {
            epoch: self.epoch,
            peer_epoch: self.peer_epoch(),
            sequence: self.sequence,
            timestamp_ns: now_ns,
        };
        encode_parts(&header, payload, &self.key, out)
    }

    /// Takes one datagram received at `now_ns`.
    pub fn accept(&mut self, bytes: &[u8], now_ns: u64) -> Received {
        let decoded = decode(bytes, &self.key).and_then(|frame| {
            if self.carries.admits(&frame.payload) {
                Ok(frame)
            } else {
                Err(FrameError::Unexpected {
                    kind: frame.payload.kind(),
                    joints: frame.payload.joints(),
                    expected: self.carries.words(),
                })
            }
        });
        let frame = match decoded {
            Ok(frame) => frame,
            Err(e) => {
                self.stats.invalid += 1;
                match e {
                    FrameError::Mac => self.stats.unauthenticated += 1,
                    FrameError::Version(_) => self.stats.other_version += 1,
                    _ => {}
                }
                return Received::Invalid(e);
            }
        };
        if self.retired.contains(&frame.epoch) {
            self.stats.stale += 1;
            return Received::Stale;
        }
        if frame.peer_epoch != self.epoch {
            self.stats.hellos += 1;
            if self.health(now_ns) != LinkHealth::Healthy {
                self.hello = Some(frame.epoch);
            }
            return Received::Hello { epoch: frame.epoch };
        }
        let (lost, restarted) = match self.peer {
            Some(peer) if peer.epoch == frame.epoch => {
                if frame.sequence <= peer.last_sequence {
                    self.stats.stale += 1;
                    return Received::Stale;
                }
                (frame.sequence - peer.last_sequence - 1, false)
            }
            Some(peer) => {
                self.retired[self.retired_next] = peer.epoch;
                self.retired_next = (self.retired_next + 1) % RETIRED_EPOCHS;
                self.stats.restarts += 1;
                (0, true)
            }
            None => (0, false),
        };
        self.peer = Some(Peer {
            epoch: frame.epoch,
            last_sequence: frame.sequence,
        });
        self.hello = None;
        self.last_fresh_ns = Some(now_ns);
        self.stats.accepted += 1;
        self.stats.lost += lost;
        Received::Frame {
            frame,
            lost,
            restarted,
        }
    }

    /// The link's health at `now_ns`.
    pub fn health(&self, now_ns: u64) -> LinkHealth {
        match self.last_fresh_ns {
            None => LinkHealth::Waiting,
            Some(at) => {
                let quiet = now_ns.saturating_sub(at);
                if quiet >= self.lost_after_ns {
                    LinkHealth::Lost
                } else if quiet >= self.stale_after_ns {
                    LinkHealth::Stale
                } else {
                    LinkHealth::Healthy
                }
            }
        }
    }

    /// The counters.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// The counters and the health at `now_ns`.
    pub fn report(&self, now_ns: u64) -> LinkReport {
        LinkReport {
            stats: self.stats,
            health: self.health(now_ns),
        }
    }
}
