//! The framed binary records on the output link (HELPER A fills the framing and codec).
//!
//! One record = `version u8, kind u8, payload (little-endian), CRC-32 u32` COBS-encoded and
//! terminated by one `0x00` byte; layout in `docs/pose-record.md`.

pub mod record;

pub use record::{BootRecord, FaultRecord, Outcome, PoseRecord, Record, StageCycles};

/// PLACEHOLDER until the wire branch lands.
pub fn write_record<W: embedded_io::Write>(w: &mut W, r: &Record) -> Result<(), W::Error> {
    let _ = r;
    w.write_all(&[1, 0])
}
