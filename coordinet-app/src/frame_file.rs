//! Frame-sequence files: the camera frames a QEMU run reads (by semihosting file reads) in place
//! of a camera. Layout (`docs/pose-record.md`), all little-endian:
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 4 | magic `CNFR` |
//! | 4 | 1 | version (= [`FRAME_FILE_VERSION`]) |
//! | 5 | 1 | pixel format code ([`PixelFormat::code`]) |
//! | 6 | 2 | reserved, 0 |
//! | 8 | 2 | width (pixels) |
//! | 10 | 2 | height (pixels) |
//! | 12 | 4 | frame count (≥ 1) |
//! | 16 | … | per frame: `timestamp_us u64`, then exactly [`CameraConfig::frame_bytes`] bytes |
//!
//! [`FrameFileHeader::parse`] validates the header once; afterwards the record size and every
//! frame's offset are infallible arithmetic. The writer (`write_frame_file`, `std` feature)
//! checks every frame's size and that the timestamps strictly increase.

use crate::camera::{CameraConfig, PixelFormat};
use core::fmt;

/// The file's first four bytes.
pub const FRAME_FILE_MAGIC: [u8; 4] = *b"CNFR";
/// The layout version this crate reads and writes.
pub const FRAME_FILE_VERSION: u8 = 1;
/// Bytes of the header.
pub const HEADER_LEN: usize = 16;
/// Bytes of the timestamp in front of every frame.
pub const TIMESTAMP_LEN: usize = 8;

/// Why a frame file (or a frame for one) was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum FrameFileError {
    /// The file does not start with `CNFR`.
    Magic([u8; 4]),
    /// Unknown layout version.
    Version(u8),
    /// Unknown pixel format code.
    Format(u8),
    /// The reserved field is not 0.
    Reserved(u16),
    /// The size is not valid for the format (zero, or an odd YUYV width).
    Size {
        /// The format code.
        format: u8,
        /// Width in pixels.
        width: u16,
        /// Height in pixels.
        height: u16,
    },
    /// The frame count is 0.
    Empty,
    /// More frames than the header's `u32` count holds.
    TooManyFrames,
    /// A frame does not have the camera's frame size.
    FrameLength {
        /// The frame's index.
        frame: u32,
        /// Bytes expected ([`CameraConfig::frame_bytes`]).
        expected: usize,
        /// Bytes given.
        found: usize,
    },
    /// A frame's timestamp is not after the previous frame's.
    TimeNotIncreasing {
        /// The frame's index.
        frame: u32,
        /// Its timestamp (µs).
        timestamp_us: u64,
    },
    /// The frame iterator yielded another number of frames than it announced.
    CountMismatch {
        /// Frames announced.
        announced: usize,
        /// Frames yielded.
        found: usize,
    },
}

impl fmt::Display for FrameFileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            FrameFileError::Magic(m) => write!(f, "header field `magic`: {m:02x?} is not `CNFR`"),
            FrameFileError::Version(v) => {
                write!(f, "header field `version`: {v} (this build reads version {FRAME_FILE_VERSION})")
            }
            FrameFileError::Format(c) => write!(f, "header field `format`: unknown pixel format code {c}"),
            FrameFileError::Reserved(r) => write!(f, "header field `reserved`: {r}, must be 0"),
            FrameFileError::Size { format, width, height } => {
                write!(f, "header fields `width`/`height`: {width}x{height} is not a valid size for format {format}")
            }
            FrameFileError::Empty => f.write_str("header field `count`: 0 frames (at least one is needed)"),
            FrameFileError::TooManyFrames => write!(f, "more than {} frames", u32::MAX),
            FrameFileError::FrameLength { frame, expected, found } => {
                write!(f, "frame {frame}: {found} bytes, the camera's frames are {expected} bytes")
            }
            FrameFileError::TimeNotIncreasing { frame, timestamp_us } => {
                write!(f, "frame {frame}: timestamp {timestamp_us} us is not after the previous frame's")
            }
            FrameFileError::CountMismatch { announced, found } => {
                write!(f, "{found} frames given, {announced} announced")
            }
        }
    }
}

impl core::error::Error for FrameFileError {}

/// A validated frame-file header. Every accessor is infallible.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct FrameFileHeader {
    camera: CameraConfig,
    frame_bytes: usize,
    count: u32,
}

impl FrameFileHeader {
    /// A header for `count` frames of `camera`.
    ///
    /// # Errors
    /// [`FrameFileError::Size`] for an invalid camera, [`FrameFileError::Empty`] for no frames.
    pub const fn new(camera: CameraConfig, count: u32) -> Result<Self, FrameFileError> {
        let Some(frame_bytes) = camera.frame_bytes() else {
            return Err(FrameFileError::Size {
                format: camera.format.code(),
                width: camera.width,
                height: camera.height,
            });
        };
        if count == 0 {
            return Err(FrameFileError::Empty);
        }
        Ok(FrameFileHeader { camera, frame_bytes, count })
    }

    /// Validates the first [`HEADER_LEN`] bytes of a frame file: magic, version, format,
    /// reserved = 0, a valid size for the format, at least one frame.
    ///
    /// # Errors
    /// The first field that is wrong, in file order.
    pub fn parse(bytes: &[u8; HEADER_LEN]) -> Result<Self, FrameFileError> {
        let u16_at = |o: usize| u16::from_le_bytes([bytes[o], bytes[o + 1]]);
        let magic = [bytes[0], bytes[1], bytes[2], bytes[3]];
        if magic != FRAME_FILE_MAGIC {
            return Err(FrameFileError::Magic(magic));
        }
        if bytes[4] != FRAME_FILE_VERSION {
            return Err(FrameFileError::Version(bytes[4]));
        }
        let format = PixelFormat::from_code(bytes[5]).ok_or(FrameFileError::Format(bytes[5]))?;
        let reserved = u16_at(6);
        if reserved != 0 {
            return Err(FrameFileError::Reserved(reserved));
        }
        let camera = CameraConfig { format, width: u16_at(8), height: u16_at(10) };
        let count = u32::from_le_bytes([bytes[12], bytes[13], bytes[14], bytes[15]]);
        Self::new(camera, count)
    }

    /// The header's bytes.
    pub fn to_bytes(&self) -> [u8; HEADER_LEN] {
        let mut b = [0u8; HEADER_LEN];
        b[..4].copy_from_slice(&FRAME_FILE_MAGIC);
        b[4] = FRAME_FILE_VERSION;
        b[5] = self.camera.format.code();
        b[8..10].copy_from_slice(&self.camera.width.to_le_bytes());
        b[10..12].copy_from_slice(&self.camera.height.to_le_bytes());
        b[12..16].copy_from_slice(&self.count.to_le_bytes());
        b
    }

    /// The camera the frames come from.
    pub const fn camera(&self) -> CameraConfig {
        self.camera
    }

    /// Frames in the file.
    pub const fn count(&self) -> u32 {
        self.count
    }

    /// Bytes of one frame's pixels.
    pub const fn frame_bytes(&self) -> usize {
        self.frame_bytes
    }

    /// Bytes of one frame's record: timestamp and pixels.
    pub const fn record_bytes(&self) -> usize {
        TIMESTAMP_LEN + self.frame_bytes
    }

    /// File offset of frame `k`'s record (its timestamp), `None` past the last frame.
    pub const fn record_offset(&self, k: u32) -> Option<u64> {
        if k >= self.count {
            return None;
        }
        Some(HEADER_LEN as u64 + k as u64 * self.record_bytes() as u64)
    }

    /// The length of a complete file.
    pub const fn file_bytes(&self) -> u64 {
        HEADER_LEN as u64 + self.count as u64 * self.record_bytes() as u64
    }
}

/// A frame record's timestamp (µs) from its first [`TIMESTAMP_LEN`] bytes.
pub const fn parse_timestamp(bytes: &[u8; TIMESTAMP_LEN]) -> u64 {
    u64::from_le_bytes(*bytes)
}

/// Why [`write_frame_file`] failed.
#[cfg(feature = "std")]
#[derive(Debug)]
#[non_exhaustive]
pub enum WriteFrameFileError {
    /// The camera or a frame is not valid for the file (nothing more was written after it).
    Invalid(FrameFileError),
    /// The writer failed.
    Io(std::io::Error),
}

#[cfg(feature = "std")]
impl fmt::Display for WriteFrameFileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            WriteFrameFileError::Invalid(e) => e.fmt(f),
            WriteFrameFileError::Io(e) => e.fmt(f),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for WriteFrameFileError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            WriteFrameFileError::Invalid(e) => Some(e),
            WriteFrameFileError::Io(e) => Some(e),
        }
    }
}

/// Writes a frame file: the header for `frames.len()` frames of `camera`, then every frame's
/// timestamp and pixels. Checks the camera, the count (1 ..= `u32::MAX`), every frame's length
/// and that the timestamps strictly increase; on an error the output is incomplete (callers
/// write to a temporary file and publish it only on success).
///
/// # Errors
/// [`WriteFrameFileError::Invalid`] for a bad camera or frame, [`WriteFrameFileError::Io`] when
/// writing fails.
#[cfg(feature = "std")]
pub fn write_frame_file<'a>(
    mut w: impl std::io::Write,
    camera: CameraConfig,
    frames: impl ExactSizeIterator<Item = (u64, &'a [u8])>,
) -> Result<(), WriteFrameFileError> {
    let invalid = WriteFrameFileError::Invalid;
    let announced = frames.len();
    let count = u32::try_from(announced).map_err(|_| invalid(FrameFileError::TooManyFrames))?;
    let header = FrameFileHeader::new(camera, count).map_err(invalid)?;
    w.write_all(&header.to_bytes()).map_err(WriteFrameFileError::Io)?;
    let mut previous: Option<u64> = None;
    let mut found = 0usize;
    for (k, (timestamp_us, pixels)) in frames.enumerate() {
        let frame = u32::try_from(k).map_err(|_| invalid(FrameFileError::TooManyFrames))?;
        if pixels.len() != header.frame_bytes() {
            let (expected, found) = (header.frame_bytes(), pixels.len());
            return Err(invalid(FrameFileError::FrameLength { frame, expected, found }));
        }
        if previous.is_some_and(|p| timestamp_us <= p) {
            return Err(invalid(FrameFileError::TimeNotIncreasing { frame, timestamp_us }));
        }
        previous = Some(timestamp_us);
        w.write_all(&timestamp_us.to_le_bytes()).map_err(WriteFrameFileError::Io)?;
        w.write_all(pixels).map_err(WriteFrameFileError::Io)?;
        found += 1;
    }
    if found != announced {
        return Err(invalid(FrameFileError::CountMismatch { announced, found }));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn good() -> [u8; HEADER_LEN] {
        let camera = CameraConfig { format: PixelFormat::Yuyv422, width: 160, height: 96 };
        FrameFileHeader::new(camera, 3).unwrap().to_bytes()
    }

    #[test]
    fn header_round_trips_and_sizes() {
        let b = good();
        assert_eq!(&b[..8], b"CNFR\x01\x03\x00\x00");
        let h = FrameFileHeader::parse(&b).unwrap();
        assert_eq!(h.camera(), CameraConfig { format: PixelFormat::Yuyv422, width: 160, height: 96 });
        assert_eq!((h.count(), h.frame_bytes(), h.record_bytes()), (3, 160 * 96 * 2, 8 + 160 * 96 * 2));
        assert_eq!(h.record_offset(0), Some(16));
        assert_eq!(h.record_offset(2), Some(16 + 2 * h.record_bytes() as u64));
        assert_eq!(h.record_offset(3), None);
        assert_eq!(h.file_bytes(), 16 + 3 * h.record_bytes() as u64);
        assert_eq!(h.to_bytes(), b);
        assert_eq!(parse_timestamp(&[1, 2, 0, 0, 0, 0, 0, 0]), 0x0201);
    }

    /// Every header field, broken one at a time.
    #[test]
    fn every_bad_header_field_is_refused() {
        let with = |o: usize, v: &[u8]| {
            let mut b = good();
            b[o..o + v.len()].copy_from_slice(v);
            FrameFileHeader::parse(&b)
        };
        assert_eq!(with(0, b"CNFX"), Err(FrameFileError::Magic(*b"CNFX")));
        assert_eq!(with(4, &[2]), Err(FrameFileError::Version(2)));
        assert_eq!(with(4, &[0]), Err(FrameFileError::Version(0)));
        assert_eq!(with(5, &[0]), Err(FrameFileError::Format(0)));
        assert_eq!(with(5, &[5]), Err(FrameFileError::Format(5)));
        assert_eq!(with(6, &[1, 0]), Err(FrameFileError::Reserved(1)));
        assert_eq!(with(6, &[0, 0x80]), Err(FrameFileError::Reserved(0x8000)));
        assert_eq!(with(8, &[0, 0]), Err(FrameFileError::Size { format: 3, width: 0, height: 96 }));
        assert_eq!(with(8, &[161, 0]), Err(FrameFileError::Size { format: 3, width: 161, height: 96 }));
        assert_eq!(with(10, &[0, 0]), Err(FrameFileError::Size { format: 3, width: 160, height: 0 }));
        assert_eq!(with(12, &[0, 0, 0, 0]), Err(FrameFileError::Empty));
        // An odd width is fine for the other formats.
        let mut b = with(5, &[4]).map(|h| h.to_bytes()).unwrap();
        b[8] = 161;
        assert_eq!(FrameFileHeader::parse(&b).unwrap().frame_bytes(), 161 * 96 * 3);
    }

    #[cfg(feature = "std")]
    #[test]
    fn writer_checks_frames() {
        let camera = CameraConfig { format: PixelFormat::Gray8, width: 2, height: 2 };
        let (a, b) = ([1u8, 2, 3, 4], [5u8, 6, 7, 8]);
        let mut out = Vec::new();
        write_frame_file(&mut out, camera, [(10u64, &a[..]), (20, &b[..])].into_iter()).unwrap();
        let h = FrameFileHeader::parse(out[..16].try_into().unwrap()).unwrap();
        assert_eq!(out.len() as u64, h.file_bytes());
        assert_eq!(&out[16..24], &10u64.to_le_bytes());
        assert_eq!(&out[24..28], &a);
        let err = |frames: &[(u64, &[u8])], camera| match write_frame_file(Vec::new(), camera, frames.iter().copied()) {
            Err(WriteFrameFileError::Invalid(e)) => e,
            other => panic!("{other:?}"),
        };
        assert_eq!(err(&[(1, &a[..3])], camera), FrameFileError::FrameLength { frame: 0, expected: 4, found: 3 });
        assert_eq!(err(&[(5, &a), (5, &b)], camera), FrameFileError::TimeNotIncreasing { frame: 1, timestamp_us: 5 });
        assert_eq!(err(&[], camera), FrameFileError::Empty);
        let odd = CameraConfig { format: PixelFormat::Yuyv422, width: 3, height: 1 };
        assert_eq!(err(&[(1, &a)], odd), FrameFileError::Size { format: 3, width: 3, height: 1 });
    }
}
