//! Recording a take from a microphone: [`record`] starts the input, counts down, then listens
//! for a set time, handing every tick's samples to a [`TakeObserver`] (the live meter), and
//! gives up on an input that delivers nothing for [`SILENT_INPUT_NS`]; [`Capture::cut`] cuts
//! the clip out of what it heard ([`select_clip`], by [`Trim`]). [`RecordingError`] says what
//! failed.
//!
//! The microphone is drained every [`TICK_NS`]: often enough for a live meter, and far less
//! than the sound card's ring holds (some 6 s, `CpalSettings::ring_blocks`).

use thiserror::Error;

use super::take::{TakeError, Trim, select_clip};
use super::{AudioError, AudioSource};
use crate::clock::Clock;

/// Meter refresh and drain period (ns).
pub const TICK_NS: u64 = 50_000_000;
/// Listening gives up when no audio arrives for this long (ns).
pub const SILENT_INPUT_NS: u64 = 3_000_000_000;

/// A take that failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum RecordingError {
    /// The input did not start.
    #[error("starting the microphone")]
    Start(#[source] AudioError),
    /// Draining the input failed.
    #[error("reading the microphone")]
    Read(#[source] AudioError),
    /// Nothing arrived for [`SILENT_INPUT_NS`] while listening.
    #[error("the microphone delivered no audio for {} s", SILENT_INPUT_NS / 1_000_000_000)]
    SilentInput,
    /// No clip can be cut from the capture.
    #[error(transparent)]
    Take(#[from] TakeError),
    /// The selected clip does not lie inside the capture.
    #[error("clip lies outside the capture")]
    ClipOutsideCapture,
}

/// How long a take counts down and listens.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TakeTiming {
    /// Countdown before listening starts (s); its audio is metered, not kept.
    pub countdown_s: f64,
    /// Listening time after the countdown (s): the capture holds this much audio.
    pub listen_s: f64,
}

/// What a take shows while it runs: a live meter, a test.
pub trait TakeObserver {
    /// A countdown tick: `left_s` before listening starts, and the samples of the tick.
    fn countdown(&mut self, left_s: f64, tick: &[f32]);
    /// The countdown is over: listening starts.
    fn listening_starts(&mut self);
    /// A listening tick's samples.
    fn listening(&mut self, tick: &[f32]);
}

/// What a take heard after its countdown.
#[derive(Debug, Clone, PartialEq)]
pub struct Capture {
    /// The samples, `listen_s` of them at the input's rate.
    pub samples: Vec<f32>,
    /// Sample rate of `samples` (Hz).
    pub sample_rate_hz: u32,
    /// Audio blocks lost while listening (the capture has gaps if this is not 0).
    pub lost_blocks: u64,
}

/// A clip cut from a [`Capture`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clip<'a> {
    /// The clip's samples.
    pub samples: &'a [f32],
    /// Onset of the tap inside the clip (s), with [`Trim::Tap`].
    pub onset_s: Option<f64>,
}

fn seconds_to_samples(seconds: f64, rate_hz: u32) -> usize {
    (seconds * f64::from(rate_hz)).round() as usize
}

fn seconds_to_ns(seconds: f64) -> u64 {
    (seconds * 1e9).round() as u64
}

/// Drains everything `mic` has into `tick`, then appends what fits under `limit` samples of
/// `kept` (when given).
fn drain_tick<A: AudioSource>(
    mic: &mut A,
    now_ns: u64,
    keep: Option<(&mut Vec<f32>, usize)>,
    tick: &mut Vec<f32>,
) -> Result<(), RecordingError> {
    tick.clear();
    mic.drain(now_ns, &mut |block| tick.extend_from_slice(block.samples))
        .map_err(RecordingError::Read)?;
    if let Some((kept, limit)) = keep {
        let room = limit.saturating_sub(kept.len());
        kept.extend(tick.iter().take(room));
    }
    Ok(())
}

/// Starts `mic`, counts down for `timing.countdown_s`, then keeps `timing.listen_s` of audio,
/// telling `observer` about every tick; stops `mic` when the capture is full.
pub fn record<A: AudioSource, C: Clock>(
    mic: &mut A,
    clock: &mut C,
    timing: TakeTiming,
    observer: &mut dyn TakeObserver,
) -> Result<Capture, RecordingError> {
    mic.start(clock.now_ns()).map_err(RecordingError::Start)?;
    let mut tick = Vec::new();
    let countdown_end_ns = clock
        .now_ns()
        .saturating_add(seconds_to_ns(timing.countdown_s));
    while clock.now_ns() < countdown_end_ns {
        let now_ns = clock.now_ns();
        let left_s = (countdown_end_ns - now_ns) as f64 * 1e-9;
        drain_tick(mic, now_ns, None, &mut tick)?;
        observer.countdown(left_s, &tick);
        clock.sleep_until_ns(now_ns.saturating_add(TICK_NS).min(countdown_end_ns));
    }

    let sample_rate_hz = mic.sample_rate_hz();
    let listen_len = seconds_to_samples(timing.listen_s, sample_rate_hz);
    let mut captured: Vec<f32> = Vec::with_capacity(listen_len);
    let lost_before = mic.stats().overruns;
    let mut last_audio_ns = clock.now_ns();
    observer.listening_starts();
    while captured.len() < listen_len {
        let now_ns = clock.now_ns();
        drain_tick(mic, now_ns, Some((&mut captured, listen_len)), &mut tick)?;
        if tick.is_empty() {
            if now_ns.saturating_sub(last_audio_ns) > SILENT_INPUT_NS {
                return Err(RecordingError::SilentInput);
            }
        } else {
            last_audio_ns = now_ns;
        }
        observer.listening(&tick);
        if captured.len() < listen_len {
            clock.sleep_until_ns(now_ns.saturating_add(TICK_NS));
        }
    }
    let lost_blocks = mic.stats().overruns.saturating_sub(lost_before);
    mic.stop();
    Ok(Capture {
        samples: captured,
        sample_rate_hz,
        lost_blocks,
    })
}

impl Capture {
    /// The clip of `duration_s` to keep, by `trim` (with [`Trim::Tap`], `pre_roll_s` before the
    /// tap's onset).
    pub fn cut(
        &self,
        trim: Trim,
        duration_s: f64,
        pre_roll_s: f64,
    ) -> Result<Clip<'_>, RecordingError> {
        let clip_len = seconds_to_samples(duration_s, self.sample_rate_hz);
        let pre_roll_len = seconds_to_samples(pre_roll_s, self.sample_rate_hz);
        let (start, onset) = select_clip(&self.samples, trim, clip_len, pre_roll_len)?;
        let samples = self
            .samples
            .get(start..start + clip_len)
            .ok_or(RecordingError::ClipOutsideCapture)?;
        Ok(Clip {
            samples,
            onset_s: onset.map(|i| i as f64 / f64::from(self.sample_rate_hz)),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::audio::{AudioStats, TimedBlock};
    use crate::clock::SimClock;

    const RATE_HZ: u32 = 1_000;

    /// An input delivering one sample per ms of the clock (its value the ms), none from
    /// `silent_from_ns` on.
    struct CountingMic {
        drained_to_ns: u64,
        silent_from_ns: u64,
        started: bool,
        stopped: bool,
        buffer: Vec<f32>,
    }

    impl CountingMic {
        fn new(silent_from_ns: u64) -> Self {
            Self {
                drained_to_ns: 0,
                silent_from_ns,
                started: false,
                stopped: false,
                buffer: Vec::new(),
            }
        }
    }

    impl AudioSource for CountingMic {
        fn sample_rate_hz(&self) -> u32 {
            RATE_HZ
        }

        fn start(&mut self, now_ns: u64) -> Result<(), AudioError> {
            self.started = true;
            self.drained_to_ns = now_ns;
            Ok(())
        }

        fn drain(
            &mut self,
            now_ns: u64,
            sink: &mut dyn FnMut(TimedBlock<'_>),
        ) -> Result<usize, AudioError> {
            if !self.started {
                return Err(AudioError::NotStarted);
            }
            let end_ns = now_ns.min(self.silent_from_ns).max(self.drained_to_ns);
            self.buffer = (self.drained_to_ns / 1_000_000..end_ns / 1_000_000)
                .map(|ms| ms as f32)
                .collect();
            let first_ns = self.drained_to_ns;
            self.drained_to_ns = end_ns;
            sink(TimedBlock {
                t_first_ns: first_ns,
                samples: &self.buffer,
            });
            Ok(self.buffer.len())
        }

        fn stop(&mut self) {
            self.stopped = true;
        }

        fn stats(&self) -> AudioStats {
            AudioStats::default()
        }
    }

    /// Counts the observer's calls.
    #[derive(Default)]
    struct Meter {
        countdown_ticks: usize,
        listening_started: bool,
        listening_samples: usize,
    }

    impl TakeObserver for Meter {
        fn countdown(&mut self, _left_s: f64, _tick: &[f32]) {
            self.countdown_ticks += 1;
        }

        fn listening_starts(&mut self) {
            self.listening_started = true;
        }

        fn listening(&mut self, tick: &[f32]) {
            self.listening_samples += tick.len();
        }
    }

    const TIMING: TakeTiming = TakeTiming {
        countdown_s: 1.0,
        listen_s: 0.5,
    };

    #[test]
    fn a_take_keeps_the_listening_time_after_the_countdown() {
        let mut clock = SimClock::new(0);
        let mut mic = CountingMic::new(u64::MAX);
        let mut meter = Meter::default();
        let sut = record(&mut mic, &mut clock, TIMING, &mut meter).unwrap();
        assert_eq!(sut.samples.len(), 500);
        // The first listening tick drains what arrived since the countdown's last tick.
        assert_eq!(sut.samples[0], 950.0);
        assert!(
            sut.samples.windows(2).all(|w| w[1] == w[0] + 1.0),
            "no gaps"
        );
        assert_eq!(sut.sample_rate_hz, RATE_HZ);
        assert_eq!(meter.countdown_ticks, 20);
        assert!(meter.listening_started);
        assert_eq!(meter.listening_samples, 500);
        assert!(mic.stopped);
    }

    #[test]
    fn an_input_that_falls_silent_ends_the_take() {
        let mut clock = SimClock::new(0);
        let mut mic = CountingMic::new(1_200_000_000);
        let timing = TakeTiming {
            listen_s: 10.0,
            ..TIMING
        };
        let err = record(&mut mic, &mut clock, timing, &mut Meter::default()).unwrap_err();
        assert_eq!(err, RecordingError::SilentInput);
        assert_eq!(err.to_string(), "the microphone delivered no audio for 3 s");
        assert!(clock.now_ns() > 1_200_000_000 + SILENT_INPUT_NS);
    }

    #[test]
    fn the_clip_is_cut_around_the_tap_with_its_onset_in_seconds() {
        let mut samples = vec![0.0f32; 3_000];
        samples[1_500] = 0.9;
        let capture = Capture {
            samples,
            sample_rate_hz: RATE_HZ,
            lost_blocks: 0,
        };
        let sut = capture.cut(Trim::Tap, 1.0, 0.25).unwrap();
        assert_eq!(sut.samples.len(), 1_000);
        assert_eq!(sut.samples[250], 0.9);
        assert_eq!(sut.onset_s, Some(0.25));
        let start = capture.cut(Trim::Start, 1.0, 0.25).unwrap();
        assert_eq!((start.samples.len(), start.onset_s), (1_000, None));
        let err = capture.cut(Trim::Start, 4.0, 0.0).unwrap_err();
        assert!(matches!(
            err,
            RecordingError::Take(TakeError::TooShort { .. })
        ));
    }
}
