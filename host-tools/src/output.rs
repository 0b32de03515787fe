//! The one path for everything the CLI prints on stdout and stderr.
//!
//! `print!`/`eprintln!` panic when the stream fails ("failed printing to stdout"); every command
//! writes through [`stdout`], [`stdout_line`] and [`stderr_line`] instead, which turn a failure into
//! a [`CliError`]:
//!
//! - a closed pipe (`EPIPE`, e.g. `coordinet inspect m.cnb | head -1`) ends the command quietly
//!   with exit 0, as `grep`, `cat` and `ls` do when the reader has gone: everything the command
//!   had to do (files written) is done; only the reader stopped listening;
//! - any other failure (`> /dev/full`, an I/O error) is exit 1 with a message on stderr, when
//!   stderr still works.
//!
//! Rust ignores `SIGPIPE`, so a closed pipe reaches us as `EPIPE`, never as a signal (no exit 141).

use crate::exit::CliError;
use std::io::{self, Write};

/// Writes `text` to stdout and flushes it.
pub fn stdout(text: &str) -> Result<(), CliError> {
    write_to(&mut io::stdout().lock(), text).map_err(|e| stream_error("stdout", e))
}

/// Writes `text` and a newline to stdout.
pub fn stdout_line(text: &str) -> Result<(), CliError> {
    stdout(&format!("{text}\n"))
}

/// Writes `text` and a newline to stderr (notes and summaries).
pub fn stderr_line(text: &str) -> Result<(), CliError> {
    write_to(&mut io::stderr().lock(), &format!("{text}\n")).map_err(|e| stream_error("stderr", e))
}

/// Prints a failed command's message on stderr (`error: ...`). A failure to print it is ignored:
/// there is nowhere left to report it, and the exit code still tells.
pub fn report_error(e: &CliError) {
    if !e.message.is_empty() {
        let _ = write_to(&mut io::stderr().lock(), &format!("error: {e}\n"));
    }
}

fn write_to(w: &mut impl Write, text: &str) -> io::Result<()> {
    w.write_all(text.as_bytes())?;
    w.flush()
}

/// A failed write to a standard stream as a [`CliError`]: quiet success for a closed pipe.
pub fn stream_error(stream: &str, e: io::Error) -> CliError {
    if e.kind() == io::ErrorKind::BrokenPipe {
        CliError::closed_pipe()
    } else {
        CliError::runtime(format!("cannot write to {stream}: {e}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_pipe_is_quiet_other_failures_are_runtime() {
        let quiet = stream_error("stdout", io::Error::from(io::ErrorKind::BrokenPipe));
        assert_eq!(quiet.exit_code(), 0);
        assert!(quiet.message.is_empty());
        let full = stream_error("stdout", io::Error::from_raw_os_error(28));
        assert_eq!(full.exit_code(), 1);
        assert!(full.message.starts_with("cannot write to stdout:"), "{}", full.message);
    }
}
