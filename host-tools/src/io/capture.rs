//! UART captures of the firmware's record stream (`qemu … -serial file:capture.bin`): the bytes
//! split into records ([`coordinet_app::wire::Decoder`]), each with the byte offset of its first
//! byte, and whatever could not be decoded, classified:
//!
//! - **leading garbage**: frames refused before the first good record (the capture started in
//!   the middle of a frame, or the boot ROM printed something); reported, not an error;
//! - **partial frame**: bytes after the last delimiter (the capture stopped mid-frame); reported,
//!   not an error;
//! - **corrupt**: a frame refused after the first good record (CRC, version, kind, length,
//!   field code, over-long run): a damaged link, reported with its offset; the caller decides.

use coordinet_app::wire::{DecodeError, Decoder, Record};

/// A decoded record and where it starts in the capture.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CapturedRecord {
    /// Byte offset of the frame's first byte.
    pub offset: u64,
    /// The record.
    pub record: Record,
}

/// What a stretch of undecodable bytes is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum IssueKind {
    /// A frame refused before the first good record.
    LeadingGarbage(DecodeError),
    /// A frame refused after the first good record.
    Corrupt(DecodeError),
    /// Bytes after the last delimiter.
    PartialFrame,
}

/// Bytes of the capture that did not decode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CaptureIssue {
    /// Byte offset of the first byte.
    pub offset: u64,
    /// Bytes concerned (delimiter included, for a frame).
    pub bytes: u64,
    /// What they are.
    pub kind: IssueKind,
}

impl CaptureIssue {
    /// A short name for reports: `leading-garbage`, `corrupt`, `partial-frame`.
    pub fn name(&self) -> &'static str {
        match self.kind {
            IssueKind::LeadingGarbage(_) => "leading-garbage",
            IssueKind::Corrupt(_) => "corrupt",
            IssueKind::PartialFrame => "partial-frame",
        }
    }

    /// The issue as one sentence (with its offset).
    pub fn describe(&self) -> String {
        let what = match self.kind {
            IssueKind::LeadingGarbage(e) => format!("leading garbage ({e})"),
            IssueKind::Corrupt(e) => format!("corrupt frame: {e}"),
            IssueKind::PartialFrame => "partial last frame (no delimiter)".into(),
        };
        format!("byte offset {}: {} bytes: {what}", self.offset, self.bytes)
    }
}

/// A capture split into records and issues.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Capture {
    /// Bytes in the capture.
    pub bytes: u64,
    /// The records, in order.
    pub records: Vec<CapturedRecord>,
    /// The undecodable stretches, in order.
    pub issues: Vec<CaptureIssue>,
}

impl Capture {
    /// The first corrupt frame (after the first good record), if any.
    pub fn first_corrupt(&self) -> Option<&CaptureIssue> {
        self.issues.iter().find(|i| matches!(i.kind, IssueKind::Corrupt(_)))
    }
}

/// Splits `bytes` into records and issues (never fails: every byte is accounted for).
pub fn parse_capture(bytes: &[u8]) -> Capture {
    let mut decoder = Decoder::new();
    let mut capture = Capture { bytes: bytes.len() as u64, ..Capture::default() };
    let mut start = 0u64;
    for (i, &b) in bytes.iter().enumerate() {
        let Some(result) = decoder.push(b) else {
            if b == 0 {
                // An empty frame (a lone delimiter): nothing to report.
                start = i as u64 + 1;
            }
            continue;
        };
        let end = i as u64 + 1;
        match result {
            Ok(record) => capture.records.push(CapturedRecord { offset: start, record }),
            Err(e) => {
                let kind =
                    if capture.records.is_empty() { IssueKind::LeadingGarbage(e) } else { IssueKind::Corrupt(e) };
                capture.issues.push(CaptureIssue { offset: start, bytes: end - start, kind });
            }
        }
        start = end;
    }
    if start < capture.bytes {
        capture.issues.push(CaptureIssue {
            offset: start,
            bytes: capture.bytes - start,
            kind: IssueKind::PartialFrame,
        });
    }
    capture
}

#[cfg(test)]
mod tests {
    use super::*;
    use coordinet_app::boot::FaultCode;
    use coordinet_app::wire::{FaultRecord, MAX_FRAME_LEN};

    fn frame(detail: u32) -> Vec<u8> {
        let r = Record::Fault(FaultRecord { code: FaultCode::FrameSource, detail, frames: 1 });
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = r.encode(&mut buf);
        buf[..n].to_vec()
    }

    #[test]
    fn classifies_garbage_corruption_and_partial_frames() {
        let f = frame(5);
        let mut bytes = b"boot rom says hi\r\n\0\0".to_vec();
        let first = bytes.len() as u64;
        bytes.extend(&f);
        let mut bad = f.clone();
        bad[3] ^= 0x10;
        let corrupt_at = bytes.len() as u64;
        bytes.extend(&bad);
        bytes.extend(&f);
        bytes.extend(&f[..6]);
        let c = parse_capture(&bytes);
        assert_eq!(c.records.len(), 2);
        assert_eq!(c.records[0].offset, first);
        let names: Vec<&str> = c.issues.iter().map(CaptureIssue::name).collect();
        assert_eq!(names, ["leading-garbage", "corrupt", "partial-frame"]);
        assert_eq!((c.issues[0].offset, c.issues[0].bytes), (0, 19));
        let corrupt = c.first_corrupt().unwrap();
        assert_eq!((corrupt.offset, corrupt.bytes), (corrupt_at, f.len() as u64));
        assert!(corrupt.describe().starts_with(&format!("byte offset {corrupt_at}: 17 bytes: corrupt frame: CRC")));
        assert_eq!(c.issues[2].bytes, 6);
    }
}
