//! The whole-clip analysis: [`ClipAnalyzer`] turns samples into [`ClipFeatures`].
//!
//! The analyzer owns the FFT plan, the mel filterbank and every buffer, sized once for the
//! longest clip it will see, so scoring an episode re-plans nothing, and
//! [`ClipAnalyzer::analyze_into`] allocates nothing when the output was built by
//! [`ClipFeatures::with_capacity`] for that size.

use super::beat::{BeatCounter, BeatRule};
use super::db::power_to_db_in_place;
use super::frame::{frame_count, frame_time_s};
use super::mel::MelFilterbank;
use super::onset::{PeakPicker, onset_envelope_into};
use super::rms::{frame_rms_db_in_place, frame_rms_into, peak_dbfs};
use super::stft::{N_BINS, PowerSpectrum};
use super::{FeatureError, N_MELS, check_sample_rate, first_non_finite};

/// Everything soundtap measures on one clip. Frame `t` is centred on sample `512 t`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ClipFeatures {
    /// Sample rate of the clip (Hz).
    pub sample_rate_hz: u32,
    /// Length of the clip (samples).
    pub len_samples: usize,
    /// librosa's `onset_strength` per frame (mean positive dB rise per mel band).
    pub onset_env: Vec<f64>,
    /// librosa's `onset_detect` frames, ascending (spurious ones included, as librosa reports).
    pub onset_frames: Vec<usize>,
    /// The same onsets in seconds (`frame * 512 / sr`).
    pub onset_times_s: Vec<f64>,
    /// librosa's `feature.rms` per frame (linear, full scale 1).
    pub rms: Vec<f64>,
    /// librosa's `amplitude_to_db(rms)` per frame (dBFS, floored at the clip max - 80 dB).
    pub rms_db: Vec<f64>,
    /// Peak sample level (dBFS, floored at -100).
    pub peak_dbfs: f64,
    /// The onsets [`BeatCounter`] keeps as real taps (a subset of `onset_frames`).
    pub beat_frames: Vec<usize>,
    /// The beats in seconds.
    pub beat_times_s: Vec<f64>,
    /// The noise floor the beat count measured (dBFS).
    pub noise_floor_dbfs: f64,
}

impl ClipFeatures {
    /// Empty features with room for clips of up to `max_len_samples` samples.
    pub fn with_capacity(max_len_samples: usize) -> Self {
        let frames = frame_count(max_len_samples);
        Self {
            onset_env: Vec::with_capacity(frames),
            onset_frames: Vec::with_capacity(frames),
            onset_times_s: Vec::with_capacity(frames),
            rms: Vec::with_capacity(frames),
            rms_db: Vec::with_capacity(frames),
            beat_frames: Vec::with_capacity(frames),
            beat_times_s: Vec::with_capacity(frames),
            ..Self::default()
        }
    }

    /// Number of frames (`1 + len / 512`).
    pub fn n_frames(&self) -> usize {
        self.onset_env.len()
    }

    /// Number of beats: soundtap's beat count of the clip.
    pub fn beat_count(&self) -> usize {
        self.beat_frames.len()
    }

    /// Length of the clip (s).
    pub fn duration_s(&self) -> f64 {
        self.len_samples as f64 / f64::from(self.sample_rate_hz.max(1))
    }
}

/// Computes [`ClipFeatures`] with plans and scratch built once.
#[derive(Debug)]
pub struct ClipAnalyzer {
    sample_rate_hz: u32,
    max_len_samples: usize,
    spectrum: PowerSpectrum,
    mel: MelFilterbank,
    picker: PeakPicker,
    beats: BeatCounter,
    power: Box<[f64; N_BINS]>,
    log_mel: Vec<f64>,
    normalised: Vec<f32>,
}

impl ClipAnalyzer {
    /// An analyzer for clips of up to `max_len_samples` at `sample_rate_hz`, with the default
    /// [`BeatRule`].
    pub fn new(sample_rate_hz: u32, max_len_samples: usize) -> Result<Self, FeatureError> {
        check_sample_rate(sample_rate_hz)?;
        let frames = frame_count(max_len_samples);
        Ok(Self {
            sample_rate_hz,
            max_len_samples,
            spectrum: PowerSpectrum::new(),
            mel: MelFilterbank::new(sample_rate_hz, N_MELS),
            picker: PeakPicker::for_sample_rate(sample_rate_hz),
            beats: BeatCounter::new(sample_rate_hz, max_len_samples, BeatRule::default()),
            power: Box::new([0.0; N_BINS]),
            log_mel: vec![0.0; frames * N_MELS],
            normalised: Vec::with_capacity(frames),
        })
    }

    /// Sample rate the analyzer was built for (Hz).
    pub fn sample_rate_hz(&self) -> u32 {
        self.sample_rate_hz
    }

    /// Longest clip the analyzer accepts (samples).
    pub fn max_len_samples(&self) -> usize {
        self.max_len_samples
    }

    /// Analyses `samples` into newly allocated features.
    pub fn analyze(&mut self, samples: &[f32]) -> Result<ClipFeatures, FeatureError> {
        let mut out = ClipFeatures::with_capacity(samples.len().min(self.max_len_samples));
        self.analyze_into(samples, &mut out)?;
        Ok(out)
    }

    /// Analyses `samples` into `out`, reusing its buffers.
    pub fn analyze_into(
        &mut self,
        samples: &[f32],
        out: &mut ClipFeatures,
    ) -> Result<(), FeatureError> {
        self.onset_envelope_into(samples, &mut out.onset_env)?;
        out.sample_rate_hz = self.sample_rate_hz;
        out.len_samples = samples.len();
        self.picker
            .pick(&out.onset_env, &mut self.normalised, &mut out.onset_frames);
        frames_to_times(
            &out.onset_frames,
            self.sample_rate_hz,
            &mut out.onset_times_s,
        );
        frame_rms_into(samples, &mut out.rms);
        out.rms_db.clear();
        out.rms_db.extend_from_slice(&out.rms);
        frame_rms_db_in_place(&mut out.rms_db);
        out.peak_dbfs = peak_dbfs(samples);
        self.beats
            .count_into(samples, &out.onset_frames, &mut out.beat_frames);
        out.noise_floor_dbfs = self.beats.noise_floor_dbfs();
        frames_to_times(&out.beat_frames, self.sample_rate_hz, &mut out.beat_times_s);
        Ok(())
    }

    /// librosa's `onset_strength` of `samples` only, into `env` (`1 + len / 512` values).
    pub fn onset_envelope_into(
        &mut self,
        samples: &[f32],
        env: &mut Vec<f64>,
    ) -> Result<(), FeatureError> {
        if samples.len() > self.max_len_samples {
            return Err(FeatureError::TooLong {
                len_samples: samples.len(),
                max_len_samples: self.max_len_samples,
            });
        }
        if let Some(index) = first_non_finite(samples) {
            return Err(FeatureError::NonFinite { index });
        }
        let n_frames = frame_count(samples.len());
        let log_mel = &mut self.log_mel[..n_frames * N_MELS];
        for (frame, bands) in log_mel.chunks_exact_mut(N_MELS).enumerate() {
            self.spectrum.frame_power(samples, frame, &mut self.power);
            self.mel.apply(self.power.as_slice(), bands);
        }
        power_to_db_in_place(log_mel);
        onset_envelope_into(log_mel, N_MELS, env);
        Ok(())
    }
}

/// Frame indices to seconds, into `times_s`.
fn frames_to_times(frames: &[usize], sample_rate_hz: u32, times_s: &mut Vec<f64>) {
    times_s.clear();
    times_s.extend(frames.iter().map(|&t| frame_time_s(t, sample_rate_hz)));
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A decaying 400 Hz burst of peak `amplitude` starting at `at_s`, added to `clip`.
    fn add_tap(clip: &mut [f32], at_s: f64, amplitude: f32) {
        let start = (at_s * 44_100.0) as usize;
        for (n, s) in clip[start..].iter_mut().take(4_000).enumerate() {
            let t = n as f32 / 44_100.0;
            *s += amplitude * (-t / 0.01).exp() * (2.0 * std::f32::consts::PI * 400.0 * t).sin();
        }
    }

    fn noise(len: usize, amplitude: f32) -> Vec<f32> {
        let mut state: u32 = 99;
        (0..len)
            .map(|_| {
                state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                (state as f32 / u32::MAX as f32 * 2.0 - 1.0) * amplitude
            })
            .collect()
    }

    #[test]
    fn digital_silence_has_no_onsets_and_floor_levels() {
        let mut sut = ClipAnalyzer::new(44_100, 44_100).unwrap();
        let got = sut.analyze(&[0.0; 44_100]).unwrap();
        assert_eq!(got.n_frames(), 87);
        assert!(got.onset_env.iter().all(|&v| v == 0.0));
        assert!(got.onset_frames.is_empty());
        assert_eq!(got.beat_count(), 0);
        assert_eq!(got.peak_dbfs, -100.0);
        assert!(got.rms_db.iter().all(|&v| v == -100.0));
    }

    #[test]
    fn one_tap_in_noise_counts_one_beat_near_its_time() {
        let mut clip = noise(44_100, 0.001);
        add_tap(&mut clip, 0.3, 0.6);
        let mut sut = ClipAnalyzer::new(44_100, 44_100).unwrap();
        let got = sut.analyze(&clip).unwrap();
        assert_eq!(got.beat_count(), 1, "onsets {:?}", got.onset_frames);
        assert!((got.beat_times_s[0] - 0.3).abs() < 0.03);
    }

    #[test]
    fn two_taps_60_ms_apart_count_two() {
        let mut clip = noise(44_100, 0.001);
        add_tap(&mut clip, 0.30, 0.6);
        add_tap(&mut clip, 0.36, 0.6);
        let mut sut = ClipAnalyzer::new(44_100, 44_100).unwrap();
        let got = sut.analyze(&clip).unwrap();
        assert_eq!(got.beat_count(), 2, "onsets {:?}", got.onset_frames);
    }

    #[test]
    fn analyze_into_reuses_buffers_and_equals_analyze() {
        let mut clip = noise(44_100, 0.001);
        add_tap(&mut clip, 0.5, 0.4);
        let mut sut = ClipAnalyzer::new(44_100, 44_100).unwrap();
        let fresh = sut.analyze(&clip).unwrap();
        let mut reused = ClipFeatures::with_capacity(44_100);
        sut.analyze_into(&noise(20_000, 0.1), &mut reused).unwrap();
        sut.analyze_into(&clip, &mut reused).unwrap();
        assert_eq!(fresh, reused);
    }

    #[test]
    fn too_long_and_non_finite_clips_are_errors() {
        let mut sut = ClipAnalyzer::new(44_100, 1_000).unwrap();
        assert_eq!(
            sut.analyze(&[0.0; 1_001]),
            Err(FeatureError::TooLong {
                len_samples: 1_001,
                max_len_samples: 1_000
            })
        );
        let mut clip = [0.0; 100];
        clip[42] = f32::NAN;
        assert_eq!(
            sut.analyze(&clip),
            Err(FeatureError::NonFinite { index: 42 })
        );
        assert!(matches!(
            ClipAnalyzer::new(100, 10),
            Err(FeatureError::SampleRate {
                sample_rate_hz: 100
            })
        ));
    }

    #[test]
    fn empty_clip_has_one_silent_frame() {
        let mut sut = ClipAnalyzer::new(44_100, 0).unwrap();
        let got = sut.analyze(&[]).unwrap();
        assert_eq!(got.onset_env, vec![0.0]);
        assert_eq!(got.rms_db, vec![-100.0]);
        assert_eq!(got.beat_count(), 0);
    }
}
