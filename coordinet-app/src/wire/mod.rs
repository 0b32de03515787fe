//! The framed binary records on the output link.
//!
//! One record = `version u8, kind u8, payload (little-endian), CRC-32 u32` COBS-encoded and
//! terminated by one `0x00` byte; layout in `docs/pose-record.md`.
//!
//! - [`record`]: the records as Rust values and their stable codes;
//! - [`payload`]: each kind's fixed payload layout;
//! - [`frame`]: version, CRC and COBS framing ([`Record::encode`], [`write_record`]);
//! - [`decoder`]: the streaming [`Decoder`] that resynchronises on every delimiter;
//! - [`error`], [`DecodeError`] and [`BufferTooSmall`].
//!
//! Nothing allocates: a frame is encoded in a [`MAX_FRAME_LEN`] stack buffer and the decoder
//! owns one such buffer.

pub mod decoder;
pub mod error;
pub mod frame;
pub mod payload;
pub mod record;

pub use decoder::Decoder;
pub use error::{BufferTooSmall, DecodeError};
pub use frame::{MAX_FRAME_LEN, WIRE_VERSION, write_record};
pub use record::{BootRecord, FaultRecord, Outcome, PoseRecord, Record, StageCycles};
