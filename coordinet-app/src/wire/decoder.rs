//! The streaming decoder: bytes in, records out, resynchronising on every `0x00`.
//!
//! The decoder collects the bytes between two delimiters in a fixed buffer of
//! [`MAX_FRAME_LEN`] bytes (no heap). At each delimiter it COBS-decodes the collected bytes in
//! place and checks, in this order: the length (at least version, kind and CRC), the CRC, the
//! version, the kind, the kind's payload length, and the codes in the payload. Whatever the
//! outcome, the next byte starts a new frame, so garbage or a corrupted frame costs only the
//! frames it touches. Empty frames (two delimiters in a row, or a leading `0x00` some senders
//! use to flush the line) are skipped silently. A run longer than the longest frame is
//! discarded as it arrives and reported as [`DecodeError::Overflow`] at its delimiter.

use super::error::DecodeError;
use super::frame::{CRC, CRC_LEN, HEADER_LEN, MAX_FRAME_LEN, WIRE_VERSION};
use super::payload;
use super::record::Record;

/// A streaming frame decoder with a fixed internal buffer.
#[derive(Debug, Clone)]
pub struct Decoder {
    buf: [u8; MAX_FRAME_LEN],
    len: usize,
    overflow: bool,
}

impl Default for Decoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Decoder {
    /// A decoder waiting for the first frame.
    pub const fn new() -> Self {
        Decoder { buf: [0; MAX_FRAME_LEN], len: 0, overflow: false }
    }

    /// Bytes received since the last delimiter (an incomplete frame when the input ends).
    pub const fn pending(&self) -> usize {
        if self.overflow { MAX_FRAME_LEN } else { self.len }
    }

    /// Discards the bytes of the frame in progress.
    pub fn reset(&mut self) {
        self.len = 0;
        self.overflow = false;
    }

    /// Feeds one byte: `Some` when it was a delimiter that ended a non-empty frame.
    pub fn push(&mut self, byte: u8) -> Option<Result<Record, DecodeError>> {
        if byte != 0 {
            match self.buf.get_mut(self.len) {
                Some(slot) if !self.overflow => {
                    *slot = byte;
                    self.len += 1;
                }
                _ => self.overflow = true,
            }
            return None;
        }
        let (len, overflow) = (self.len, self.overflow);
        self.reset();
        if overflow {
            return Some(Err(DecodeError::Overflow));
        }
        (len > 0).then(|| decode_frame(&mut self.buf[..len]))
    }

    /// Feeds `bytes`, yielding every record or error on the way (lazily: stop iterating and
    /// the remaining bytes are not consumed).
    pub fn feed<'d, 'b>(&'d mut self, bytes: &'b [u8]) -> Feed<'d, 'b> {
        Feed { decoder: self, bytes: bytes.iter() }
    }
}

/// The iterator of [`Decoder::feed`].
#[derive(Debug)]
pub struct Feed<'d, 'b> {
    decoder: &'d mut Decoder,
    bytes: core::slice::Iter<'b, u8>,
}

impl Iterator for Feed<'_, '_> {
    type Item = Result<Record, DecodeError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.bytes.by_ref().find_map(|&b| self.decoder.push(b))
    }
}

/// Decodes one frame (the COBS bytes between two delimiters), in place.
pub fn decode_frame(encoded: &mut [u8]) -> Result<Record, DecodeError> {
    let n = cobs::decode_in_place(encoded).map_err(|_| DecodeError::Cobs)?;
    let raw = encoded.get(..n).ok_or(DecodeError::Cobs)?;
    decode_raw(raw)
}

/// Decodes version, kind, payload and CRC (COBS already removed).
fn decode_raw(raw: &[u8]) -> Result<Record, DecodeError> {
    let len = raw.len();
    let kind = raw.get(1).copied().unwrap_or(0);
    if len < HEADER_LEN + CRC_LEN {
        return Err(DecodeError::Length { kind, len });
    }
    let (body, crc) = raw.split_at(len - CRC_LEN);
    let found = u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]);
    let expected = CRC.checksum(body);
    if expected != found {
        return Err(DecodeError::Crc { expected, found });
    }
    if body[0] != WIRE_VERSION {
        return Err(DecodeError::Version(body[0]));
    }
    let payload_len = payload::payload_len(kind).ok_or(DecodeError::Kind(kind))?;
    let payload = &body[HEADER_LEN..];
    if payload.len() != payload_len {
        return Err(DecodeError::Length { kind, len });
    }
    payload::decode(kind, payload)
}

#[cfg(test)]
mod tests;
