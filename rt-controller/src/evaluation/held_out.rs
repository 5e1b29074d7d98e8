//! Held-out rigs: [`Evaluation::held_out_rigs`] plays a policy on drawn rigs training never
//! saw and reports them as [`HeldOut`], each rig as a [`HeldOutRig`].
//!
//! [`held_out_seeds`] gives drawn rigs (`sim.draw_rig`) of seeds from [`HELD_OUT_FIRST_SEED`]
//! on, skipping the seed the policy was trained on (the policy file records it). A rig counts
//! only when it can make the reference's level: one probe, the scripted tap at the velocity
//! limit, must come within `success.peak_error_db_max` of the reference's peak as the rig hears
//! it ([`Evaluation::reach`]). A rig that cannot is reported and replaced by the next seed; at
//! most [`HELD_OUT_MAX_TRIES`] seeds are tried per rig asked for.

use std::collections::BTreeMap;

use shared::msg::EpisodeSummary;

use super::{
    EpisodeRow, Evaluation, EvaluationObserver, RigSession, TapSummary, play, say_heard_offset,
};

/// First seed of the held-out rigs.
pub const HELD_OUT_FIRST_SEED: u64 = 10_000;

/// Seeds tried per held-out rig asked for before giving up on finding one that reaches the
/// reference's level.
pub const HELD_OUT_MAX_TRIES: u64 = 4;

/// The seeds of held-out rigs, in order: from [`HELD_OUT_FIRST_SEED`] on, without
/// `training_seed`.
pub fn held_out_seeds(training_seed: Option<u64>) -> impl Iterator<Item = u64> {
    (HELD_OUT_FIRST_SEED..).filter(move |&seed| Some(seed) != training_seed)
}

/// One held-out rig's figures.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct HeldOutRig {
    /// Peak of the full-speed probe minus the reference's (dB).
    pub full_speed_peak_error_db: f32,
    /// The means over its episodes.
    #[serde(flatten)]
    pub summary: TapSummary,
}

/// The held-out rigs together.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct HeldOut {
    /// The means over every held-out episode.
    #[serde(flatten)]
    pub summary: TapSummary,
    /// Each rig that reached the reference's level, by seed.
    pub rigs: BTreeMap<u64, HeldOutRig>,
    /// Seeds skipped because their full-speed tap fell short of the reference's level, with
    /// how far short (dB).
    pub unreachable: BTreeMap<u64, f32>,
}

/// What one held-out rig gave.
enum RigOutcome {
    /// The full-speed probe fell short by this much (dB).
    Unreachable(f32),
    /// The probe's peak error (dB) and the episodes played.
    Played(f32, Vec<EpisodeSummary>),
    /// A stop came first.
    Stopped,
}

impl Evaluation<'_> {
    /// Plays the episodes on each of `rigs_wanted` held-out rigs that reach the
    /// reference's level (skipping `training_seed`), telling `observer` about each, and adds
    /// their episodes' rows to `rows`. Fewer rigs on a stop, or when too few seeds reach.
    pub fn held_out_rigs(
        &self,
        rigs_wanted: u64,
        training_seed: Option<u64>,
        observer: &dyn EvaluationObserver,
        rows: &mut Vec<EpisodeRow>,
    ) -> anyhow::Result<HeldOut> {
        let criterion = self.settings.success.criterion();
        let mut rigs = BTreeMap::new();
        let mut unreachable = BTreeMap::new();
        let mut all = Vec::new();
        let tries = rigs_wanted.saturating_mul(HELD_OUT_MAX_TRIES);
        for seed in held_out_seeds(training_seed).take(tries as usize) {
            if rigs.len() as u64 >= rigs_wanted || self.stop.is_stop_requested() {
                break;
            }
            let mut rig = self.session_on(seed, true, 0)?;
            let outcome = self.held_out_rig(&mut rig, seed, observer);
            let shutdown = rig.session.shutdown();
            let outcome = outcome?;
            shutdown?;
            match outcome {
                RigOutcome::Unreachable(short_db) => {
                    observer.note(&format!(
                        "held-out rig {seed}: its full-speed tap peaks {short_db:+.1} dB from the \
                         reference; it cannot make the reference's level, trying the next seed"
                    ));
                    unreachable.insert(seed, short_db);
                }
                RigOutcome::Played(reach_db, played) => {
                    rows.extend(played.iter().map(|e| EpisodeRow::of(e, seed, &criterion)));
                    let summary = TapSummary::of(&played, &criterion);
                    observer.note(&format!(
                        "held-out rig {seed}: success {:.0} % over {} episodes",
                        100.0 * summary.success_rate,
                        played.len()
                    ));
                    rigs.insert(
                        seed,
                        HeldOutRig {
                            full_speed_peak_error_db: reach_db,
                            summary,
                        },
                    );
                    all.extend(played);
                }
                RigOutcome::Stopped => break,
            }
        }
        if (rigs.len() as u64) < rigs_wanted && !self.stop.is_stop_requested() {
            observer.note(&format!(
                "note: only {} of {rigs_wanted} held-out rigs reached the reference's level \
                 within {tries} seeds",
                rigs.len()
            ));
        }
        Ok(HeldOut {
            summary: TapSummary::of(&all, &criterion),
            rigs,
            unreachable,
        })
    }

    /// Probes the held-out rig of `seed` and, when it reaches the reference's level, plays the
    /// episodes on it.
    fn held_out_rig(
        &self,
        rig: &mut RigSession,
        seed: u64,
        observer: &dyn EvaluationObserver,
    ) -> anyhow::Result<RigOutcome> {
        say_heard_offset(rig, observer);
        let Some(reach) = self.reach(rig)? else {
            return Ok(RigOutcome::Stopped);
        };
        if !reach.reachable {
            return Ok(RigOutcome::Unreachable(reach.full_speed_peak_error_db));
        }
        observer.note(&format!(
            "held-out rig {seed}: playing {} episodes",
            self.episodes
        ));
        let mut tracker = self.plan_tracker(rig)?;
        let played = play(rig, self.episodes, observer, tracker.as_mut())?;
        Ok(RigOutcome::Played(reach.full_speed_peak_error_db, played))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn held_out_seeds_skip_the_training_seed() {
        let seeds: Vec<u64> = held_out_seeds(Some(HELD_OUT_FIRST_SEED + 1))
            .take(3)
            .collect();
        assert_eq!(
            seeds,
            [
                HELD_OUT_FIRST_SEED,
                HELD_OUT_FIRST_SEED + 2,
                HELD_OUT_FIRST_SEED + 3
            ]
        );
    }
}
