//! Eq. 3, the onset-timing term, scored once after the last step.
//!
//! - [`OnsetMatcher`]: matches generated onsets to reference onsets in order and scores them
//!   (soundtap's reading), into a [`TimingScore`] that also carries the evaluation's
//!   "mean absolute onset error of matched onsets".
//! - [`paper_timing_reward`]: the paper code's reading.
//!
//! # Matching
//! Onset times are given in ascending order, as onset detection returns them. The matcher finds
//! the order-preserving matching (no two pairs cross) that minimises
//! `sum of |t_generated - t_reference| over matched pairs + onset_miss_penalty_s * (missing + extra)`
//! by dynamic programming over the two lists (an edit distance, `O(n m)` time, `O(m)` memory for
//! `m` reference onsets). A pair further apart than twice the penalty is never matched: leaving
//! both unmatched costs less. Ties prefer matching.
//!
//! The timing error is then `mean |dt| over matched pairs (0 when none) + onset_miss_penalty_s *
//! (missing + extra)`, and the reward `exp(-error / timing_scale_s)`, in (0, 1]. Both lists
//! empty give error 0 and reward 1; a generated clip without onsets against a reference with `m`
//! gives error `m * onset_miss_penalty_s`, finite.

use super::decay;

/// How a generated clip's onsets line up with the reference's, and the timing term they earn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimingScore {
    /// Generated onsets matched to a reference onset.
    pub matched_pairs: usize,
    /// Reference onsets left unmatched.
    pub missing: usize,
    /// Generated onsets left unmatched.
    pub extra: usize,
    /// Mean absolute time difference of the matched pairs (s); `None` when nothing matched.
    pub mean_abs_error_s: Option<f64>,
    /// The timing term of eq. 3, unweighted.
    pub reward: f64,
}

impl TimingScore {
    /// The score of lists that could not be matched (a non-finite onset time): nothing matched,
    /// reward 0.
    fn unscorable(generated: usize, reference: usize) -> Self {
        Self {
            matched_pairs: 0,
            missing: reference,
            extra: generated,
            mean_abs_error_s: None,
            reward: 0.0,
        }
    }
}

/// One cell of the matching table: the best cost of matching two list prefixes, and how it got
/// there.
#[derive(Debug, Clone, Copy, Default)]
struct Cell {
    /// Total cost: matched |dt| plus the penalties (s).
    cost_s: f64,
    /// Pairs matched.
    matched: usize,
    /// Sum of |dt| over the matched pairs (s).
    sum_abs_dt_s: f64,
}

impl Cell {
    fn skipped(self, penalty_s: f64) -> Self {
        Self {
            cost_s: self.cost_s + penalty_s,
            ..self
        }
    }

    fn paired(self, abs_dt_s: f64) -> Self {
        Self {
            cost_s: self.cost_s + abs_dt_s,
            matched: self.matched + 1,
            sum_abs_dt_s: self.sum_abs_dt_s + abs_dt_s,
        }
    }
}

/// Scores eq. 3 by order-preserving onset matching (see the module docs), reusing one row of
/// scratch between episodes.
#[derive(Debug, Clone, Default)]
pub struct OnsetMatcher {
    row: Vec<Cell>,
}

impl OnsetMatcher {
    /// A matcher that scores references of up to `reference_onsets` onsets without allocating;
    /// a longer reference grows the scratch once.
    pub fn with_capacity(reference_onsets: usize) -> Self {
        Self {
            row: Vec::with_capacity(reference_onsets + 1),
        }
    }

    /// Matches `generated_s` to `reference_s` (onset times in s, ascending) and scores eq. 3.
    ///
    /// Any non-finite onset time makes the lists unscorable: nothing matched, reward 0.
    pub fn score(
        &mut self,
        generated_s: &[f64],
        reference_s: &[f64],
        miss_penalty_s: f64,
        timing_scale_s: f64,
    ) -> TimingScore {
        let all_finite = generated_s.iter().chain(reference_s).all(|t| t.is_finite());
        if !all_finite {
            return TimingScore::unscorable(generated_s.len(), reference_s.len());
        }
        let best = self.best_matching(generated_s, reference_s, miss_penalty_s);
        let unmatched = generated_s.len() + reference_s.len() - 2 * best.matched;
        let mean_abs_error_s = (best.matched > 0).then(|| best.sum_abs_dt_s / best.matched as f64);
        let error_s = mean_abs_error_s.unwrap_or(0.0) + miss_penalty_s * unmatched as f64;
        TimingScore {
            matched_pairs: best.matched,
            missing: reference_s.len() - best.matched,
            extra: generated_s.len() - best.matched,
            mean_abs_error_s,
            reward: decay(error_s, timing_scale_s),
        }
    }

    /// The last cell of the edit-distance table, computed one generated onset (row) at a time.
    fn best_matching(&mut self, generated_s: &[f64], reference_s: &[f64], penalty_s: f64) -> Cell {
        self.row.clear();
        // Row 0: every reference onset so far is missing.
        let mut missing = Cell::default();
        self.row.push(missing);
        for _ in reference_s {
            missing = missing.skipped(penalty_s);
            self.row.push(missing);
        }
        for &generated in generated_s {
            let Some((first, rest)) = self.row.split_first_mut() else {
                break;
            };
            // `diag` is the previous row's cell left of the current column.
            let mut diag = *first;
            let mut left = first.skipped(penalty_s);
            *first = left;
            for (cell, &reference) in rest.iter_mut().zip(reference_s) {
                let up = *cell;
                let paired = diag.paired((generated - reference).abs());
                let extra = up.skipped(penalty_s);
                let missing = left.skipped(penalty_s);
                let mut best = paired;
                if extra.cost_s < best.cost_s {
                    best = extra;
                }
                if missing.cost_s < best.cost_s {
                    best = missing;
                }
                diag = up;
                *cell = best;
                left = best;
            }
        }
        self.row.last().copied().unwrap_or_default()
    }
}

/// The paper code's eq. 3: `exp(-||t_generated - t_reference|| / timing_scale_s)`, the Euclidean
/// distance between the two onset-time vectors paired by index. The paper code crashed when the
/// counts differ; here that case (and any non-finite time) scores 0.
pub fn paper_timing_reward(generated_s: &[f64], reference_s: &[f64], timing_scale_s: f64) -> f64 {
    if generated_s.len() != reference_s.len() {
        return 0.0;
    }
    let squared_s2: f64 = generated_s
        .iter()
        .zip(reference_s)
        .map(|(g, r)| (g - r) * (g - r))
        .sum();
    decay(squared_s2.sqrt(), timing_scale_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    const PENALTY_S: f64 = 0.1;
    const SCALE_S: f64 = 0.02;

    fn score(generated_s: &[f64], reference_s: &[f64]) -> TimingScore {
        OnsetMatcher::with_capacity(4).score(generated_s, reference_s, PENALTY_S, SCALE_S)
    }

    fn assert_close(actual: f64, expected: f64) {
        assert!((actual - expected).abs() < 1e-12, "{actual} != {expected}");
    }

    #[test]
    fn identical_onsets_earn_the_full_reward() {
        let sut = score(&[0.255, 0.65], &[0.255, 0.65]);
        assert_eq!(sut.matched_pairs, 2);
        assert_eq!(sut.mean_abs_error_s, Some(0.0));
        assert_eq!(sut.reward, 1.0);
    }

    #[test]
    fn five_ms_late_onset_earns_exp_of_minus_a_quarter() {
        let sut = score(&[0.26], &[0.255]);
        assert_eq!(sut.matched_pairs, 1);
        assert_close(sut.mean_abs_error_s.unwrap(), 0.005);
        assert_close(sut.reward, 0.778_800_783_071_404_9);
    }

    #[test]
    fn mean_error_averages_the_matched_pairs() {
        let sut = score(&[0.20, 0.66], &[0.25, 0.65]);
        assert_eq!(sut.matched_pairs, 2);
        assert_close(sut.mean_abs_error_s.unwrap(), 0.03);
        assert_close(sut.reward, (-0.03f64 / SCALE_S).exp());
    }

    #[test]
    fn no_generated_onsets_against_two_reference_onsets_is_finite() {
        let sut = score(&[], &[0.255, 0.65]);
        assert_eq!(
            sut,
            TimingScore {
                matched_pairs: 0,
                missing: 2,
                extra: 0,
                mean_abs_error_s: None,
                reward: (-0.2f64 / SCALE_S).exp(),
            }
        );
        assert_close(sut.reward, 4.539_992_976_248_485_4e-5);
    }

    #[test]
    fn extra_onset_costs_one_penalty() {
        let sut = score(&[0.25, 0.5], &[0.25]);
        assert_eq!((sut.matched_pairs, sut.missing, sut.extra), (1, 0, 1));
        assert_close(sut.reward, 0.006_737_946_999_085_467);
    }

    #[test]
    fn onsets_further_apart_than_two_penalties_stay_unmatched() {
        let sut = score(&[0.5], &[0.25]);
        assert_eq!((sut.matched_pairs, sut.missing, sut.extra), (0, 1, 1));
        assert_eq!(sut.mean_abs_error_s, None);
        assert_close(sut.reward, (-0.2f64 / SCALE_S).exp());
    }

    #[test]
    fn a_larger_penalty_lets_distant_onsets_match() {
        let sut = OnsetMatcher::default().score(&[0.5], &[0.25], 0.2, SCALE_S);
        assert_eq!(sut.matched_pairs, 1);
        assert_close(sut.mean_abs_error_s.unwrap(), 0.25);
    }

    #[test]
    fn matching_is_optimal_not_greedy_from_the_first_onset() {
        // Greedy matching would pair 0.6 with 0.25; the optimum pairs it with 0.6.
        let sut = score(&[0.6], &[0.25, 0.6]);
        assert_eq!((sut.matched_pairs, sut.missing, sut.extra), (1, 1, 0));
        assert_eq!(sut.mean_abs_error_s, Some(0.0));
        assert_close(sut.reward, (-0.1f64 / SCALE_S).exp());
    }

    #[test]
    fn a_pair_exactly_two_penalties_apart_is_matched() {
        // Pairing and leaving both unmatched cost the same 0.5 s; ties prefer matching.
        let sut = OnsetMatcher::default().score(&[0.75], &[0.25], 0.25, SCALE_S);
        assert_eq!((sut.matched_pairs, sut.missing, sut.extra), (1, 0, 0));
        assert_eq!(sut.mean_abs_error_s, Some(0.5));
    }

    #[test]
    fn both_lists_empty_earn_the_full_reward() {
        let sut = score(&[], &[]);
        assert_eq!(sut.matched_pairs, 0);
        assert_eq!(sut.reward, 1.0);
    }

    #[test]
    fn non_finite_onset_times_score_zero() {
        for (generated, reference) in [
            (vec![f64::NAN], vec![0.25]),
            (vec![0.25], vec![f64::INFINITY]),
        ] {
            let sut = score(&generated, &reference);
            assert_eq!(sut.reward, 0.0);
            assert_eq!(sut.matched_pairs, 0);
            assert_eq!(sut.mean_abs_error_s, None);
        }
    }

    #[test]
    fn a_reused_matcher_scores_like_a_fresh_one() {
        let mut sut = OnsetMatcher::with_capacity(1);
        let cases: [(&[f64], &[f64]); 3] = [
            (&[0.1, 0.4, 0.7], &[0.12, 0.38, 0.5, 0.71]),
            (&[0.26], &[0.255]),
            (&[], &[0.3, 0.6]),
        ];
        for (generated, reference) in cases {
            let fresh = OnsetMatcher::default().score(generated, reference, PENALTY_S, SCALE_S);
            assert_eq!(sut.score(generated, reference, PENALTY_S, SCALE_S), fresh);
        }
    }

    #[test]
    fn paper_timing_uses_the_euclidean_distance_of_the_onset_vectors() {
        let sut = paper_timing_reward(&[0.30, 0.62], &[0.255, 0.65], 1.0);
        assert_close(sut, 0.947_353_217_937_235_7);
    }

    #[test]
    fn paper_timing_of_unequal_counts_is_zero() {
        assert_eq!(paper_timing_reward(&[0.3], &[0.255, 0.65], 1.0), 0.0);
    }

    #[test]
    fn paper_timing_of_a_nan_onset_is_zero() {
        assert_eq!(paper_timing_reward(&[f64::NAN], &[0.255], 1.0), 0.0);
    }
}
