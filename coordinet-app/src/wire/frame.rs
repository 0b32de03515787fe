//! Framing: `COBS(version, kind, payload, CRC-32 LE)` followed by one `0x00` delimiter.
//!
//! COBS removes every `0x00` from the frame, so the delimiter alone marks frame ends and a reader
//! that starts mid-stream (or after a corrupted byte) resynchronises at the next `0x00`. The
//! CRC-32 ([`crc::CRC_32_ISO_HDLC`], the zlib/Ethernet CRC) covers version, kind and payload.

use super::error::BufferTooSmall;
use super::payload::{self, MAX_PAYLOAD_LEN};
use super::record::Record;

/// The layout version every frame starts with.
pub const WIRE_VERSION: u8 = 1;

/// The CRC of a frame (CRC-32/ISO-HDLC: poly `0x04C11DB7` reflected, init and xorout `0xFFFFFFFF`).
pub const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// Version and kind bytes.
pub const HEADER_LEN: usize = 2;
/// The CRC field.
pub const CRC_LEN: usize = 4;
/// The longest frame before COBS encoding (version, kind, the longest payload, CRC).
pub const MAX_RAW_LEN: usize = HEADER_LEN + MAX_PAYLOAD_LEN + CRC_LEN;

/// The longest encoded frame on the link: COBS overhead and the `0x00` delimiter included.
pub const MAX_FRAME_LEN: usize = cobs::max_encoding_length(MAX_RAW_LEN) + 1;

/// Version, kind, payload and CRC of `r` in `raw`; returns the length.
fn raw_frame(r: &Record, raw: &mut [u8; MAX_RAW_LEN]) -> usize {
    raw[0] = WIRE_VERSION;
    raw[1] = payload::kind_of(r);
    let n = HEADER_LEN + payload::encode(r, &mut raw[HEADER_LEN..]);
    let crc = CRC.checksum(&raw[..n]);
    raw[n..n + CRC_LEN].copy_from_slice(&crc.to_le_bytes());
    n + CRC_LEN
}

impl Record {
    /// Encodes the record as one frame (delimiter included) into `out`; returns its length.
    /// Never fails: `out` holds the longest frame.
    pub fn encode(&self, out: &mut [u8; MAX_FRAME_LEN]) -> usize {
        // Cannot fail: MAX_FRAME_LEN is the worst case for every record.
        self.encode_into(out).unwrap_or(0)
    }

    /// Encodes the record as one frame (delimiter included) into the front of `out`.
    ///
    /// # Errors
    /// [`BufferTooSmall`] when `out` is shorter than this frame (nothing useful is in `out`).
    pub fn encode_into(&self, out: &mut [u8]) -> Result<usize, BufferTooSmall> {
        let mut raw = [0u8; MAX_RAW_LEN];
        let n = raw_frame(self, &mut raw);
        let needed = cobs::max_encoding_length(n) + 1;
        let encoded = cobs::try_encode(&raw[..n], out).map_err(|_| BufferTooSmall { needed })?;
        let end = out.get_mut(encoded).ok_or(BufferTooSmall { needed })?;
        *end = 0;
        Ok(encoded + 1)
    }
}

/// Writes `r` as one frame (delimiter included) with `write_all`.
///
/// # Errors
/// The writer's error; part of the frame may have been written (the reader's CRC and
/// resynchronisation deal with it).
pub fn write_record<W: embedded_io::Write>(w: &mut W, r: &Record) -> Result<(), W::Error> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = r.encode(&mut buf);
    w.write_all(buf.get(..n).unwrap_or(&buf))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::boot::FaultCode;
    use crate::wire::FaultRecord;

    #[test]
    fn sizes() {
        assert_eq!(MAX_RAW_LEN, 212);
        assert_eq!(MAX_FRAME_LEN, 214);
        // The documented CRC: CRC-32/ISO-HDLC's check value.
        assert_eq!(CRC.checksum(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn frame_has_no_inner_zero_and_ends_with_one() {
        let r = Record::Fault(FaultRecord { code: FaultCode::ModelCrc, detail: 0, frames: 0 });
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = r.encode(&mut buf);
        assert_eq!(n, cobs::max_encoding_length(2 + 9 + 4) + 1);
        assert!(buf[..n - 1].iter().all(|&b| b != 0));
        assert_eq!(buf[n - 1], 0);
        assert_eq!(r.encode_into(&mut [0u8; 5]), Err(BufferTooSmall { needed: n }));
        let mut exact = [0u8; 17];
        assert_eq!(r.encode_into(&mut exact), Ok(17));
        assert_eq!(exact[..], buf[..17]);
    }

    /// `write_record` through the in-memory `embedded_io::Write` of `&mut [u8]`, and the error
    /// when it is full.
    #[test]
    fn write_record_to_a_slice() {
        let r = Record::Fault(FaultRecord { code: FaultCode::Output, detail: 7, frames: 3 });
        let mut expected = [0u8; MAX_FRAME_LEN];
        let n = r.encode(&mut expected);
        let mut storage = [0xAAu8; 64];
        let mut w: &mut [u8] = &mut storage;
        write_record(&mut w, &r).unwrap();
        write_record(&mut w, &r).unwrap();
        assert_eq!(w.len(), 64 - 2 * n);
        assert_eq!(storage[..n], expected[..n]);
        assert_eq!(storage[n..2 * n], expected[..n]);
        let mut small = [0u8; 4];
        let mut w: &mut [u8] = &mut small;
        assert_eq!(write_record(&mut w, &r), Err(embedded_io::SliceWriteError::Full));
    }
}
