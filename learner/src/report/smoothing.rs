//! The learning curve's smoothing: [`smoothing_window`] picks the window from the episode count
//! and [`centred_window_stats`] gives, per episode, the [`WindowStats`] (mean and standard
//! deviation) of the returns in a centred window, truncated at both ends of the run.

/// Smallest smoothing window (episodes).
pub const MIN_WINDOW: usize = 5;
/// Share of the episodes one window spans.
pub const WINDOW_FRACTION: f64 = 0.05;

/// Mean and population standard deviation of the values in one window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowStats {
    /// Mean of the window.
    pub mean: f64,
    /// Population standard deviation of the window (divides by the window's length).
    pub std: f64,
}

/// Window length for `n_episodes` episodes: 5 % of them, rounded, and at least [`MIN_WINDOW`].
pub fn smoothing_window(n_episodes: usize) -> usize {
    ((n_episodes as f64 * WINDOW_FRACTION).round() as usize).max(MIN_WINDOW)
}

/// For every index `i`, the stats of `values[i - (window - 1) / 2 ..= i + window / 2]`, cut to
/// the slice's bounds (a window of 0 counts as 1).
pub fn centred_window_stats(values: &[f64], window: usize) -> Vec<WindowStats> {
    let window = window.max(1);
    let (before, after) = ((window - 1) / 2, window / 2);
    (0..values.len())
        .map(|i| {
            let start = i.saturating_sub(before);
            let end = (i + after + 1).min(values.len());
            stats(values.get(start..end).unwrap_or_default())
        })
        .collect()
}

/// For every index `i`, the mean of `values[i + 1 - window ..= i]`, cut at the start (a window
/// of 0 counts as 1): what the last `window` values looked like at each point.
pub fn trailing_means(values: &[f64], window: usize) -> Vec<f64> {
    let window = window.max(1);
    (0..values.len())
        .map(|i| {
            stats(
                values
                    .get((i + 1).saturating_sub(window)..=i)
                    .unwrap_or_default(),
            )
            .mean
        })
        .collect()
}

fn stats(window: &[f64]) -> WindowStats {
    let n = window.len().max(1) as f64;
    let mean = window.iter().sum::<f64>() / n;
    let variance = window.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    WindowStats {
        mean,
        std: variance.sqrt(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trailing_means_look_back_over_the_window() {
        assert_eq!(
            trailing_means(&[1.0, 0.0, 1.0, 1.0], 2),
            [1.0, 0.5, 0.5, 1.0]
        );
        assert_eq!(trailing_means(&[], 3), Vec::<f64>::new());
    }

    fn assert_close(sut: &[WindowStats], expected: &[(f64, f64)]) {
        assert_eq!(sut.len(), expected.len());
        for (i, (s, &(mean, std))) in sut.iter().zip(expected).enumerate() {
            assert!(
                (s.mean - mean).abs() < 1e-12 && (s.std - std).abs() < 1e-12,
                "index {i}: got {s:?}, expected mean {mean} std {std}"
            );
        }
    }

    #[test]
    fn window_is_five_percent_of_the_episodes_and_at_least_five() {
        assert_eq!(smoothing_window(0), 5);
        assert_eq!(smoothing_window(40), 5);
        assert_eq!(smoothing_window(130), 7);
        assert_eq!(smoothing_window(3000), 150);
    }

    #[test]
    fn odd_window_is_centred_and_cut_at_the_ends() {
        // Window 3: [1,2], [1,2,3], [2,3,5], [3,5].
        let sut = centred_window_stats(&[1.0, 2.0, 3.0, 5.0], 3);
        let s = |v: f64| v.sqrt();
        assert_close(
            &sut,
            &[
                (1.5, 0.5),
                (2.0, s(2.0 / 3.0)),
                (10.0 / 3.0, s(14.0 / 9.0)),
                (4.0, 1.0),
            ],
        );
    }

    #[test]
    fn even_window_reaches_one_further_ahead() {
        // Window 2: [i, i+1], the last alone.
        let sut = centred_window_stats(&[0.0, 4.0, 8.0], 2);
        assert_close(&sut, &[(2.0, 2.0), (6.0, 2.0), (8.0, 0.0)]);
    }

    #[test]
    fn constant_returns_have_no_spread_and_empty_input_gives_nothing() {
        let sut = centred_window_stats(&[7.0; 6], 5);
        assert_close(&sut, &[(7.0, 0.0); 6]);
        assert!(centred_window_stats(&[], 5).is_empty());
        assert_close(&centred_window_stats(&[3.0], 0), &[(3.0, 0.0)]);
    }
}
