//! The one error type of the input/output layer: every message names the file and, where there is
//! one, the 1-based line, so a user can open the file at the offending place.

use std::fmt;
use std::path::{Path, PathBuf};

/// What was wrong with an input or output file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IoErrorKind {
    /// The operating system refused to read or write the file.
    #[error("{0}")]
    Os(#[from] std::io::Error),
    /// The file has no data rows.
    #[error("no data rows")]
    Empty,
    /// A line could not be split into the expected fields.
    #[error("expected {expected} fields, found {found}")]
    FieldCount {
        /// Fields the format requires.
        expected: usize,
        /// Fields on the line.
        found: usize,
    },
    /// A field is not a number of the expected type.
    #[error("column `{column}`: `{text}` is not a valid {expected}")]
    NotANumber {
        /// Column name.
        column: String,
        /// The offending text (truncated to 40 characters).
        text: String,
        /// What was expected ("number", "integer").
        expected: &'static str,
    },
    /// A field parsed to NaN or an infinity.
    #[error("column `{column}`: value is not finite")]
    NonFinite {
        /// Column name.
        column: String,
    },
    /// The header names a column the format does not know.
    #[error("unknown column `{0}` (expected {1})")]
    UnknownColumn(String, String),
    /// The header lacks a required column.
    #[error("missing column `{0}`")]
    MissingColumn(&'static str),
    /// The header names a column twice.
    #[error("duplicate column `{0}`")]
    DuplicateColumn(String),
    /// A timestamp is not strictly after the previous one.
    #[error("timestamp {t} is not after the previous timestamp {previous} (time must strictly increase)")]
    TimeNotIncreasing {
        /// This row's time (file units).
        t: f64,
        /// The previous row's time (file units).
        previous: f64,
    },
    /// The quaternion has zero norm and cannot be normalised.
    #[error("quaternion has zero norm")]
    ZeroQuaternion,
    /// The CSV reader failed (quoting or encoding errors).
    #[error("{0}")]
    Csv(String),
    /// The file's format could not be recognised.
    #[error("unrecognised format: {0}")]
    UnknownFormat(String),
    /// The path is a directory where a file is expected.
    #[error("is a directory, expected a file")]
    IsDirectory,
    /// Binary data, invalid UTF-8 or an over-long line (see [`crate::io::text`]).
    #[error("{0}")]
    NotText(String),
    /// A variance is zero or negative (refused: it would make the measurement near-certain).
    #[error(
        "column `{column}`: variance {value} is not positive (refused; `filter --floor-variances` applies the filter's floor instead)"
    )]
    NonPositiveVariance {
        /// Column name.
        column: String,
        /// The value.
        value: f64,
    },
}

/// An error reading or writing one file, with the place it happened.
#[derive(Debug)]
pub struct FileError {
    /// The file.
    pub path: PathBuf,
    /// 1-based line number, when the error belongs to a line.
    pub line: Option<u64>,
    /// What went wrong.
    pub kind: IoErrorKind,
}

impl FileError {
    /// An error at `line` (1-based) of `path`.
    pub fn at(path: &Path, line: u64, kind: IoErrorKind) -> Self {
        FileError { path: path.to_path_buf(), line: Some(line), kind }
    }

    /// An error that concerns the whole file.
    pub fn file(path: &Path, kind: IoErrorKind) -> Self {
        FileError { path: path.to_path_buf(), line: None, kind }
    }
}

impl fmt::Display for FileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(line) => write!(f, "{}:{}: {}", self.path.display(), line, self.kind),
            None => write!(f, "{}: {}", self.path.display(), self.kind),
        }
    }
}

impl std::error::Error for FileError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match &self.kind {
            IoErrorKind::Os(e) => Some(e),
            _ => None,
        }
    }
}

/// Shortens `text` for an error message.
pub(crate) fn excerpt(text: &str) -> String {
    const MAX: usize = 40;
    if text.chars().count() <= MAX {
        text.to_string()
    } else {
        let mut s: String = text.chars().take(MAX).collect();
        s.push('…');
        s
    }
}
