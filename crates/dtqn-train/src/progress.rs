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
            return Phase { bar: None };
        }
        let bar = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr());
        bar.set_style(
            ProgressStyle::with_template("{prefix:>8} [{bar:30}] {pos}/{len} {msg} (eta {eta})")
                .expect("valid template")
                .progress_chars("=> "),
        );
        bar.set_prefix(name.to_string());
        Phase { bar: Some(bar) }
    }

    /// Reports an evaluation.
    pub fn evaluation(self, r: &EvalRecord, epsilon: f64) {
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
        match self {
            Self::Quiet => {}
            _ if self.bar_enabled() => indicatif_println(&line),
            _ => eprintln!("{line}"),
        }
    }

    /// A one-off message.
    pub fn note(self, msg: &str) {
        if self != Self::Quiet {
            eprintln!("{msg}");
        }
    }
}

fn indicatif_println(line: &str) {
    // Printed above the bar by indicatif's suspend logic when a bar is active.
    eprintln!("{line}");
}

impl Phase {
    /// Moves the bar to `pos`.
    pub fn set(&self, pos: u64) {
        if let Some(b) = &self.bar {
            b.set_position(pos);
        }
    }

    /// Moves the bar and shows speed and ε.
    pub fn train_status(&self, pos: u64, steps_per_s: f64, epsilon: f64) {
        if let Some(b) = &self.bar {
            b.set_position(pos);
            b.set_message(format!("{steps_per_s:.1} steps/s  eps {epsilon:.3}"));
        }
    }

    /// Ends the phase.
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}
