//! Progress bars (indicatif) on stderr, drawn only when the caller asks for them.
//!
//! The library does not look at terminals: whether to draw is the caller's decision (the
//! `coordinet` CLI passes `host_tools::progress::enabled()`, its one terminal check, as the
//! commands' `progress` option).

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A bar of `len` steps with `msg`; hidden unless `show`.
pub fn bar(len: u64, msg: &str, show: bool) -> ProgressBar {
    let target = if show { ProgressDrawTarget::stderr() } else { ProgressDrawTarget::hidden() };
    let pb = ProgressBar::with_draw_target(Some(len), target);
    if let Ok(style) = ProgressStyle::with_template("{msg:>12} [{bar:30}] {pos}/{len} {elapsed}") {
        pb.set_style(style.progress_chars("=> "));
    }
    pb.set_message(msg.to_string());
    pb
}
