//! Progress bars on stderr for the commands that take more than a second (`import`, `synth`, `eval`, and for
//! `convert` / calibration and `bench` to share).
//!
//! A bar is drawn only when stderr is a terminal and the command was not asked for machine output (`--json`):
//! piped, redirected or captured stderr (CI, tests, `2> log`) stays free of control sequences. The hidden bar is an
//! ordinary [`ProgressBar`] that draws nothing, so callers never branch on visibility.

use std::io::IsTerminal;
use std::sync::atomic::{AtomicBool, Ordering};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

static QUIET: AtomicBool = AtomicBool::new(false);

/// Hide every bar of this process from now on (a command given `--json` calls this first, so that library code
/// it calls, such as the importers, stays quiet too).
pub fn set_quiet(quiet: bool) {
    QUIET.store(quiet, Ordering::Relaxed);
}

/// Whether a bar should be drawn: not under `--json` (`quiet`, or [`set_quiet`]) and only on a terminal.
pub fn visible(quiet: bool) -> bool {
    !quiet && !QUIET.load(Ordering::Relaxed) && std::io::stderr().is_terminal()
}

/// A bar of `len` steps labelled `label`, counting `unit` (e.g. `"scenes"`), with an ETA; hidden unless
/// [`visible`]`(quiet)`. Call [`ProgressBar::inc`] per step (it is `Sync`: rayon workers may share it) and
/// [`ProgressBar::finish_and_clear`] at the end.
pub fn bar(len: u64, label: &str, unit: &str, quiet: bool) -> ProgressBar {
    let b = ProgressBar::with_draw_target(Some(len), target(quiet));
    let template = format!("{label} {{bar:40}} {{pos}}/{{len}} {unit} ({{eta}})");
    if let Ok(style) = ProgressStyle::with_template(&template) {
        b.set_style(style);
    }
    b
}

/// A spinner with a message, for a step of unknown length (reading a large file); hidden unless
/// [`visible`]`(quiet)`.
pub fn spinner(message: &str, quiet: bool) -> ProgressBar {
    let b = ProgressBar::with_draw_target(None, target(quiet));
    if let Ok(style) = ProgressStyle::with_template("{spinner} {msg} ({elapsed})") {
        b.set_style(style);
    }
    b.set_message(message.to_string());
    b.enable_steady_tick(std::time::Duration::from_millis(120));
    b
}

fn target(quiet: bool) -> ProgressDrawTarget {
    if visible(quiet) {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    }
}

/// `items` with a bar labelled `label` counting `unit` (hidden as [`bar`] is, i.e. under `--json` or off a
/// terminal), cleared when the iteration ends; for the per-scene loops of library code such as calibration.
pub fn iter<'a, T>(items: &'a [T], label: &str, unit: &str) -> impl Iterator<Item = &'a T> + 'a {
    let b = bar(items.len() as u64, label, unit, false);
    let done = b.clone();
    items.iter().inspect(move |_| b.inc(1)).chain(std::iter::from_fn(move || {
        done.finish_and_clear();
        None
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quiet_bars_are_hidden_and_still_count() {
        let b = bar(5, "test", "steps", true);
        assert!(b.is_hidden());
        b.inc(3);
        assert_eq!(b.position(), 3);
        assert_eq!(b.length(), Some(5));
        b.finish_and_clear();
        let s = spinner("reading", true);
        assert!(s.is_hidden());
        s.finish_and_clear();
    }

    #[test]
    fn iter_yields_every_item_in_order() {
        let items = [3, 1, 4, 1, 5];
        assert_eq!(iter(&items, "test", "items").copied().collect::<Vec<_>>(), items);
        assert_eq!(iter::<u8>(&[], "test", "items").count(), 0);
    }

    #[test]
    fn json_always_hides() {
        assert!(!visible(true));
        // Under `cargo test` stderr is captured or piped unless a terminal is attached; either way `visible`
        // agrees with the terminal check.
        assert_eq!(visible(false), std::io::stderr().is_terminal());
    }
}
