//! Human-facing output on stderr: a progress bar while a stage runs (only on
//! a terminal, never with `-q`) and one-line notes (unless `-q`).

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::time::Duration;

/// One line on stderr. A closed or full stderr must not stop the work (a
/// `make … 2>&1 | head -1` still finishes its case), so a failed write is
/// ignored.
pub fn say(msg: &str) {
    use std::io::Write as _;
    let _ = writeln!(std::io::stderr().lock(), "{msg}");
}

#[derive(Clone, Copy)]
pub struct Ui {
    pub quiet: bool,
    pub tty: bool,
}

impl Ui {
    pub fn new(quiet: bool) -> Ui {
        Ui {
            quiet,
            tty: std::io::stderr().is_terminal(),
        }
    }

    /// A message for people (stderr), unless quiet.
    pub fn note(&self, msg: &str) {
        if !self.quiet {
            say(msg);
        }
    }

    /// Progress of one stage: a spinner with elapsed time until the stage
    /// reports a step, then a bar with the step's name and ETA.
    pub fn stage_progress(&self, prefix: String) -> StageProgress {
        let bar = if self.quiet || !self.tty {
            ProgressBar::hidden()
        } else {
            let pb = ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr());
            pb.set_style(spinner_style());
            pb.set_message(prefix.clone());
            pb.enable_steady_tick(Duration::from_millis(100));
            pb
        };
        StageProgress { bar, prefix }
    }
}

fn spinner_style() -> ProgressStyle {
    ProgressStyle::with_template("{spinner} {msg} [{elapsed_precise}]")
        .unwrap_or_else(|_| ProgressStyle::default_spinner())
}

fn bar_style() -> ProgressStyle {
    ProgressStyle::with_template(
        "{spinner} {msg} {bar:30} {pos}/{len} [{elapsed_precise}, ETA {eta}]",
    )
    .unwrap_or_else(|_| ProgressStyle::default_bar())
}

pub struct StageProgress {
    bar: ProgressBar,
    prefix: String,
}

impl StageProgress {
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

impl stages::progress::Progress for StageProgress {
    fn step(&self, what: &str, done: u64, total: u64) {
        if self.bar.is_hidden() {
            return;
        }
        if total > 1 {
            if self.bar.length() != Some(total) {
                self.bar.set_style(bar_style());
                self.bar.set_length(total);
            }
            self.bar.set_position(done);
        } else if self.bar.length().is_some() {
            self.bar.set_style(spinner_style());
            self.bar.unset_length();
        }
        self.bar.set_message(format!("{}: {what}", self.prefix));
    }
}
