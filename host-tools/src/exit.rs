//! Exit codes and the error type every subcommand returns.
//!
//! | code | meaning |
//! |---|---|
//! | 0 | success |
//! | 1 | runtime failure: an output could not be written, or a computation failed on valid input |
//! | 2 | usage or input error: bad arguments (clap), or an input file that is missing or malformed |
//! | 3 | a check the command performs did not pass (reserved for `verify`-style commands) |
//!
//! What counts as what, for every command:
//! - **2**: clap's argument errors; an option value out of range; an input that is missing, a
//!   directory, unreadable (permissions), binary or malformed (the message names the file and the
//!   line, node or field); an output path that is a directory, whose directory does not exist, or
//!   that is the same file as an input or another output. Nothing is written.
//! - **1**: writing an output failed (disk full, I/O error), stdout/stderr failed, or a
//!   computation failed on valid input.
//! - **0** also when stdout is a pipe whose reader has gone (`| head`): the command stops quietly.
//!
//! Scripts can rely on these: 2 means "fix the command line or the input", 1 means "the same
//! command may succeed on another machine or after freeing disk space".
//!
//! This module is the one place that decides a class: the codes above, and the conversion of each
//! library's error type into a [`CliError`] ([`CliError::reading`] / [`CliError::writing`] for
//! [`FileError`], `From` for [`ConvertError`] and [`EvalError`], [`CliError::replay`] for
//! [`ReplayError`]). The libraries only say what went wrong (e.g.
//! [`ConvertError::is_input_error`]); no other module maps an error to a code.

use crate::evaluation::EvalError;
use crate::io::FileError;
use crate::replay::ReplayError;
use coordinet_convert::ConvertError;
use std::fmt;
use std::path::Path;

/// Success.
pub const EXIT_OK: u8 = 0;
/// Runtime failure.
pub const EXIT_RUNTIME: u8 = 1;
/// Usage or input error (also clap's code for bad arguments).
pub const EXIT_USAGE: u8 = 2;
/// A check performed by the command failed.
pub const EXIT_CHECK_FAILED: u8 = 3;

/// Which class of failure, deciding the exit code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum FailureKind {
    /// Exit code 1.
    Runtime,
    /// Exit code 2.
    Input,
    /// Exit code 3.
    CheckFailed,
    /// Exit code 0 without a message: stdout or stderr is a pipe whose reader has gone.
    ClosedPipe,
}

/// A failed command: the message printed on stderr and the class that picks the exit code.
#[derive(Debug)]
pub struct CliError {
    /// The class of failure.
    pub kind: FailureKind,
    /// What to tell the user (one or more lines, no trailing newline).
    pub message: String,
}

impl CliError {
    /// A usage or input error (exit 2).
    pub fn input(message: impl fmt::Display) -> Self {
        CliError { kind: FailureKind::Input, message: message.to_string() }
    }

    /// A runtime failure (exit 1).
    pub fn runtime(message: impl fmt::Display) -> Self {
        CliError { kind: FailureKind::Runtime, message: message.to_string() }
    }

    /// A failed check (exit 3).
    pub fn check_failed(message: impl fmt::Display) -> Self {
        CliError { kind: FailureKind::CheckFailed, message: message.to_string() }
    }

    /// The reader of stdout has gone: stop quietly (exit 0, no message).
    pub fn closed_pipe() -> Self {
        CliError { kind: FailureKind::ClosedPipe, message: String::new() }
    }

    /// An error while reading an input file: always an input error (missing, a directory,
    /// unreadable, binary or malformed: the user has to fix the input).
    pub fn reading(e: FileError) -> Self {
        CliError::input(e)
    }

    /// An error while writing an output file (always a runtime failure).
    pub fn writing(e: FileError) -> Self {
        CliError::runtime(e)
    }

    /// A replay or calibration failure; `model` names the blob in the messages about it. Missing,
    /// unreadable or malformed inputs (the set, the blob, a set that does not fit the blob) are
    /// input errors; the rest (inference, filter, writing) are runtime failures.
    pub fn replay(e: ReplayError, model: &Path) -> Self {
        match e {
            ReplayError::Dataset(d) => CliError::input(d),
            ReplayError::Model(m) => CliError::input(format!("{}: {m}", model.display())),
            e @ (ReplayError::InputShape { .. } | ReplayError::Evaluation(_)) => {
                CliError::input(format!("{}: {e}", model.display()))
            }
            other => CliError::runtime(other),
        }
    }

    /// The process exit code for this error.
    pub fn exit_code(&self) -> u8 {
        match self.kind {
            FailureKind::Runtime => EXIT_RUNTIME,
            FailureKind::Input => EXIT_USAGE,
            FailureKind::CheckFailed => EXIT_CHECK_FAILED,
            FailureKind::ClosedPipe => EXIT_OK,
        }
    }
}

impl fmt::Display for CliError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for CliError {}

/// A converter failure (`export`, `inspect`, `run`, `verify`, `bench`): an input error when the
/// converter says the input or the option is at fault, else a runtime failure.
impl From<ConvertError> for CliError {
    fn from(e: ConvertError) -> Self {
        let kind = if e.is_input_error() { FailureKind::Input } else { FailureKind::Runtime };
        CliError { kind, message: e.to_string() }
    }
}

/// An evaluation failure: a bad input row is an input error, the temporary storage a runtime one.
impl From<EvalError> for CliError {
    fn from(e: EvalError) -> Self {
        match e {
            EvalError::Input(e) => CliError::reading(e),
            other => CliError::runtime(other),
        }
    }
}
