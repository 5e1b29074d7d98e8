//! [`Progress`]: what `train` shows while it runs: a bar on a terminal, else one line per
//! episode on stdout, and a note when no learner listens. [`terminal_bar`] is the bar, also
//! `calibrate --fit`'s count of simulations.

use std::io::IsTerminal;

use indicatif::{ProgressBar, ProgressStyle};
use shared::msg::SuccessCriterion;

use super::options::describe;
use crate::control::EpisodeReport;
use crate::ipc::publisher::Outbox;
use crate::training::{TrainSummary, TrainingObserver};

/// A bar of `len` steps (`None`: unknown) drawn by `template` on stderr when it is a terminal;
/// none elsewhere.
pub fn terminal_bar(len: Option<u64>, template: &str) -> Option<ProgressBar> {
    std::io::stderr().is_terminal().then(|| {
        let bar = len.map_or_else(ProgressBar::no_length, ProgressBar::new);
        if let Ok(style) = ProgressStyle::with_template(template) {
            bar.set_style(style);
        }
        bar
    })
}

/// Progress output: a bar on a terminal, else plain lines on stdout.
pub struct Progress {
    bar: Option<ProgressBar>,
    prefix: String,
    outbox: Outbox,
    told_no_listener: std::cell::Cell<bool>,
}

impl Progress {
    /// Progress of a run of `episodes` episodes (`None`: until stopped) published under
    /// `prefix` through `outbox`.
    pub fn new(episodes: Option<u64>, prefix: &str, outbox: Outbox) -> Self {
        let template = match episodes {
            Some(_) => "[{elapsed}] {pos}/{len} episodes {msg}",
            None => "[{elapsed}] {pos} episodes {msg}",
        };
        Self {
            bar: terminal_bar(episodes, template),
            prefix: prefix.to_owned(),
            outbox,
            told_no_listener: std::cell::Cell::new(false),
        }
    }

    /// Says once when transitions reach nobody, and again when a learner comes back.
    fn listeners(&self, version: u64) {
        let sent = self.outbox.stats().transitions_sent > 0;
        let listening = self.outbox.listeners() > 0;
        if sent && !listening && !self.told_no_listener.get() {
            self.note(&format!(
                "no learner is listening on {}/transitions: playing policy version {version} \
                 until one is",
                self.prefix
            ));
            self.told_no_listener.set(true);
        } else if listening && self.told_no_listener.get() {
            self.note(&format!("a learner listens on {}/transitions", self.prefix));
            self.told_no_listener.set(false);
        }
    }

    /// Clears the bar and prints the run's totals.
    pub fn finish(&self, summary: &TrainSummary) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
        println!(
            "played {} episodes ({} by the policy, {} flagged, {} failed resets, {} refits){}; \
             policy version {}; {} transitions sent, {} episodes dropped",
            summary.episodes,
            summary.policy_episodes,
            summary.flagged,
            summary.reset_failures,
            summary.refits,
            if summary.stopped { ", stopped" } else { "" },
            summary.policy_version,
            summary.transitions_sent,
            summary.episodes_dropped
        );
    }
}

impl TrainingObserver for Progress {
    fn note(&self, line: &str) {
        match &self.bar {
            Some(bar) => bar.println(line),
            None => println!("{line}"),
        }
    }

    fn episode(&self, report: &EpisodeReport, criterion: &SuccessCriterion) {
        let line = describe(report, criterion);
        match &self.bar {
            Some(bar) => {
                bar.inc(1);
                bar.set_message(line);
            }
            None => println!("{line}"),
        }
        self.listeners(report.summary.policy_version);
    }
}
