//! Progress reporting: an indicatif bar on a terminal, plain lines otherwise, or nothing.

use dtqn_analysis::EvalRecord;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;

/// Where progress goes (always stderr, so stdout stays clean for data).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Progress {
    /// A bar on a terminal, one line per evaluation otherwise.
    #[default]
    Auto,
    /// One line per evaluation.
    Lines,
    /// Nothing.
    Quiet,
}

/// A phase (prefill or training) being reported.
pub struct Phase {
    bar: Option<ProgressBar>,
    mode: Progress,
}

impl Progress {
    fn bar_enabled(self) -> bool {
        self == Self::Auto && std::io::stderr().is_terminal()
    }

    /// Starts a phase of `len` steps.
    pub fn phase(self, name: &str, len: u64) -> Phase {
        if !self.bar_enabled() {
            if self != Self::Quiet {
                eprintln!("{name}: {len} steps");
            }
            return Phase { bar: None, mode: self };
        }
        let bar = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr());
        bar.set_style(
            ProgressStyle::with_template("{prefix:>8} [{bar:30}] {pos}/{len} {msg} (eta {eta})")
                .expect("valid template")
                .progress_chars("=> "),
        );
        bar.set_prefix(name.to_string());
        Phase { bar: Some(bar), mode: self }
    }

    /// A one-off message.
    pub fn note(self, msg: &str) {
        if self != Self::Quiet {
            eprintln!("{msg}");
        }
    }

    /// A message that changes what a command does beyond what it was asked (printed even when
    /// quiet).
    pub fn notice(self, msg: &str) {
        eprintln!("note: {msg}");
    }
}

impl Phase {
    /// Moves the bar to `pos`.
    pub fn set(&self, pos: u64) {
        if let Some(b) = &self.bar {
            b.set_position(pos);
        }
    }

    /// Moves the bar and shows speed, ε and the last evaluation's success rate.
    pub fn train_status(
        &self,
        pos: u64,
        steps_per_s: f64,
        epsilon: f64,
        last_success: Option<f64>,
    ) {
        if let Some(b) = &self.bar {
            b.set_position(pos);
            let success = last_success.map_or("-".to_string(), |s| format!("{s:.2}"));
            b.set_message(format!("{steps_per_s:.1} steps/s  eps {epsilon:.3}  success {success}"));
        }
    }

    /// Prints a line (above the bar on a terminal; nothing when quiet).
    pub fn line(&self, line: &str) {
        match (&self.bar, self.mode) {
            (_, Progress::Quiet) => {}
            (Some(b), _) => b.println(line),
            (None, _) => eprintln!("{line}"),
        }
    }

    /// Reports an evaluation (above the bar on a terminal).
    pub fn evaluation(&self, r: &EvalRecord, epsilon: f64) {
        let line = format!(
            "step {:>8}  success {:.2} (mean {:.2})  return {:>8.3}  length {:>7.1}  eps {:.3}  {:.2} h",
            r.step,
            r.success_rate,
            r.mean_success_rate,
            r.episode_return,
            r.episode_length,
            epsilon,
            r.hours
        );
        self.line(&line);
    }

    /// Ends the phase.
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}
