//! The hardware protocol: every kind round-trips; any corruption, truncation or padding is an
//! error, never a panic or a wrong frame; the receiver counts loss, duplicates and reordering
//! (across the u32 wrap) and tells healthy, stale and lost links apart.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use hydrotwin::hardware::protocol::{
    Frame, FrameError, LinkHealth, MAX_FRAME_BYTES, Payload, Received, Receiver, decode, encode,
};

fn frames() -> Vec<Frame> {
    vec![
        Frame {
            sequence: 7,
            timestamp_ns: 123_456_789,
            payload: Payload::Sensor {
                joints_rad: vec![0.1, 0.44, -1.75, -0.7],
                pressures_pa: vec![[2e6, 2.1e6], [14e6, 3e6], [8e6, 4e6], [9e6, 2e6]],
                status: 1,
            },
        },
        Frame {
            sequence: u32::MAX,
            timestamp_ns: u64::MAX,
            payload: Payload::Command {
                setpoints_rad: vec![0.0, 0.5, -1.6, 1.1, -0.2],
                flags: 1,
            },
        },
        Frame {
            sequence: 0,
            timestamp_ns: 0,
            payload: Payload::JoystickState {
                pose: [1e-3, -2e-3, 3e-3, 0.01, -0.02, 0.03],
                velocity: [0.0, 0.1, -0.1, 0.0, 0.0, 1.0],
                buttons: 1,
            },
        },
        Frame {
            sequence: 42,
            timestamp_ns: 1,
            payload: Payload::JoystickCommand {
                axes: [[600.0, 60.0, -1.5]; 6],
            },
        },
    ]
}

#[test]
fn every_kind_round_trips() {
    for frame in frames() {
        let bytes = encode(&frame).unwrap();
        assert!(bytes.len() <= MAX_FRAME_BYTES);
        assert_eq!(decode(&bytes).unwrap(), frame);
    }
}

#[test]
fn any_flipped_bit_truncation_or_padding_is_an_error() {
    for frame in frames() {
        let bytes = encode(&frame).unwrap();
        for i in 0..bytes.len() {
            for bit in 0..8 {
                let mut bad = bytes.clone();
                bad[i] ^= 1 << bit;
                assert!(decode(&bad).is_err(), "byte {i} bit {bit} of {frame:?}");
            }
        }
        for len in 0..bytes.len() {
            assert!(decode(&bytes[..len]).is_err(), "truncated to {len}");
        }
        let mut padded = bytes.clone();
        padded.push(0);
        assert!(matches!(decode(&padded), Err(FrameError::Length { .. })));
    }
    assert_eq!(decode(&[0u8; 2000]), Err(FrameError::Size(2000)));
}

#[test]
fn non_finite_numbers_are_refused_both_ways() {
    let frame = Frame {
        sequence: 1,
        timestamp_ns: 1,
        payload: Payload::Command {
            setpoints_rad: vec![0.0, f64::NAN],
            flags: 1,
        },
    };
    assert_eq!(encode(&frame), Err(FrameError::NotFinite));
    // A well-formed frame whose number is NaN, with a valid CRC, is refused on decoding.
    let good = encode(&Frame {
        payload: Payload::Command {
            setpoints_rad: vec![0.0, 1.0],
            flags: 1,
        },
        ..frame
    })
    .unwrap();
    let mut bad = good[..good.len() - 4].to_vec();
    let at = 18 + 1 + 8;
    bad[at..at + 8].copy_from_slice(&f64::INFINITY.to_le_bytes());
    let crc = crc32fast::hash(&bad);
    bad.extend_from_slice(&crc.to_le_bytes());
    assert_eq!(decode(&bad), Err(FrameError::NotFinite));
}

fn sensor(sequence: u32) -> Vec<u8> {
    encode(&Frame {
        sequence,
        timestamp_ns: u64::from(sequence),
        payload: Payload::Sensor {
            joints_rad: vec![0.0; 4],
            pressures_pa: vec![[2e6, 2e6]; 4],
            status: 1,
        },
    })
    .unwrap()
}

#[test]
fn the_receiver_counts_loss_duplicates_and_reordering_across_the_wrap() {
    let mut rx = Receiver::default();
    let start = u32::MAX - 2;
    let accepted = |r: Received| match r {
        Received::Frame { lost, .. } => Some(lost),
        _ => None,
    };
    assert_eq!(accepted(rx.accept(&sensor(start), 0)), Some(0));
    assert_eq!(accepted(rx.accept(&sensor(start + 1), 1)), Some(0));
    assert_eq!(rx.accept(&sensor(start + 1), 2), Received::Stale); // duplicate
    assert_eq!(accepted(rx.accept(&sensor(1), 3)), Some(2)); // wraps: MAX and 0 lost
    assert_eq!(rx.accept(&sensor(0), 4), Received::Stale); // late
    assert!(matches!(rx.accept(&[1, 2, 3], 5), Received::Invalid(_)));
    // Another kind keeps its own sequence.
    let command = encode(&Frame {
        sequence: 0,
        timestamp_ns: 0,
        payload: Payload::Command {
            setpoints_rad: vec![0.0; 4],
            flags: 1,
        },
    })
    .unwrap();
    assert_eq!(accepted(rx.accept(&command, 6)), Some(0));
    let stats = rx.stats();
    assert_eq!(
        (stats.accepted, stats.lost, stats.stale, stats.invalid),
        (4, 2, 2, 1)
    );
    rx.reset();
    assert_eq!(
        accepted(rx.accept(&sensor(5), 7)),
        Some(0),
        "a restarted peer"
    );
}

#[test]
fn health_goes_healthy_stale_lost_and_back() {
    let mut rx = Receiver::default();
    assert_eq!(rx.health(0), LinkHealth::Waiting);
    rx.accept(&sensor(1), 1_000_000);
    assert_eq!(rx.health(1_000_000 + 19_999_999), LinkHealth::Healthy);
    assert_eq!(rx.health(1_000_000 + 20_000_000), LinkHealth::Stale);
    assert_eq!(rx.health(1_000_000 + 100_000_000), LinkHealth::Lost);
    // Invalid and stale datagrams do not keep the link alive.
    rx.accept(&[0u8; 30], 150_000_000);
    rx.accept(&sensor(1), 150_000_000);
    assert_eq!(rx.health(150_000_000), LinkHealth::Lost);
    rx.accept(&sensor(2), 160_000_000);
    assert_eq!(rx.health(160_000_000), LinkHealth::Healthy);
}

/// `encode_into` writes what `encode` returns, into a buffer it reuses without growing it.
#[test]
fn encoding_into_a_kept_buffer_gives_the_same_bytes_without_allocating() {
    let mut out = Vec::with_capacity(256);
    let frames = [
        Frame {
            sequence: 7,
            timestamp_ns: 123_456_789,
            payload: Payload::Command {
                setpoints_rad: vec![0.1, -0.2, 0.3, 1.4],
                flags: 1,
            },
        },
        Frame {
            sequence: 8,
            timestamp_ns: 223_456_789,
            payload: Payload::JoystickCommand {
                axes: [[1000.0, 20.0, -1.5]; 6],
            },
        },
    ];
    let pointer = out.as_ptr();
    for frame in &frames {
        hydrotwin::hardware::protocol::encode_into(frame, &mut out).unwrap();
        assert_eq!(out, encode(frame).unwrap());
        assert_eq!(decode(&out).unwrap(), *frame);
        assert_eq!(out.as_ptr(), pointer, "the buffer was reallocated");
    }
    let bad = Frame {
        sequence: 9,
        timestamp_ns: 0,
        payload: Payload::JoystickCommand {
            axes: [[f64::NAN, 0.0, 0.0]; 6],
        },
    };
    assert!(hydrotwin::hardware::protocol::encode_into(&bad, &mut out).is_err());
    assert!(out.is_empty(), "no half frame is left behind");
}
