//! Live progress lines of `omm run`, `omm bench` and `omm sim` (indicatif),
//! shown only when stdout is a terminal: logs, pipes and tests stay plain.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::time::Duration;

/// A progress line over `total` units, or None when stdout is not a terminal.
/// `template` is an indicatif template (`{bar}`, `{pos}`, `{len}`, `{msg}`,
/// `{elapsed}`...).
pub fn line(total: u64, template: &str) -> Option<ProgressBar> {
    if !std::io::stdout().is_terminal() {
        return None;
    }
    let pb = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stdout_with_hz(10));
    let style = ProgressStyle::with_template(template)
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ");
    pb.set_style(style);
    pb.enable_steady_tick(Duration::from_millis(200));
    Some(pb)
}

/// Clears the line (the final report follows on a clean terminal).
pub fn finish(pb: Option<ProgressBar>) {
    if let Some(pb) = pb {
        pb.finish_and_clear();
    }
}
