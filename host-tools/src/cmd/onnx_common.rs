//! Glue shared by the ONNX/blob subcommands (`export`, `inspect`, `run`, `verify`, `bench`):
//! their implementations live in the `coordinet-convert` library; this maps its errors to the
//! CLI's exit codes and prints a report as text or JSON.

use crate::exit::{CliError, FailureKind};
use coordinet_convert::ConvertError;

/// A converter error as a CLI error with the converter's exit-code class.
pub fn cli_error(e: ConvertError) -> CliError {
    let kind = if e.exit_code() == 2 { FailureKind::Input } else { FailureKind::Runtime };
    CliError { kind, message: e.to_string() }
}

/// Prints `report` on stdout: pretty JSON with `json`, else its `Display`.
pub fn print<R: std::fmt::Display + serde::Serialize>(report: &R, json: bool) -> Result<(), CliError> {
    let text = if json { serde_json::to_string_pretty(report).map_err(CliError::runtime)? } else { report.to_string() };
    crate::output::stdout_line(&text)
}

/// Whether to draw progress bars: never with `--json`, and the bars hide themselves when stderr
/// is not a terminal.
pub fn progress(json: bool) -> bool {
    !json && std::io::IsTerminal::is_terminal(&std::io::stdout())
}
