//! What the model subcommands (`export`, `inspect`, `run`, `verify`, `bench`) share: printing a
//! converter report as text or JSON.
//!
//! Why these commands are two layers, a module here over `coordinet_convert::commands`: the
//! converter is a clap-free library that its own tests and examples (and this crate's tests) call
//! with plain option structs, getting typed reports back; it knows nothing of stdout, `--json`,
//! exit codes, terminals or the CLI's output-clash rule, and it cannot depend on this crate (which
//! depends on it). The module here is only the command line's face of it (as cargo's
//! `bin/cargo/commands` are over `cargo::ops`): the clap arguments, their checks, the CLI's
//! progress decision ([`crate::progress::enabled`]), printing, and the exit code, which
//! [`crate::exit`] derives from the converter's error. No work is done here.

use crate::exit::CliError;

/// Prints `report` on stdout: pretty JSON with `json`, else its `Display`.
pub fn print<R: std::fmt::Display + serde::Serialize>(report: &R, json: bool) -> Result<(), CliError> {
    let text = if json { serde_json::to_string_pretty(report).map_err(CliError::runtime)? } else { report.to_string() };
    crate::output::stdout_line(&text)
}
