//! The command implementations, as library functions: each takes a plain options struct and
//! returns a report that implements `Display` (human summary) and `Serialize` (`--json`).
//!
//! This is the layer that does the work; the `coordinet` CLI (`host_tools::cmd::{export, inspect,
//! run_model, verify, bench}`) is only its command line: clap arguments, printing, exit codes. The
//! two are separate because this crate stays free of clap, stdout and process exit codes (its
//! tests and examples call these functions directly, the host tools' tests export through them), and cannot depend on the CLI
//! crate that depends on it. A failure is a [`ConvertError`], which says whether the input was at
//! fault ([`ConvertError::is_input_error`]); `VerifyReport::passed == false` is a failed check, not
//! an error. Progress bars are drawn only when an options struct's `progress` asks for them.
//!
//! [`ConvertError`]: crate::ConvertError
//! [`ConvertError::is_input_error`]: crate::ConvertError::is_input_error

pub mod bench;
pub mod export;
pub mod inspect;
pub mod run;
pub mod verify;

pub use bench::{BenchOptions, BenchReport, bench};
pub use export::{ExportOptions, ExportPrecision, ExportReport, export};
pub use inspect::{InspectReport, inspect};
pub use run::{RunOptions, RunReport, run};
pub use verify::{Thresholds, VerifyOptions, VerifyReport, verify};
