//! Recorder dropouts in a clip: [`has_dropout`].
//!
//! A host xrun loses whole periods of 64-512 frames; drivers fill them with digital zeros (or
//! drop them, and the loop's clip leaves zeros where nothing arrived). A live microphone never
//! delivers [`MIN_DROPOUT_SAMPLES`] exact zeros in a row: its noise floor and DC offset keep
//! the converter's output off zero. So a run of at least that many zeros with sound on both
//! sides is a dropout. Zeros at the clip's start or end are not counted: the loop flags a clip
//! that started late or ended early itself.

/// Shortest run of exact zeros taken as a dropout (samples): the shortest xrun period.
pub const MIN_DROPOUT_SAMPLES: usize = 64;

/// True when `samples` holds a run of at least [`MIN_DROPOUT_SAMPLES`] exact zeros between
/// non-zero samples. Allocates nothing.
pub fn has_dropout(samples: &[f32]) -> bool {
    let Some(first) = samples.iter().position(|&s| s != 0.0) else {
        return false;
    };
    let mut run = 0usize;
    for &s in samples.iter().skip(first) {
        if s == 0.0 {
            run += 1;
        } else {
            if run >= MIN_DROPOUT_SAMPLES {
                return true;
            }
            run = 0;
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    fn noise(len: usize) -> Vec<f32> {
        (0..len)
            .map(|n| 1e-3 * ((n * 7919) % 13) as f32 - 6e-3)
            .collect()
    }

    #[test]
    fn a_zero_run_inside_the_clip_is_a_dropout() {
        let mut sut = noise(4_000);
        sut[1_000..1_000 + MIN_DROPOUT_SAMPLES].fill(0.0);
        assert!(has_dropout(&sut));
    }

    #[test]
    fn a_shorter_zero_run_is_not() {
        let mut sut = noise(4_000);
        sut[1_000..1_000 + MIN_DROPOUT_SAMPLES - 1].fill(0.0);
        assert!(!has_dropout(&sut));
    }

    #[test]
    fn zeros_at_the_start_or_the_end_are_not_dropouts() {
        let mut sut = noise(4_000);
        sut[..500].fill(0.0);
        sut[3_500..].fill(0.0);
        assert!(!has_dropout(&sut));
        assert!(!has_dropout(&[0.0; 1_000]));
        assert!(!has_dropout(&[]));
    }
}
