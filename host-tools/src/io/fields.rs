//! Field-level parsing shared by every reader: numbers that must be finite, integers, and the
//! strictly-increasing-time check, each failing with a [`FileError`] that names file, line and column.

use super::error::{FileError, IoErrorKind, excerpt};
use std::path::Path;

/// Where a field comes from, for error messages.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Place<'a> {
    pub path: &'a Path,
    pub line: u64,
}

impl Place<'_> {
    pub fn error(&self, kind: IoErrorKind) -> FileError {
        FileError::at(self.path, self.line, kind)
    }

    /// A finite `f64` (NaN and infinities are rejected: no reader lets them into the program).
    pub fn finite(&self, column: &str, text: &str) -> Result<f64, FileError> {
        let text = text.trim();
        let v: f64 = text.parse().map_err(|_| {
            self.error(IoErrorKind::NotANumber { column: column.to_string(), text: excerpt(text), expected: "number" })
        })?;
        if v.is_finite() { Ok(v) } else { Err(self.error(IoErrorKind::NonFinite { column: column.to_string() })) }
    }

    /// A decimal integer (timestamps in microseconds, chunk ids).
    pub fn integer(&self, column: &str, text: &str) -> Result<i64, FileError> {
        let text = text.trim();
        text.parse().map_err(|_| {
            self.error(IoErrorKind::NotANumber { column: column.to_string(), text: excerpt(text), expected: "integer" })
        })
    }
}

/// Checks that times strictly increase, row by row.
#[derive(Debug, Default)]
pub(crate) struct IncreasingTime {
    previous: Option<f64>,
}

impl IncreasingTime {
    /// Accepts `t` if it is after the previous accepted time.
    pub fn check(&mut self, place: Place<'_>, t: f64) -> Result<(), FileError> {
        if let Some(previous) = self.previous
            && t <= previous
        {
            return Err(place.error(IoErrorKind::TimeNotIncreasing { t, previous }));
        }
        self.previous = Some(t);
        Ok(())
    }
}

/// The end-of-input rule every streaming reader shares: after the end or the first error the
/// stream is over, and an input that ended before its first row is [`IoErrorKind::Empty`].
#[derive(Debug, Default)]
pub(crate) struct RowStream {
    rows: usize,
    done: bool,
}

impl RowStream {
    /// Whether the stream has ended (the reader must not read again).
    pub fn is_done(&self) -> bool {
        self.done
    }

    /// Turns one read (`Ok(None)` = end of input) into the iterator's next item.
    pub fn step<T>(&mut self, path: &Path, read: Result<Option<T>, FileError>) -> Option<Result<T, FileError>> {
        match read {
            Ok(Some(row)) => {
                self.rows += 1;
                Some(Ok(row))
            }
            Ok(None) => {
                self.done = true;
                (self.rows == 0).then(|| Err(FileError::file(path, IoErrorKind::Empty)))
            }
            Err(e) => {
                self.done = true;
                Some(Err(e))
            }
        }
    }
}

/// Converts integer microseconds to seconds.
pub(crate) fn micros_to_seconds(us: i64) -> f64 {
    us as f64 * 1e-6
}

/// Converts unsigned integer microseconds (the firmware's records and frame files) to seconds:
/// the same `us as f64 * 1e-6` as [`micros_to_seconds`], so the times agree bit for bit.
pub(crate) fn unsigned_micros_to_seconds(us: u64) -> f64 {
    us as f64 * 1e-6
}
