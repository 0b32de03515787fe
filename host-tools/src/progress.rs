//! Progress bars for long work, drawn on stderr only when both stdout and stderr are terminals
//! (so pipes, redirections, CI logs and `--json` consumers never see them).
//!
//! [`enabled`] is the one terminal check of the CLI: these bars use it, and the converter's
//! commands are given its answer as their `progress` option (`coordinet_convert::progress` draws
//! what it is told to).

use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;

/// Whether progress may be drawn: stdout and stderr are both terminals.
pub fn enabled() -> bool {
    std::io::stdout().is_terminal() && std::io::stderr().is_terminal()
}

/// A progress bar of `len` steps labelled `what`, or a hidden one when not on a terminal.
pub fn bar(len: usize, what: &str) -> ProgressBar {
    styled(ProgressBar::new(len as u64), "{msg:>10} [{bar:40}] {pos}/{len} ({eta})", what)
}

/// A counter of `what` for work of unknown length (a streamed file), or a hidden one when not on a
/// terminal.
pub fn counter(what: &str) -> ProgressBar {
    styled(ProgressBar::new_spinner(), "{msg:>10} {spinner} {pos} rows ({per_sec})", what)
}

fn styled(bar: ProgressBar, template: &str, what: &str) -> ProgressBar {
    if !enabled() {
        return ProgressBar::hidden();
    }
    let style = ProgressStyle::with_template(template).unwrap_or_else(|_| ProgressStyle::default_bar());
    bar.set_style(style.progress_chars("=> "));
    bar.set_message(what.to_string());
    bar
}
