//! The command implementations, as library functions: each takes a plain options struct and
//! returns a report that implements `Display` (human summary) and `Serialize` (`--json`).
//! Wiring into the `coordinet` clap CLI is a call per subcommand; [`ConvertError::exit_code`]
//! gives the process exit status on error, and `VerifyReport::passed == false` should exit 1.
//!
//! [`ConvertError::exit_code`]: crate::ConvertError::exit_code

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
