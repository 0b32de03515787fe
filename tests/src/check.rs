//! The minimal assertion vocabulary of the suite: a [`Case`] is a named function returning
//! `Result<(), Failure>`, and the `ensure!` family of macros returns early with a [`Failure`] that
//! carries the source location and a formatted message (fixed capacity, truncated if longer).

use core::fmt::Write;

/// Capacity of a failure message in bytes; longer messages are truncated.
pub const MESSAGE_CAPACITY: usize = 192;

/// One named test case.
pub struct Case {
    /// `module::case` name, printed by every runner.
    pub name: &'static str,
    /// The case itself.
    pub run: fn() -> Result<(), Failure>,
}

/// Why a case failed.
#[derive(Debug, Clone)]
pub struct Failure {
    /// Source file of the failing check.
    pub file: &'static str,
    /// Source line of the failing check.
    pub line: u32,
    /// What went wrong, with the values involved.
    pub message: heapless::String<MESSAGE_CAPACITY>,
}

impl Failure {
    /// A failure at `file:line` with a message formatted from `args` (truncated to capacity).
    pub fn new(file: &'static str, line: u32, args: core::fmt::Arguments<'_>) -> Self {
        let mut message = heapless::String::new();
        let mut w = Truncating(&mut message);
        let _ = w.write_fmt(args);
        Failure { file, line, message }
    }
}

impl core::fmt::Display for Failure {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{}:{}: {}", self.file, self.line, self.message)
    }
}

#[cfg(feature = "defmt")]
impl defmt::Format for Failure {
    fn format(&self, f: defmt::Formatter<'_>) {
        defmt::write!(f, "{=str}:{=u32}: {=str}", self.file, self.line, self.message.as_str())
    }
}

/// A writer that keeps what fits and silently drops the rest.
struct Truncating<'a>(&'a mut heapless::String<MESSAGE_CAPACITY>);

impl Write for Truncating<'_> {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        for c in s.chars() {
            if self.0.push(c).is_err() {
                break;
            }
        }
        Ok(())
    }
}

/// Fails the case with a formatted message unless `cond` holds.
#[macro_export]
macro_rules! ensure {
    ($cond:expr, $($arg:tt)+) => {
        if !$cond {
            return Err($crate::Failure::new(file!(), line!(), format_args!($($arg)+)));
        }
    };
}

/// Fails the case unless `|a - b| <= tol` (and both are finite).
#[macro_export]
macro_rules! ensure_close {
    ($a:expr, $b:expr, $tol:expr, $($arg:tt)+) => {{
        let (a, b, tol) = ($a as f64, $b as f64, $tol as f64);
        if !(a.is_finite() && b.is_finite() && (a - b).abs() <= tol) {
            return Err($crate::Failure::new(
                file!(),
                line!(),
                format_args!("{} vs {} (|diff| {:e} > {:e}): {}", a, b, (a - b).abs(), tol, format_args!($($arg)+)),
            ));
        }
    }};
}
