//! The microphone as the control loop sees it: [`AudioSource`] delivering [`TimedBlock`]s.
//!
//! Every block carries the capture time of its first sample on the controller's clock, so the
//! loop can choose a step's window by capture time and input latency does not smear windows.
//!
//! [`recording`] records a take from a microphone (for `record`) and [`take`] cuts the
//! reference clip from it.

use thiserror::Error;

pub mod cpal_source;
pub mod recording;
pub mod ring;
pub mod take;

/// A run of consecutive samples and the controller-clock capture time of the first one.
#[derive(Debug, Clone, Copy)]
pub struct TimedBlock<'a> {
    /// Capture time of `samples[0]` (ns).
    pub t_first_ns: u64,
    /// Mono samples in [-1, 1].
    pub samples: &'a [f32],
}

/// Counters of what went wrong in capture.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AudioStats {
    /// Blocks lost because the ring between the capture thread and the loop was full.
    pub overruns: u64,
    /// Errors reported by the audio stream (xruns, device errors).
    pub stream_errors: u64,
}

/// A failure of the audio input. `Copy`, with no heap payload, so failing never allocates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum AudioError {
    /// No input device could be opened.
    #[error("no audio input device")]
    NoDevice,
    /// The stream stopped or reported an unrecoverable error.
    #[error("audio stream failed")]
    StreamFailed,
    /// `drain` was called before `start`.
    #[error("audio source not started")]
    NotStarted,
}

/// A microphone, real or simulated.
pub trait AudioSource {
    /// Sample rate of delivered blocks (Hz).
    fn sample_rate_hz(&self) -> u32;
    /// Starts capture.
    fn start(&mut self, now_ns: u64) -> Result<(), AudioError>;
    /// Hands every block captured and available by `now_ns` to `sink`, oldest first; returns the
    /// number of samples delivered.
    fn drain(
        &mut self,
        now_ns: u64,
        sink: &mut dyn FnMut(TimedBlock<'_>),
    ) -> Result<usize, AudioError>;
    /// Stops capture.
    fn stop(&mut self);
    /// Capture counters so far.
    fn stats(&self) -> AudioStats;
}

/// A boxed microphone is a microphone, so a command can choose the input at run time.
impl<A: AudioSource + ?Sized> AudioSource for Box<A> {
    fn sample_rate_hz(&self) -> u32 {
        (**self).sample_rate_hz()
    }

    fn start(&mut self, now_ns: u64) -> Result<(), AudioError> {
        (**self).start(now_ns)
    }

    fn drain(
        &mut self,
        now_ns: u64,
        sink: &mut dyn FnMut(TimedBlock<'_>),
    ) -> Result<usize, AudioError> {
        (**self).drain(now_ns, sink)
    }

    fn stop(&mut self) {
        (**self).stop();
    }

    fn stats(&self) -> AudioStats {
        (**self).stats()
    }
}
