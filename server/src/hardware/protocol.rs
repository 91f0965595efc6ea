//! The hardware link's wire format (`docs/hardware-protocol.md`): frames, their encoding and
//! decoding, and the receiving state machine (sequence, loss, duplicates, staleness). Pure:
//! no sockets and no clock; the caller passes bytes and times.

/// `"HT"`.
pub const MAGIC: [u8; 2] = [0x48, 0x54];
/// Protocol version.
pub const VERSION: u8 = 1;
/// Largest frame, bytes.
pub const MAX_FRAME_BYTES: usize = 1024;
/// Header bytes before the payload.
const HEADER_BYTES: usize = 18;
/// CRC bytes after the payload.
const CRC_BYTES: usize = 4;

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
    /// Per sender and kind, +1 per frame.
    pub sequence: u32,
    /// The sender's monotonic clock, ns.
    pub timestamp_ns: u64,
    /// What it carries.
    pub payload: Payload,
}

/// Why bytes are not a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Shorter than a header and CRC, or longer than [`MAX_FRAME_BYTES`].
    #[error("{0} bytes is not a frame size")]
    Size(usize),
    /// Not `"HT"`.
    #[error("bad magic")]
    Magic,
    /// Another protocol version.
    #[error("version {0} (this is {VERSION})")]
    Version(u8),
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
    /// The CRC does not match.
    #[error("CRC mismatch")]
    Crc,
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

/// Encodes a frame. Errors only for more than 16 joints or a non-finite number.
pub fn encode(frame: &Frame) -> Result<Vec<u8>, FrameError> {
    let mut out = Vec::with_capacity(256);
    encode_into(frame, &mut out)?;
    Ok(out)
}

/// Encodes a frame into `out` (cleared first; its capacity is reused, so a sender that keeps
/// one buffer allocates nothing per frame). On an error `out` holds no frame.
pub fn encode_into(frame: &Frame, out: &mut Vec<u8>) -> Result<(), FrameError> {
    out.clear();
    out.extend_from_slice(&MAGIC);
    out.push(VERSION);
    out.push(frame.payload.kind());
    out.extend_from_slice(&frame.sequence.to_le_bytes());
    out.extend_from_slice(&frame.timestamp_ns.to_le_bytes());
    out.extend_from_slice(&[0, 0]); // the payload length, written below
    let written = encode_payload(&frame.payload, out);
    if let Err(e) = written {
        out.clear();
        return Err(e);
    }
    let length = (out.len() - HEADER_BYTES) as u16;
    out[HEADER_BYTES - 2..HEADER_BYTES].copy_from_slice(&length.to_le_bytes());
    let crc = crc32fast::hash(out);
    out.extend_from_slice(&crc.to_le_bytes());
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

/// Decodes one datagram.
pub fn decode(bytes: &[u8]) -> Result<Frame, FrameError> {
    let size = bytes.len();
    if !(HEADER_BYTES + CRC_BYTES..=MAX_FRAME_BYTES).contains(&size) {
        return Err(FrameError::Size(size));
    }
    if bytes[0..2] != MAGIC {
        return Err(FrameError::Magic);
    }
    if bytes[2] != VERSION {
        return Err(FrameError::Version(bytes[2]));
    }
    let kind = bytes[3];
    if !(1..=4).contains(&kind) {
        return Err(FrameError::Kind(kind));
    }
    let declared = usize::from(u16::from_le_bytes([bytes[16], bytes[17]]));
    let actual = size - HEADER_BYTES - CRC_BYTES;
    if declared != actual {
        return Err(FrameError::Length { declared, actual });
    }
    let (body, crc) = bytes.split_at(size - CRC_BYTES);
    let crc = u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]);
    if crc32fast::hash(body) != crc {
        return Err(FrameError::Crc);
    }
    let sequence = u32::from_le_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]);
    let mut stamp = [0u8; 8];
    stamp.copy_from_slice(&bytes[8..16]);
    let timestamp_ns = u64::from_le_bytes(stamp);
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
        sequence,
        timestamp_ns,
        payload,
    })
}

/// What [`Receiver::accept`] did with a datagram.
#[derive(Clone, Debug, PartialEq)]
pub enum Received {
    /// A newer frame; `lost` frames were skipped before it.
    Frame {
        /// The frame.
        frame: Frame,
        /// Frames missing between the previous accepted one and this.
        lost: u32,
    },
    /// Not newer than the last accepted frame of its kind: a duplicate or reordered.
    Stale,
    /// Not a frame.
    Invalid(FrameError),
}

/// The health of a link.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkHealth {
    /// Nothing accepted yet.
    Waiting,
    /// Frames are arriving.
    Healthy,
    /// None for the stale time: hold the last values.
    Stale,
    /// None for the watchdog time: valves neutral, fault.
    Lost,
}

/// Counters of a link.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct LinkStats {
    /// Accepted frames.
    pub accepted: u64,
    /// Frames missing in the sequence.
    pub lost: u64,
    /// Duplicates and late frames dropped.
    pub stale: u64,
    /// Datagrams that were not frames.
    pub invalid: u64,
}

/// What a session reports of one of its links: the receiver's counters and its health now.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct LinkReport {
    /// The counters.
    #[serde(flatten)]
    pub stats: LinkStats,
    /// The health.
    pub health: LinkHealth,
}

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

/// The receiving side of a link: what it carries, sequence tracking per kind and the
/// watchdog, driven by the caller's clock (ns). Only frames the link carries count: any other
/// kind or shape is invalid and feeds no watchdog.
#[derive(Clone, Debug)]
pub struct Receiver {
    /// `None`: any frame (the fuzzers and the protocol's own tests).
    carries: Option<Carries>,
    last_sequence: [Option<u32>; 4],
    last_accepted_ns: Option<u64>,
    /// No frame for this long: [`LinkHealth::Stale`], ns.
    pub stale_after_ns: u64,
    /// No frame for this long: [`LinkHealth::Lost`], ns.
    pub lost_after_ns: u64,
    stats: LinkStats,
}

impl Default for Receiver {
    /// Stale after 20 ms, lost after 100 ms.
    fn default() -> Self {
        Self {
            carries: None,
            last_sequence: [None; 4],
            last_accepted_ns: None,
            stale_after_ns: 20_000_000,
            lost_after_ns: 100_000_000,
            stats: LinkStats::default(),
        }
    }
}

impl Receiver {
    /// A receiver of the frames a link `carries` (stale after 20 ms, lost after 100 ms).
    pub fn carrying(carries: Carries) -> Self {
        Self {
            carries: Some(carries),
            ..Self::default()
        }
    }

    /// Takes one datagram received at `now_ns`.
    pub fn accept(&mut self, bytes: &[u8], now_ns: u64) -> Received {
        let decoded = decode(bytes).and_then(|frame| match self.carries {
            Some(carries) if !carries.admits(&frame.payload) => Err(FrameError::Unexpected {
                kind: frame.payload.kind(),
                joints: frame.payload.joints(),
                expected: carries.words(),
            }),
            _ => Ok(frame),
        });
        let frame = match decoded {
            Ok(frame) => frame,
            Err(e) => {
                self.stats.invalid += 1;
                return Received::Invalid(e);
            }
        };
        let slot = usize::from(frame.payload.kind() - 1);
        let lost = match self.last_sequence[slot] {
            None => 0,
            Some(last) => {
                let ahead = frame.sequence.wrapping_sub(last);
                if ahead == 0 || ahead >= 1 << 31 {
                    self.stats.stale += 1;
                    return Received::Stale;
                }
                ahead - 1
            }
        };
        self.last_sequence[slot] = Some(frame.sequence);
        self.last_accepted_ns = Some(now_ns);
        self.stats.accepted += 1;
        self.stats.lost += u64::from(lost);
        Received::Frame { frame, lost }
    }

    /// The link's health at `now_ns`.
    pub fn health(&self, now_ns: u64) -> LinkHealth {
        match self.last_accepted_ns {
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

    /// Forgets the sequence numbers (a restarted peer), keeping the counters.
    pub fn reset(&mut self) {
        self.last_sequence = [None; 4];
        self.last_accepted_ns = None;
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
