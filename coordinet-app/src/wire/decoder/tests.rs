//! The codec's properties: round trip of arbitrary records, refusal of every single-bit flip,
//! resynchronisation after garbage, truncated and over-long frames.

use super::*;
use crate::boot::FaultCode;
use crate::wire::payload::tests::boot_with_marker_values;
use crate::wire::{BootRecord, FaultRecord, Outcome, PoseRecord, StageCycles, write_record};
use proptest::prelude::*;

fn f32_any() -> impl Strategy<Value = f32> {
    any::<u32>().prop_map(f32::from_bits)
}

fn f64_any() -> impl Strategy<Value = f64> {
    any::<u64>().prop_map(f64::from_bits)
}

fn pose() -> impl Strategy<Value = PoseRecord> {
    (
        (any::<u32>(), any::<u64>(), proptest::sample::select(Outcome::ALL.to_vec()), any::<bool>()),
        (f32_any(), f32_any(), proptest::array::uniform3(f64_any()), proptest::array::uniform4(f32_any())),
        proptest::collection::vec(f32_any(), 21),
        (
            proptest::array::uniform3(f32_any()),
            proptest::array::uniform4(f32_any()),
            proptest::array::uniform4(f32_any()),
        ),
        proptest::array::uniform4(any::<u32>()),
    )
        .prop_map(|((frame, timestamp_us, outcome, adj), (d2, thr, position, orientation), cov, (t, q, s), c)| {
            PoseRecord {
                frame,
                timestamp_us,
                outcome,
                variances_adjusted: adj,
                d2,
                gate_threshold: thr,
                position,
                orientation,
                pose_covariance: core::array::from_fn(|i| cov[i]),
                net_t: t,
                net_q: q,
                net_log_var: s,
                cycles: StageCycles { preprocess: c[0], network: c[1], ekf: c[2], output: c[3] },
            }
        })
}

fn boot() -> impl Strategy<Value = BootRecord> {
    (
        (any::<[u8; 3]>(), any::<[u16; 2]>(), any::<[u32; 3]>(), any::<[u16; 3]>(), any::<bool>(), any::<u16>()),
        (any::<[u32; 2]>(), proptest::array::uniform4(f32_any()), any::<[u16; 3]>()),
    )
        .prop_map(|((firmware, blob_version, m, input_hwc, int8, ops), (arena, calibration, camera))| BootRecord {
            firmware,
            blob_version,
            model_bytes: m[0],
            model_crc: m[1],
            region_bytes: m[2],
            input_hwc,
            int8,
            ops,
            arena_needed: arena[0],
            arena_reserved: arena[1],
            calibration,
            camera,
        })
}

fn fault() -> impl Strategy<Value = FaultRecord> {
    (proptest::sample::select(FaultCode::ALL.to_vec()), any::<u32>(), any::<u32>())
        .prop_map(|(code, detail, frames)| FaultRecord { code, detail, frames })
}

fn record() -> impl Strategy<Value = Record> {
    prop_oneof![boot().prop_map(Record::Boot), pose().prop_map(Record::Pose), fault().prop_map(Record::Fault)]
}

/// Equality with floats compared by their bits (NaN payloads included).
fn same(a: &Record, b: &Record) -> bool {
    let mut x = [0u8; MAX_FRAME_LEN];
    let mut y = [0u8; MAX_FRAME_LEN];
    let (n, m) = (a.encode(&mut x), b.encode(&mut y));
    x[..n] == y[..m] && core::mem::discriminant(a) == core::mem::discriminant(b)
}

fn encoded(r: &Record) -> ([u8; MAX_FRAME_LEN], usize) {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = r.encode(&mut buf);
    (buf, n)
}

fn decode_all(bytes: &[u8]) -> ([Option<Result<Record, DecodeError>>; 8], usize) {
    let mut out = [None; 8];
    let mut n = 0;
    let mut d = Decoder::new();
    for item in d.feed(bytes) {
        if let Some(slot) = out.get_mut(n) {
            *slot = Some(item);
        }
        n += 1;
    }
    (out, n)
}

fn a_pose() -> PoseRecord {
    PoseRecord {
        frame: 7,
        timestamp_us: 1_403_772_868_967_902,
        outcome: Outcome::Accepted,
        variances_adjusted: false,
        d2: 3.5,
        gate_threshold: 22.458,
        position: [5_736_393.709887, 620_001.25, -0.5],
        orientation: [0.0, 0.0, 0.38268343, 0.9238795],
        pose_covariance: core::array::from_fn(|i| i as f32 * 0.01),
        net_t: [1.0, 2.0, 0.0],
        net_q: [0.0, 0.0, 0.0, 1.0],
        net_log_var: [-2.0, -2.5, -3.0, -9.0],
        cycles: StageCycles { preprocess: 1000, network: 5_000_000, ekf: 20_000, output: 3000 },
    }
}

proptest! {
    #[test]
    fn round_trip(r in record()) {
        let (buf, n) = encoded(&r);
        prop_assert!(n <= MAX_FRAME_LEN);
        let mut d = Decoder::new();
        let got: Option<Result<Record, DecodeError>> = d.feed(&buf[..n]).next();
        match got {
            Some(Ok(back)) => prop_assert!(same(&back, &r), "{back:?} != {r:?}"),
            other => prop_assert!(false, "{other:?}"),
        }
        prop_assert_eq!(d.pending(), 0);
    }

    /// Records back to back, with garbage (no zero) in front: the garbage is one refused frame,
    /// every record after it decodes.
    #[test]
    fn resync_after_garbage(garbage in proptest::collection::vec(1u8..=255, 1..300), a in record(), b in record()) {
        let mut stream = [0u8; 300 + 1 + 2 * MAX_FRAME_LEN];
        let mut len = garbage.len();
        stream[..len].copy_from_slice(&garbage);
        stream[len] = 0;
        len += 1;
        for r in [&a, &b] {
            let (buf, n) = encoded(r);
            stream[len..len + n].copy_from_slice(&buf[..n]);
            len += n;
        }
        let (out, count) = decode_all(&stream[..len]);
        prop_assert_eq!(count, 3);
        prop_assert!(matches!(out[0], Some(Err(_))));
        prop_assert!(matches!(&out[1], Some(Ok(x)) if same(x, &a)));
        prop_assert!(matches!(&out[2], Some(Ok(x)) if same(x, &b)));
    }
}

/// Every single-bit flip of an encoded frame (the delimiter included) is refused: the flipped
/// stream, followed by a delimiter and a clean frame, never yields a different record, and the
/// clean frame after it always decodes.
#[test]
fn every_single_bit_flip_is_refused() {
    let records = [
        Record::Pose(a_pose()),
        Record::Boot(boot_with_marker_values()),
        Record::Fault(FaultRecord { code: FaultCode::ArenaTooSmall, detail: 90_000, frames: 0 }),
    ];
    let clean = Record::Fault(FaultRecord { code: FaultCode::Output, detail: 1, frames: 2 });
    let (cbuf, cn) = encoded(&clean);
    for r in &records {
        let (buf, n) = encoded(r);
        for bit in 0..n * 8 {
            let mut stream = [0u8; 2 * MAX_FRAME_LEN + 1];
            stream[..n].copy_from_slice(&buf[..n]);
            stream[bit / 8] ^= 1 << (bit % 8);
            stream[n] = 0;
            stream[n + 1..n + 1 + cn].copy_from_slice(&cbuf[..cn]);
            let (out, count) = decode_all(&stream[..n + 1 + cn]);
            let results = &out[..count.min(8)];
            let (last, before) = results.split_last().unwrap();
            assert!(matches!(last, Some(Ok(x)) if same(x, &clean)), "bit {bit}: {last:?}");
            for item in before {
                if let Some(Ok(x)) = item {
                    assert!(same(x, r), "bit {bit} of {r:?} decoded to {x:?}");
                }
            }
            assert!(before.iter().all(|i| matches!(i, Some(Err(_)))), "bit {bit}: {before:?}");
        }
    }
}

#[test]
fn truncated_frame_is_refused_and_pending() {
    let r = Record::Pose(a_pose());
    let (buf, n) = encoded(&r);
    let mut d = Decoder::new();
    assert!(d.feed(&buf[..n - 10]).next().is_none());
    assert_eq!(d.pending(), n - 10);
    // The truncated frame ends at the next delimiter: refused.
    let got = d.push(0);
    assert!(matches!(got, Some(Err(DecodeError::Crc { .. } | DecodeError::Cobs))), "{got:?}");
    let mut d = Decoder::new();
    let mut truncated = [0u8; MAX_FRAME_LEN];
    truncated[..n - 10].copy_from_slice(&buf[..n - 10]);
    truncated[n - 10] = 0;
    let got = d.feed(&truncated[..n - 9]).next();
    assert!(matches!(got, Some(Err(DecodeError::Crc { .. } | DecodeError::Cobs))), "{got:?}");
    assert!(matches!(d.feed(&buf[..n]).next(), Some(Ok(x)) if same(&x, &r)));
}

#[test]
fn short_overlong_and_wrong_header_frames() {
    let mut d = Decoder::new();
    // Empty frames are skipped.
    assert!(d.feed(&[0, 0, 0]).next().is_none());
    // Three data bytes: too short for version, kind and CRC.
    assert_eq!(d.feed(&[4, 1, 2, 3, 0]).next(), Some(Err(DecodeError::Length { kind: 2, len: 3 })));
    // A run longer than the longest frame.
    let long = [0x55u8; MAX_FRAME_LEN + 5];
    assert!(d.feed(&long).next().is_none());
    assert_eq!(d.pending(), MAX_FRAME_LEN);
    assert_eq!(d.push(0), Some(Err(DecodeError::Overflow)));
    assert_eq!(d.pending(), 0);
    // Valid CRC, bad version / kind / length.
    for (raw, expected) in [
        (&[2u8, 2][..], DecodeError::Version(2)),
        (&[1, 9][..], DecodeError::Kind(9)),
        (&[1, 3, 0x40, 0, 0, 0, 0, 0, 0, 0][..], DecodeError::Length { kind: 3, len: 14 }),
    ] {
        let mut frame = [0u8; 32];
        frame[..raw.len()].copy_from_slice(raw);
        let crc = CRC.checksum(raw).to_le_bytes();
        frame[raw.len()..raw.len() + 4].copy_from_slice(&crc);
        let mut enc = [0u8; 40];
        let n = cobs::encode(&frame[..raw.len() + 4], &mut enc);
        let got = d.feed(&enc[..=n]).next();
        assert_eq!(got, Some(Err(expected)));
    }
}

#[test]
fn write_record_then_decode() {
    let mut storage = [0u8; 3 * MAX_FRAME_LEN];
    let mut w: &mut [u8] = &mut storage;
    let records =
        [Record::Pose(a_pose()), Record::Fault(FaultRecord { code: FaultCode::FrameSize, detail: 3, frames: 9 })];
    for r in &records {
        write_record(&mut w, r).unwrap();
    }
    let used = 3 * MAX_FRAME_LEN - w.len();
    let (out, count) = decode_all(&storage[..used]);
    assert_eq!(count, 2);
    assert_eq!(out[0], Some(Ok(records[0])));
    assert_eq!(out[1], Some(Ok(records[1])));
}
