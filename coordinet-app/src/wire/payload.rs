//! The fixed little-endian payload of each record kind (the tables in `docs/pose-record.md`).
//!
//! Every field is written in declaration order without padding: integers and IEEE-754 floats
//! little-endian (floats by their bits, so NaN payloads survive), `bool` as `0`/`1`, enums by
//! their stable codes. [`decode`] is only called with a payload of the kind's exact length
//! ([`payload_len`]); it then reads every field infallibly and fails only on an undefined code.

use super::error::DecodeError;
use super::record::{BootRecord, FaultRecord, Outcome, PoseRecord, Record, StageCycles};
use crate::boot::FaultCode;

/// Record kind code of [`Record::Boot`].
pub const KIND_BOOT: u8 = 1;
/// Record kind code of [`Record::Pose`].
pub const KIND_POSE: u8 = 2;
/// Record kind code of [`Record::Fault`].
pub const KIND_FAULT: u8 = 3;

/// Payload bytes of a boot record.
pub const BOOT_LEN: usize = 3 + 2 * 2 + 4 * 3 + 3 * 2 + 1 + 2 + 4 * 2 + 4 * 4 + 3 * 2;
/// Payload bytes of a pose record.
pub const POSE_LEN: usize = 4 + 8 + 1 + 1 + 4 + 4 + 3 * 8 + 4 * 4 + 21 * 4 + 3 * 4 + 4 * 4 + 4 * 4 + 4 * 4;
/// Payload bytes of a fault record.
pub const FAULT_LEN: usize = 1 + 4 + 4;
/// The longest payload.
pub const MAX_PAYLOAD_LEN: usize = max(max(BOOT_LEN, POSE_LEN), FAULT_LEN);

/// Payload offset of [`PoseRecord::outcome`].
pub const POSE_OUTCOME_OFFSET: usize = 12;

const fn max(a: usize, b: usize) -> usize {
    if a > b { a } else { b }
}

/// The payload length of record kind `kind`, `None` for an unknown kind.
pub const fn payload_len(kind: u8) -> Option<usize> {
    match kind {
        KIND_BOOT => Some(BOOT_LEN),
        KIND_POSE => Some(POSE_LEN),
        KIND_FAULT => Some(FAULT_LEN),
        _ => None,
    }
}

/// Writes fields one after the other into a buffer of at least the payload's length.
struct Put<'a> {
    buf: &'a mut [u8],
    pos: usize,
}

impl Put<'_> {
    fn bytes<const N: usize>(&mut self, b: [u8; N]) {
        if let Some(dst) = self.buf.get_mut(self.pos..self.pos + N) {
            dst.copy_from_slice(&b);
        }
        self.pos += N;
    }
    fn u8(&mut self, v: u8) {
        self.bytes([v]);
    }
    fn u16s<const N: usize>(&mut self, v: [u16; N]) {
        v.into_iter().for_each(|x| self.bytes(x.to_le_bytes()));
    }
    fn u32(&mut self, v: u32) {
        self.bytes(v.to_le_bytes());
    }
    fn f32s<const N: usize>(&mut self, v: [f32; N]) {
        v.into_iter().for_each(|x| self.bytes(x.to_bits().to_le_bytes()));
    }
}

/// Reads fields one after the other; past the end it yields zeros (never reached: the length is
/// checked before decoding).
struct Get<'a> {
    buf: &'a [u8],
    pos: usize,
    kind: u8,
}

impl Get<'_> {
    fn bytes<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0; N];
        if let Some(src) = self.buf.get(self.pos..self.pos + N) {
            out.copy_from_slice(src);
        }
        self.pos += N;
        out
    }
    fn u8(&mut self) -> u8 {
        self.bytes::<1>()[0]
    }
    fn u16s<const N: usize>(&mut self) -> [u16; N] {
        core::array::from_fn(|_| u16::from_le_bytes(self.bytes()))
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.bytes())
    }
    fn f32s<const N: usize>(&mut self) -> [f32; N] {
        core::array::from_fn(|_| f32::from_bits(u32::from_le_bytes(self.bytes())))
    }
    fn field_error(&self, value: u8) -> DecodeError {
        DecodeError::Field { kind: self.kind, offset: self.pos - 1, value }
    }
    fn bool(&mut self) -> Result<bool, DecodeError> {
        match self.u8() {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(self.field_error(v)),
        }
    }
}

/// The kind code of `r`.
pub const fn kind_of(r: &Record) -> u8 {
    match r {
        Record::Boot(_) => KIND_BOOT,
        Record::Pose(_) => KIND_POSE,
        Record::Fault(_) => KIND_FAULT,
    }
}

/// Writes the payload of `r` into `out` (at least [`MAX_PAYLOAD_LEN`] bytes); returns its length.
pub fn encode(r: &Record, out: &mut [u8]) -> usize {
    let mut p = Put { buf: out, pos: 0 };
    match r {
        Record::Boot(b) => put_boot(&mut p, b),
        Record::Pose(x) => put_pose(&mut p, x),
        Record::Fault(f) => put_fault(&mut p, f),
    }
    p.pos
}

fn put_boot(p: &mut Put<'_>, b: &BootRecord) {
    b.firmware.into_iter().for_each(|v| p.u8(v));
    p.u16s(b.blob_version);
    p.u32(b.model_bytes);
    p.u32(b.model_crc);
    p.u32(b.region_bytes);
    p.u16s(b.input_hwc);
    p.u8(u8::from(b.int8));
    p.u16s([b.ops]);
    p.u32(b.arena_needed);
    p.u32(b.arena_reserved);
    p.f32s(b.calibration);
    p.u16s(b.camera);
}

fn put_pose(p: &mut Put<'_>, r: &PoseRecord) {
    p.u32(r.frame);
    p.bytes(r.timestamp_us.to_le_bytes());
    p.u8(r.outcome.code());
    p.u8(u8::from(r.variances_adjusted));
    p.f32s([r.d2, r.gate_threshold]);
    r.position.into_iter().for_each(|v| p.bytes(v.to_bits().to_le_bytes()));
    p.f32s(r.orientation);
    p.f32s(r.pose_covariance);
    p.f32s(r.net_t);
    p.f32s(r.net_q);
    p.f32s(r.net_log_var);
    let c = r.cycles;
    [c.preprocess, c.network, c.ekf, c.output].into_iter().for_each(|v| p.u32(v));
}

fn put_fault(p: &mut Put<'_>, f: &FaultRecord) {
    p.u8(f.code.code());
    p.u32(f.detail);
    p.u32(f.frames);
}

/// Decodes the payload of kind `kind`; `payload` has the kind's exact length.
pub fn decode(kind: u8, payload: &[u8]) -> Result<Record, DecodeError> {
    let mut g = Get { buf: payload, pos: 0, kind };
    match kind {
        KIND_BOOT => get_boot(&mut g).map(Record::Boot),
        KIND_POSE => get_pose(&mut g).map(Record::Pose),
        KIND_FAULT => get_fault(&mut g).map(Record::Fault),
        other => Err(DecodeError::Kind(other)),
    }
}

fn get_boot(g: &mut Get<'_>) -> Result<BootRecord, DecodeError> {
    Ok(BootRecord {
        firmware: g.bytes(),
        blob_version: g.u16s(),
        model_bytes: g.u32(),
        model_crc: g.u32(),
        region_bytes: g.u32(),
        input_hwc: g.u16s(),
        int8: g.bool()?,
        ops: g.u16s::<1>()[0],
        arena_needed: g.u32(),
        arena_reserved: g.u32(),
        calibration: g.f32s(),
        camera: g.u16s(),
    })
}

fn get_pose(g: &mut Get<'_>) -> Result<PoseRecord, DecodeError> {
    let frame = g.u32();
    let timestamp_us = u64::from_le_bytes(g.bytes());
    let code = g.u8();
    let outcome = Outcome::from_code(code).ok_or_else(|| g.field_error(code))?;
    Ok(PoseRecord {
        frame,
        timestamp_us,
        outcome,
        variances_adjusted: g.bool()?,
        d2: g.f32s::<1>()[0],
        gate_threshold: g.f32s::<1>()[0],
        position: core::array::from_fn(|_| f64::from_bits(u64::from_le_bytes(g.bytes()))),
        orientation: g.f32s(),
        pose_covariance: g.f32s(),
        net_t: g.f32s(),
        net_q: g.f32s(),
        net_log_var: g.f32s(),
        cycles: StageCycles { preprocess: g.u32(), network: g.u32(), ekf: g.u32(), output: g.u32() },
    })
}

fn get_fault(g: &mut Get<'_>) -> Result<FaultRecord, DecodeError> {
    let c = g.u8();
    let code = FaultCode::from_code(c).ok_or_else(|| g.field_error(c))?;
    Ok(FaultRecord { code, detail: g.u32(), frames: g.u32() })
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    #[test]
    fn lengths_match_the_documented_tables() {
        assert_eq!((BOOT_LEN, POSE_LEN, FAULT_LEN), (58, 206, 9));
        assert_eq!(MAX_PAYLOAD_LEN, POSE_LEN);
    }

    /// The offsets of `docs/pose-record.md`, spot-checked on a record with marker values.
    #[test]
    fn documented_offsets() {
        let mut r = PoseRecord {
            frame: 0x0403_0201,
            timestamp_us: 0x0C0B_0A09_0807_0605,
            outcome: Outcome::Uninformative,
            variances_adjusted: true,
            d2: f32::from_bits(0x1111_1111),
            gate_threshold: f32::from_bits(0x2222_2222),
            position: [f64::from_bits(0x3333_3333_3333_3333), 0.0, 0.0],
            orientation: [f32::from_bits(0x4444_4444), 0.0, 0.0, 0.0],
            pose_covariance: [0.0; 21],
            net_t: [f32::from_bits(0x5555_5555), 0.0, 0.0],
            net_q: [f32::from_bits(0x6666_6666), 0.0, 0.0, 0.0],
            net_log_var: [f32::from_bits(0x7777_7777), 0.0, 0.0, 0.0],
            cycles: StageCycles { preprocess: 0x8888_8888, network: 0, ekf: 0, output: 0x9999_9999 },
        };
        r.pose_covariance[20] = f32::from_bits(0xAAAA_AAAA);
        let mut p = [0u8; MAX_PAYLOAD_LEN];
        assert_eq!(encode(&Record::Pose(r), &mut p), POSE_LEN);
        assert_eq!((p[0], p[4], p[12], p[13], p[14], p[18]), (1, 5, 4, 1, 0x11, 0x22));
        assert_eq!((p[22], p[46], p[62 + 20 * 4], p[146], p[158], p[174]), (0x33, 0x44, 0xAA, 0x55, 0x66, 0x77));
        assert_eq!((p[190], p[202], p[205]), (0x88, 0x99, 0x99));
        assert_eq!(encode(&Record::Boot(boot_with_marker_values()), &mut p), BOOT_LEN);
        let at = [0, 3, 7, 11, 15, 19, 25, 26, 28, 32, 36, 52, 56];
        assert_eq!(at.map(|o| p[o]), [1, 4, 8, 0x0C, 0x10, 0x14, 1, 0x1A, 0x1C, 0x20, 0x24, 0x34, 0x3A]);
    }

    /// A boot record whose fields hold marker values (mostly their own byte offsets), so that
    /// each byte of its payload tells which field it came from; the codec tests use it too.
    pub(in crate::wire) fn boot_with_marker_values() -> BootRecord {
        BootRecord {
            firmware: [1, 2, 3],
            blob_version: [0x0504, 0x0706],
            model_bytes: 0x0B0A_0908,
            model_crc: 0x0F0E_0D0C,
            region_bytes: 0x1312_1110,
            input_hwc: [0x1514, 0x1716, 0x1918],
            int8: true,
            ops: 0x1B1A,
            arena_needed: 0x1F1E_1D1C,
            arena_reserved: 0x2322_2120,
            calibration: [f32::from_bits(0x2726_2524), 0.0, 0.0, 0.0],
            camera: [0x3534, 0, 0x3B3A],
        }
    }

    #[test]
    fn invalid_codes_name_their_offset() {
        let mut p = [0u8; POSE_LEN];
        p[POSE_OUTCOME_OFFSET] = 0;
        assert_eq!(decode(KIND_POSE, &p), Err(DecodeError::Field { kind: KIND_POSE, offset: 12, value: 0 }));
        p[POSE_OUTCOME_OFFSET] = 2;
        p[13] = 2;
        assert_eq!(decode(KIND_POSE, &p), Err(DecodeError::Field { kind: KIND_POSE, offset: 13, value: 2 }));
        let f = [0x99u8, 0, 0, 0, 0, 0, 0, 0, 0];
        assert_eq!(decode(KIND_FAULT, &f), Err(DecodeError::Field { kind: KIND_FAULT, offset: 0, value: 0x99 }));
        let mut b = [0u8; BOOT_LEN];
        b[25] = 7;
        assert_eq!(decode(KIND_BOOT, &b), Err(DecodeError::Field { kind: KIND_BOOT, offset: 25, value: 7 }));
    }
}
