//! Why a frame on the link was refused.

use core::fmt;

/// A frame the [`super::Decoder`] refused. The decoder has already resynchronised: the next
/// byte after the frame's `0x00` delimiter starts a new frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum DecodeError {
    /// The bytes between two delimiters are not a valid COBS encoding.
    Cobs,
    /// The CRC-32 over version, kind and payload does not match the frame's CRC field.
    Crc {
        /// The CRC computed over the received bytes.
        expected: u32,
        /// The CRC field the frame carries.
        found: u32,
    },
    /// The frame's layout version is not [`super::WIRE_VERSION`].
    Version(u8),
    /// The record kind is not one of the known kinds (1 boot, 2 pose, 3 fault).
    Kind(u8),
    /// The decoded frame is too short to hold version, kind and CRC, or its payload does not
    /// have the kind's fixed length. `kind` is 0 when the frame was too short to carry one.
    Length {
        /// The record kind (0 if none).
        kind: u8,
        /// Decoded bytes (version, kind, payload and CRC).
        len: usize,
    },
    /// A field holds a code that is not defined (an outcome, a fault code, a bool that is not 0/1).
    Field {
        /// The record kind.
        kind: u8,
        /// Byte offset of the field in the payload.
        offset: usize,
        /// The value found.
        value: u8,
    },
    /// More bytes arrived before a delimiter than the longest frame has ([`super::MAX_FRAME_LEN`]);
    /// reported at the delimiter that ended the over-long run.
    Overflow,
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            DecodeError::Cobs => f.write_str("invalid COBS encoding"),
            DecodeError::Crc { expected, found } => {
                write!(f, "CRC mismatch: computed {expected:#010x}, frame says {found:#010x}")
            }
            DecodeError::Version(v) => {
                write!(f, "unknown record layout version {v} (expected {})", super::WIRE_VERSION)
            }
            DecodeError::Kind(k) => write!(f, "unknown record kind {k}"),
            DecodeError::Length { kind, len } => write!(f, "record kind {kind}: wrong frame length {len} bytes"),
            DecodeError::Field { kind, offset, value } => {
                write!(f, "record kind {kind}: invalid code {value} in the field at payload offset {offset}")
            }
            DecodeError::Overflow => {
                write!(f, "no delimiter within {} bytes (frame too long)", super::MAX_FRAME_LEN)
            }
        }
    }
}

impl core::error::Error for DecodeError {}

/// The output buffer given to [`crate::wire::Record::encode_into`] is shorter than the frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct BufferTooSmall {
    /// Bytes the frame needs.
    pub needed: usize,
}

impl fmt::Display for BufferTooSmall {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "output buffer too small: the frame needs {} bytes", self.needed)
    }
}

impl core::error::Error for BufferTooSmall {}
