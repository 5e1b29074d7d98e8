//! Running observation statistics: [`ObsNormalizer`].
//!
//! The semantics of SB3's `RunningMeanStd` and gymnasium's `NormalizeObservation` (which CleanRL
//! uses): the mean and the population variance start at 0 and 1 with a pseudo-count of 1e-4, and
//! every batch is merged with Chan's parallel update. An observation is normalised exactly as the
//! controller does it, by [`shared::policy::normalise_obs`] on the f32 statistics that are
//! exported: `clamp((x - mean) / sqrt(var + 1e-8), ±10)`.
//!
//! The statistics are updated from each rollout before the PPO update that uses it, and the rollout
//! is normalised with the updated values; the same values are exported with the actor, so the
//! controller feeds the network exactly what it was trained on. A disabled normaliser (paper mode)
//! never updates and passes observations through unchanged. A frozen one ([`ObsNormalizer::freeze`],
//! after a clone) keeps its statistics: the clone's mapping was fitted under them, and statistics
//! that moved would change what the clone plays without any step of PPO.

use serde::{Deserialize, Serialize};
use shared::policy::normalise_obs;

/// Pseudo-count of the initial statistics (mean 0, variance 1).
const INITIAL_COUNT: f64 = 1e-4;

/// Running mean and variance of observations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObsNormalizer {
    mean: Vec<f64>,
    var: Vec<f64>,
    count: f64,
    enabled: bool,
    /// Updates are ignored (checkpoints written before the field existed were never frozen).
    #[serde(default)]
    frozen: bool,
}

impl ObsNormalizer {
    /// Fresh statistics for observations of length `obs_dim`. A disabled normaliser never updates
    /// and maps every observation to itself.
    pub fn new(obs_dim: usize, enabled: bool) -> Self {
        Self {
            mean: vec![0.0; obs_dim],
            var: vec![1.0; obs_dim],
            count: INITIAL_COUNT,
            enabled,
            frozen: false,
        }
    }

    /// Enabled statistics of mean `mean` and variance `var` (exported values, one per input), as
    /// if merged from `count` observations.
    pub fn with_statistics(mean: &[f32], var: &[f32], count: f64) -> Self {
        Self {
            mean: mean.iter().map(|m| f64::from(*m)).collect(),
            var: var.iter().map(|v| f64::from(*v)).collect(),
            count,
            enabled: true,
            frozen: false,
        }
    }

    /// Length of the observations.
    pub fn obs_dim(&self) -> usize {
        self.mean.len()
    }

    /// False when observations pass through unchanged.
    pub fn is_enabled(&self) -> bool {
        self.enabled
    }

    /// Keeps the statistics as they are from now on: later updates are ignored.
    pub fn freeze(&mut self) {
        self.frozen = true;
    }

    /// True once [`freeze`](Self::freeze)d.
    pub fn is_frozen(&self) -> bool {
        self.frozen
    }

    /// Merges a batch of raw observations, `rows` of length `obs_dim`, into the statistics
    /// (unless disabled or frozen).
    pub fn update<'a>(&mut self, rows: impl Iterator<Item = &'a [f32]> + Clone) {
        if !self.enabled || self.frozen {
            return;
        }
        let dim = self.obs_dim();
        let n = rows.clone().count();
        if n == 0 {
            return;
        }
        let n_f = n as f64;
        let mut batch_mean = vec![0.0f64; dim];
        for row in rows.clone() {
            for (m, x) in batch_mean.iter_mut().zip(row) {
                *m += f64::from(*x);
            }
        }
        batch_mean.iter_mut().for_each(|m| *m /= n_f);
        let mut batch_var = vec![0.0f64; dim];
        for row in rows {
            for ((v, m), x) in batch_var.iter_mut().zip(&batch_mean).zip(row) {
                *v += (f64::from(*x) - m).powi(2);
            }
        }
        batch_var.iter_mut().for_each(|v| *v /= n_f);

        let total = self.count + n_f;
        for i in 0..dim {
            let delta = batch_mean[i] - self.mean[i];
            let m2 = self.var[i] * self.count
                + batch_var[i] * n_f
                + delta * delta * self.count * n_f / total;
            self.mean[i] += delta * n_f / total;
            self.var[i] = m2 / total;
        }
        self.count = total;
    }

    /// The running mean in f32, as exported.
    pub fn mean_f32(&self) -> Vec<f32> {
        self.mean.iter().map(|m| *m as f32).collect()
    }

    /// The running variance in f32, as exported.
    pub fn var_f32(&self) -> Vec<f32> {
        self.var.iter().map(|v| *v as f32).collect()
    }

    /// Normalises a batch of raw rows (each of length `obs_dim`) into one row-major buffer.
    pub fn normalize_rows<'a>(&self, rows: impl Iterator<Item = &'a [f32]>) -> Vec<f32> {
        let dim = self.obs_dim();
        let mut out = Vec::new();
        if !self.enabled {
            rows.for_each(|row| out.extend(row.iter().take(dim)));
            return out;
        }
        let mean = self.mean_f32();
        let var = self.var_f32();
        for row in rows {
            out.extend(
                row.iter()
                    .zip(&mean)
                    .zip(&var)
                    .map(|((x, m), v)| normalise_obs(*x, *m, *v)),
            );
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(data: &[f32], dim: usize) -> impl Iterator<Item = &[f32]> + Clone {
        data.chunks(dim)
    }

    #[test]
    fn statistics_after_one_batch_match_the_batch_moments() {
        let mut sut = ObsNormalizer::new(2, true);
        let data = [1.0, 10.0, 3.0, 20.0, 5.0, 30.0];
        sut.update(rows(&data, 2));
        // The pseudo-count of 1e-4 pulls the moments by about 1e-4 relative.
        assert!((sut.mean[0] - 3.0).abs() < 1e-3);
        assert!((sut.mean[1] - 20.0).abs() < 1e-2);
        assert!((sut.var[0] - 8.0 / 3.0).abs() < 1e-2);
        assert!((sut.count - 3.0001).abs() < 1e-12);
    }

    #[test]
    fn two_batches_merge_to_the_moments_of_their_union() {
        let mut split = ObsNormalizer::new(1, true);
        split.update(rows(&[1.0, 2.0, 3.0], 1));
        split.update(rows(&[10.0, 20.0], 1));
        let mut whole = ObsNormalizer::new(1, true);
        whole.update(rows(&[1.0, 2.0, 3.0, 10.0, 20.0], 1));
        assert!((split.mean[0] - whole.mean[0]).abs() < 1e-9);
        assert!((split.var[0] - whole.var[0]).abs() < 1e-9);
    }

    #[test]
    fn normalised_values_are_standardised_and_clipped_at_ten() {
        let mut sut = ObsNormalizer::new(1, true);
        sut.update(rows(&[-1.0, 1.0, -1.0, 1.0], 1));
        let out = sut.normalize_rows(rows(&[1.0, 100.0], 1));
        assert!((out[0] - 1.0).abs() < 1e-3);
        assert_eq!(out[1], shared::policy::OBS_CLIP);
    }

    #[test]
    fn disabled_normaliser_is_the_identity_and_ignores_updates() {
        let mut sut = ObsNormalizer::new(2, false);
        sut.update(rows(&[5.0, 5.0, 7.0, 7.0], 2));
        assert_eq!(
            sut.normalize_rows(rows(&[123.0, -456.0], 2)),
            vec![123.0, -456.0]
        );
        assert_eq!(sut.mean_f32(), vec![0.0, 0.0]);
        assert_eq!(sut.var_f32(), vec![1.0, 1.0]);
    }

    #[test]
    fn a_frozen_normaliser_keeps_its_statistics() {
        let mut sut = ObsNormalizer::new(1, true);
        sut.update(rows(&[1.0, 3.0], 1));
        sut.freeze();
        let before = sut.clone();
        sut.update(rows(&[100.0, 300.0], 1));
        assert_eq!(sut, before);
        assert!(sut.is_frozen());
    }

    #[test]
    fn empty_batch_leaves_statistics_unchanged() {
        let mut sut = ObsNormalizer::new(2, true);
        let before = sut.clone();
        sut.update(rows(&[], 2));
        assert_eq!(sut, before);
    }
}
