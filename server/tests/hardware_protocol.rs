//! The hardware protocol, version 2: every kind round-trips under the link's key; any
//! corruption, truncation, padding, another key or a version 1 frame is an error, never a
//! panic or a wrong frame; one end of a link pairs with its peer's epoch, counts loss,
//! duplicates and reordering, refuses replays of this run and of earlier runs (its own and
//! its peer's), takes a peer's restart as a clean re-pairing, feeds its watchdog only with
//! fresh frames of the kind and shape it carries, and tells healthy, stale and lost links
//! apart (issue 18, items 1 and 2).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use hmac::{Hmac, Mac};
use hydrotwin::hardware::protocol::{
    Carries, Frame, FrameError, LinkEnd, LinkHealth, LinkKey, MAC_BYTES, MAX_FRAME_BYTES, Payload,
    Received, decode, encode, encode_into,
};
use sha2::Sha256;

fn key() -> LinkKey {
    LinkKey::from_hex("000102030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1f").unwrap()
}

fn frames() -> Vec<Frame> {
    vec![
        Frame {
            epoch: 0x1122_3344_5566_7788,
            peer_epoch: 9,
            sequence: 7,
            timestamp_ns: 123_456_789,
            payload: Payload::Sensor {
                joints_rad: vec![0.1, 0.44, -1.75, -0.7],
                pressures_pa: vec![[2e6, 2.1e6], [14e6, 3e6], [8e6, 4e6], [9e6, 2e6]],
                status: 1,
            },
        },
        Frame {
            epoch: u64::MAX,
            peer_epoch: 0,
            sequence: u64::MAX,
            timestamp_ns: u64::MAX,
            payload: Payload::Command {
                setpoints_rad: vec![0.0, 0.5, -1.6, 1.1, -0.2],
                flags: 1,
            },
        },
        Frame {
            epoch: 1,
            peer_epoch: 1,
            sequence: 0,
            timestamp_ns: 0,
            payload: Payload::JoystickState {
                pose: [1e-3, -2e-3, 3e-3, 0.01, -0.02, 0.03],
                velocity: [0.0, 0.1, -0.1, 0.0, 0.0, 1.0],
                buttons: 1,
            },
        },
        Frame {
            epoch: 2,
            peer_epoch: 3,
            sequence: 42,
            timestamp_ns: 5,
            payload: Payload::JoystickCommand {
                axes: [[1000.0, 20.0, -1.5]; 6],
            },
        },
    ]
}

#[test]
fn every_kind_round_trips() {
    for frame in frames() {
        let bytes = encode(&frame, &key()).unwrap();
        assert!(bytes.len() <= MAX_FRAME_BYTES);
        assert_eq!(decode(&bytes, &key()).unwrap(), frame);
    }
}

/// The documented layout, checked against an HMAC computed here from the document's
/// offsets: a test vector for another implementation (docs/hardware-protocol.md).
#[test]
fn the_layout_and_the_mac_are_as_documented() {
    let frame = Frame {
        epoch: 0x0102_0304_0506_0708,
        peer_epoch: 0x1112_1314_1516_1718,
        sequence: 1,
        timestamp_ns: 2,
        payload: Payload::Command {
            setpoints_rad: vec![0.5],
            flags: 1,
        },
    };
    let bytes = encode(&frame, &key()).unwrap();
    let mut body = vec![0x48, 0x54, 2, 2];
    body.extend_from_slice(&0x0102_0304_0506_0708u64.to_le_bytes());
    body.extend_from_slice(&0x1112_1314_1516_1718u64.to_le_bytes());
    body.extend_from_slice(&1u64.to_le_bytes());
    body.extend_from_slice(&2u64.to_le_bytes());
    body.extend_from_slice(&10u16.to_le_bytes());
    body.push(1);
    body.extend_from_slice(&0.5f64.to_le_bytes());
    body.push(1);
    assert_eq!(bytes[..body.len()], body[..]);
    let mut mac = <Hmac<Sha256> as Mac>::new_from_slice(&(0u8..32).collect::<Vec<_>>()).unwrap();
    mac.update(&body);
    assert_eq!(bytes[body.len()..], mac.finalize().into_bytes()[..]);
    assert_eq!(bytes.len(), 38 + 10 + MAC_BYTES);
    let hex: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
    assert!(
        hex.starts_with("48540202080706050403020118171615141312110100000000000000"),
        "{hex}"
    );
}

#[test]
fn any_flipped_bit_truncation_padding_or_other_key_is_an_error() {
    let other = LinkKey::new([0x5a; 32]);
    for frame in frames() {
        let bytes = encode(&frame, &key()).unwrap();
        for i in 0..bytes.len() {
            for bit in 0..8 {
                let mut bad = bytes.clone();
                bad[i] ^= 1 << bit;
                assert!(
                    decode(&bad, &key()).is_err(),
                    "byte {i} bit {bit} of {frame:?}"
                );
            }
        }
        for len in 0..bytes.len() {
            assert!(decode(&bytes[..len], &key()).is_err(), "truncated to {len}");
        }
        let mut padded = bytes.clone();
        padded.push(0);
        assert_eq!(decode(&padded, &key()), Err(FrameError::Mac));
        assert_eq!(decode(&bytes, &other), Err(FrameError::Mac));
    }
    assert_eq!(decode(&[0u8; 2000], &key()), Err(FrameError::Size(2000)));
}

/// A version 1 frame (a CRC where the MAC is) is refused as another version, and counted.
#[test]
fn version_one_frames_are_refused_and_counted() {
    let mut v1 = vec![0x48, 0x54, 1, 2];
    v1.extend_from_slice(&1u32.to_le_bytes());
    v1.extend_from_slice(&0u64.to_le_bytes());
    v1.extend_from_slice(&34u16.to_le_bytes());
    v1.push(4);
    for _ in 0..4 {
        v1.extend_from_slice(&0.0f64.to_le_bytes());
    }
    v1.push(1);
    let crc = crc32fast::hash(&v1);
    v1.extend_from_slice(&crc.to_le_bytes());
    v1.resize(v1.len().max(38 + MAC_BYTES), 0);
    assert_eq!(decode(&v1, &key()), Err(FrameError::Version(1)));
    let mut machine = LinkEnd::new(key(), Carries::Command(4), 5);
    assert!(matches!(machine.accept(&v1, 0), Received::Invalid(_)));
    let stats = machine.stats();
    assert_eq!(
        (stats.other_version, stats.invalid, stats.accepted),
        (1, 1, 0)
    );
    assert_eq!(machine.health(0), LinkHealth::Waiting);
}

#[test]
fn non_finite_numbers_are_refused_both_ways() {
    let frame = Frame {
        epoch: 1,
        peer_epoch: 2,
        sequence: 1,
        timestamp_ns: 1,
        payload: Payload::Command {
            setpoints_rad: vec![0.0, f64::NAN],
            flags: 1,
        },
    };
    assert_eq!(encode(&frame, &key()), Err(FrameError::NotFinite));
    // A well-formed frame whose number is infinite, with a valid MAC, is refused on decoding.
    let good = encode(
        &Frame {
            payload: Payload::Command {
                setpoints_rad: vec![0.0, 1.0],
                flags: 1,
            },
            ..frame
        },
        &key(),
    )
    .unwrap();
    let mut bad = good[..good.len() - MAC_BYTES].to_vec();
    let at = 38 + 1 + 8;
    bad[at..at + 8].copy_from_slice(&f64::INFINITY.to_le_bytes());
    let mut mac = <Hmac<Sha256> as Mac>::new_from_slice(&(0u8..32).collect::<Vec<_>>()).unwrap();
    mac.update(&bad);
    bad.extend_from_slice(&mac.finalize().into_bytes());
    assert_eq!(decode(&bad, &key()), Err(FrameError::NotFinite));
}

fn sensor_payload(joints: usize) -> Payload {
    Payload::Sensor {
        joints_rad: vec![0.0; joints],
        pressures_pa: vec![[2e6, 2e6]; joints],
        status: 1,
    }
}

fn command_payload() -> Payload {
    Payload::Command {
        setpoints_rad: vec![0.0; 4],
        flags: 1,
    }
}

/// A frame as a sender with `epoch` that names `peer_epoch` would make it.
fn sealed(epoch: u64, peer_epoch: u64, sequence: u64, payload: Payload) -> Vec<u8> {
    encode(
        &Frame {
            epoch,
            peer_epoch,
            sequence,
            timestamp_ns: sequence,
            payload,
        },
        &key(),
    )
    .unwrap()
}

fn lost(r: Received) -> Option<u64> {
    match r {
        Received::Frame { lost, .. } => Some(lost),
        _ => None,
    }
}

/// The handshake: a server's first frames name no machine epoch and are hellos to the
/// machine; the machine names the server's epoch from then on, the server pairs with the
/// machine's and names it; both then take each other's frames as fresh.
#[test]
fn two_ends_pair_by_naming_each_others_epoch() {
    let (mut server, mut machine) = (
        LinkEnd::new(key(), Carries::Sensor(4), 0x5e),
        LinkEnd::new(key(), Carries::Command(4), 0x3a),
    );
    let mut out = Vec::new();
    server.seal_into(&command_payload(), 0, &mut out).unwrap();
    assert_eq!(machine.accept(&out, 0), Received::Hello { epoch: 0x5e });
    assert_eq!(machine.peer_epoch(), 0x5e);
    machine.seal_into(&sensor_payload(4), 1, &mut out).unwrap();
    assert_eq!(
        lost(server.accept(&out, 1)),
        Some(0),
        "the machine named us"
    );
    assert_eq!(server.peer_epoch(), 0x3a);
    for t in 2..10 {
        server.seal_into(&command_payload(), t, &mut out).unwrap();
        assert_eq!(lost(machine.accept(&out, t)), Some(0));
    }
    assert_eq!(machine.health(10), LinkHealth::Healthy);
    assert_eq!(machine.stats().accepted, 8);
}

#[test]
fn one_end_counts_loss_duplicates_and_reordering() {
    let mut end = LinkEnd::new(key(), Carries::Sensor(4), 7);
    let s = |sequence| sealed(9, 7, sequence, sensor_payload(4));
    assert_eq!(lost(end.accept(&s(1), 0)), Some(0));
    assert_eq!(lost(end.accept(&s(2), 1)), Some(0));
    assert_eq!(end.accept(&s(2), 2), Received::Stale); // duplicate
    assert_eq!(lost(end.accept(&s(5), 3)), Some(2)); // 3 and 4 lost
    assert_eq!(end.accept(&s(4), 4), Received::Stale); // late
    assert!(matches!(end.accept(&[1, 2, 3], 5), Received::Invalid(_)));
    // The sequence is 64 bits: no wrap in the life of a machine.
    assert_eq!(lost(end.accept(&s(1 << 40), 6)), Some((1 << 40) - 6));
    let stats = end.stats();
    assert_eq!(
        (stats.accepted, stats.lost, stats.stale, stats.invalid),
        (4, 2 + (1 << 40) - 6, 2, 1)
    );
}

/// Issue 18 item 1: a stranger without the key — a command frame from a random port with
/// sequence 10⁹ and enable set, or any frame at all — is refused and counted, and takes
/// nothing over: the genuine peer's next frame is still fresh, and the end still names it.
#[test]
fn a_stranger_without_the_key_takes_nothing_over() {
    let mut machine = LinkEnd::new(key(), Carries::Command(4), 0x3a);
    let genuine = |sequence| sealed(0x5e, 0x3a, sequence, command_payload());
    assert_eq!(lost(machine.accept(&genuine(1), 0)), Some(0));
    let stranger = LinkKey::new([0xee; 32]);
    for (epoch, peer_epoch, sequence) in [
        (0x5e, 0x3a, 1_000_000_000),
        (1, 0x3a, 1 << 31),
        (0x5e, 0, 2),
    ] {
        let forged = encode(
            &Frame {
                epoch,
                peer_epoch,
                sequence,
                timestamp_ns: 0,
                payload: command_payload(),
            },
            &stranger,
        )
        .unwrap();
        assert_eq!(
            machine.accept(&forged, 1),
            Received::Invalid(FrameError::Mac)
        );
    }
    // Its bytes with a genuine frame's MAC pasted on do not pass either.
    let mut spliced = genuine(1_000_000_000);
    let tail = genuine(2)[spliced.len() - MAC_BYTES..].to_vec();
    let at = spliced.len() - MAC_BYTES;
    spliced[at..].copy_from_slice(&tail);
    assert_eq!(
        machine.accept(&spliced, 1),
        Received::Invalid(FrameError::Mac)
    );
    assert_eq!(lost(machine.accept(&genuine(2), 2)), Some(0));
    assert_eq!(machine.peer_epoch(), 0x5e);
    assert_eq!(machine.stats().unauthenticated, 4);
}

/// Replays: a recording of this run is stale by sequence; a recording of an earlier run of
/// this end names its earlier epoch and is only a hello (it drives nothing, feeds no
/// watchdog, and while the link is healthy changes nothing).
#[test]
fn replays_of_this_run_and_of_earlier_runs_drive_nothing() {
    let mut machine = LinkEnd::new(key(), Carries::Command(4), 0x3a);
    let recorded: Vec<Vec<u8>> = (1..=5)
        .map(|q| sealed(0x5e, 0x3a, q, command_payload()))
        .collect();
    for (t, frame) in recorded.iter().enumerate() {
        assert!(lost(machine.accept(frame, t as u64)).is_some());
    }
    for frame in &recorded {
        assert_eq!(machine.accept(frame, 6), Received::Stale);
    }
    // The machine restarts (a new epoch); the old recording names its old epoch.
    let mut restarted = LinkEnd::new(key(), Carries::Command(4), 0x3b);
    for frame in &recorded {
        assert_eq!(restarted.accept(frame, 7), Received::Hello { epoch: 0x5e });
    }
    assert_eq!(restarted.health(7), LinkHealth::Waiting, "no watchdog fed");
    assert_eq!(restarted.stats().accepted, 0);
}

/// A peer's restart (a new epoch that names this end's) is a clean re-pairing: taken at once,
/// reported as a restart, its earlier epoch retired so that a replay of it stays refused —
/// where v1 left the session faulted for good.
#[test]
fn a_peer_restart_repairs_and_its_old_epoch_stays_retired() {
    let mut server = LinkEnd::new(key(), Carries::Sensor(4), 0x5e);
    let old_run: Vec<Vec<u8>> = (1..=3)
        .map(|q| sealed(0x3a, 0x5e, q, sensor_payload(4)))
        .collect();
    for (t, frame) in old_run.iter().enumerate() {
        assert!(lost(server.accept(frame, t as u64)).is_some());
    }
    // The machine restarts: its first frames name nobody (hellos), ignored while the old run
    // was healthy; once the link is lost the server names the new epoch.
    let hello = sealed(0x3b, 0, 1, sensor_payload(4));
    assert_eq!(server.accept(&hello, 5), Received::Hello { epoch: 0x3b });
    assert_eq!(
        server.peer_epoch(),
        0x3a,
        "a hello while healthy changes nothing"
    );
    assert_eq!(
        server.accept(&hello, 200_000_000),
        Received::Hello { epoch: 0x3b }
    );
    assert_eq!(server.peer_epoch(), 0x3b);
    // The new run answers naming the server: fresh, and a restart.
    let fresh = sealed(0x3b, 0x5e, 2, sensor_payload(4));
    assert!(matches!(
        server.accept(&fresh, 200_000_001),
        Received::Frame {
            restarted: true,
            lost: 0,
            ..
        }
    ));
    assert_eq!(server.health(200_000_001), LinkHealth::Healthy);
    let replayed = sealed(0x3a, 0x5e, 4, sensor_payload(4));
    assert_eq!(server.accept(&replayed, 200_000_002), Received::Stale);
    assert_eq!(server.accept(&old_run[0], 200_000_003), Received::Stale);
    assert_eq!(server.peer_epoch(), 0x3b);
    assert_eq!(server.stats().restarts, 1);
}

/// Issue 18 item 2: frames of another kind, or sensor frames with another joint count, are
/// invalid on a sensor link and do not keep it healthy.
#[test]
fn only_frames_of_the_links_kind_and_shape_feed_its_watchdog() {
    let mut server = LinkEnd::new(key(), Carries::Sensor(4), 0x5e);
    assert!(lost(server.accept(&sealed(0x3a, 0x5e, 1, sensor_payload(4)), 0)).is_some());
    let joystick = Payload::JoystickState {
        pose: [0.0; 6],
        velocity: [0.0; 6],
        buttons: 1,
    };
    for k in 0..150u64 {
        let t = 1_000_000 * (k + 1);
        let other = if k % 2 == 0 {
            sealed(0x3a, 0x5e, k + 2, joystick.clone())
        } else {
            sealed(0x3a, 0x5e, k + 2, sensor_payload(3))
        };
        assert!(matches!(
            server.accept(&other, t),
            Received::Invalid(FrameError::Unexpected { .. })
        ));
    }
    assert_eq!(server.health(100_000_000), LinkHealth::Lost);
    assert_eq!(server.stats().invalid, 150);
}

#[test]
fn health_goes_healthy_stale_lost_and_back() {
    let mut end = LinkEnd::new(key(), Carries::Sensor(4), 7);
    let s = |sequence| sealed(9, 7, sequence, sensor_payload(4));
    assert_eq!(end.health(0), LinkHealth::Waiting);
    end.accept(&s(1), 1_000_000);
    assert_eq!(end.health(1_000_000 + 19_999_999), LinkHealth::Healthy);
    assert_eq!(end.health(1_000_000 + 20_000_000), LinkHealth::Stale);
    assert_eq!(end.health(1_000_000 + 100_000_000), LinkHealth::Lost);
    // Invalid, stale datagrams and hellos do not keep the link alive.
    end.accept(&[0u8; 80], 150_000_000);
    end.accept(&s(1), 150_000_000);
    end.accept(&sealed(9, 0, 5, sensor_payload(4)), 150_000_000);
    assert_eq!(end.health(150_000_000), LinkHealth::Lost);
    end.accept(&s(2), 160_000_000);
    assert_eq!(end.health(160_000_000), LinkHealth::Healthy);
}

/// `encode_into` and `seal_into` write into a buffer they reuse without growing it.
#[test]
fn encoding_into_a_kept_buffer_gives_the_same_bytes_without_allocating() {
    let mut out = Vec::with_capacity(256);
    let pointer = out.as_ptr();
    for frame in &frames()[1..] {
        encode_into(frame, &key(), &mut out).unwrap();
        assert_eq!(out, encode(frame, &key()).unwrap());
        assert_eq!(decode(&out, &key()).unwrap(), *frame);
        assert_eq!(out.as_ptr(), pointer, "the buffer was reallocated");
    }
    let mut end = LinkEnd::new(key(), Carries::Sensor(4), 7);
    end.seal_into(&command_payload(), 3, &mut out).unwrap();
    assert_eq!(out.as_ptr(), pointer);
    let frame = decode(&out, &key()).unwrap();
    assert_eq!((frame.epoch, frame.peer_epoch, frame.sequence), (7, 0, 1));
    let bad = Frame {
        epoch: 1,
        peer_epoch: 0,
        sequence: 9,
        timestamp_ns: 0,
        payload: Payload::JoystickCommand {
            axes: [[f64::NAN, 0.0, 0.0]; 6],
        },
    };
    assert!(encode_into(&bad, &key(), &mut out).is_err());
    assert!(out.is_empty(), "no half frame is left behind");
}

/// Key files: 64 hex digits, created readable by the owner only, refused when others may
/// read them; a key's `Debug` shows none of it.
#[test]
fn key_files_are_private() {
    use std::os::unix::fs::PermissionsExt;
    let dir = std::env::temp_dir().join(format!("hydrotwin-link-key-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("machine.key");
    let _ = std::fs::remove_file(&path);
    let key = LinkKey::write_new(&path).unwrap();
    let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o600);
    assert_eq!(LinkKey::read(&path).unwrap(), key);
    assert!(LinkKey::write_new(&path).is_err(), "never overwritten");
    assert_eq!(format!("{key:?}"), "LinkKey(..)");
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
    let refused = LinkKey::read(&path).unwrap_err();
    assert!(refused.contains("readable by others"), "{refused}");
    assert!(LinkKey::from_hex("abc").is_err());
    assert!(LinkKey::from_hex(&"g".repeat(64)).is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}
