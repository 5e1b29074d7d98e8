//! Seeded random streams: one [`ChaCha8Rng`] per subsystem and purpose, named by [`Stream`].
//!
//! A stream's key is `hash(seed, stream id, episode)`, so adding a new noise source leaves every
//! other stream unchanged, and an episode's draws do not depend on how many numbers earlier
//! episodes consumed. [`Draw`] turns a settings [`Span`] into a value (uniform when
//! randomising, nominal otherwise). Gaussian numbers use Box-Muller over `libm`, so the bits do
//! not depend on the platform's maths library.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared::config::sim::Span;

/// The purpose of a random stream; the discriminant is its stable id.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Stream {
    /// Session draws of the finger and link.
    SessionFinger = 1,
    /// Session draws of the contact and pad.
    SessionPad = 2,
    /// Session draws of room and microphone.
    SessionRoom = 3,
    /// Session draws of the background sound.
    SessionAmbience = 4,
    /// Session draws of the motor noise.
    SessionMotor = 5,
    /// Session draws of the recorder faults.
    SessionFaults = 6,
    /// Episode draws of the finger's dynamics and pad drift.
    EpisodeFinger = 11,
    /// Per-command latency jitter and sensor noise.
    EpisodeLink = 12,
    /// Impact events (bumps) and attack noise offsets.
    EpisodePad = 13,
    /// Episode gain and latency jitter.
    EpisodeMic = 14,
    /// Transient arrivals and their shapes, noise offsets.
    EpisodeAmbience = 15,
    /// Motor wobble and clicks.
    EpisodeMotor = 16,
    /// Dropouts and CRC clicks.
    EpisodeFaults = 17,
    /// The beat times and levels of a generated reference.
    GeneratedBeats = 21,
}

fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = x;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The stream `stream` of episode `episode` (sessions use episode 0) for the run seed `seed`.
pub(crate) fn stream_rng(seed: u64, stream: Stream, episode: u64) -> ChaCha8Rng {
    let mut state = splitmix64(seed) ^ splitmix64(0xA5A5_0000 ^ stream as u64);
    state = splitmix64(state ^ splitmix64(episode.wrapping_mul(0x2545_F491_4F6C_DD1D)));
    let mut key = [0u8; 32];
    for chunk in key.chunks_exact_mut(8) {
        state = splitmix64(state);
        chunk.copy_from_slice(&state.to_le_bytes());
    }
    ChaCha8Rng::from_seed(key)
}

/// A uniform number in `[lo, hi)`.
pub(crate) fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

/// A standard normal number (Box-Muller over `libm`).
pub(crate) fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1 = 1.0 - rng.random::<f64>();
    let u2 = rng.random::<f64>();
    libm::sqrt(-2.0 * libm::log(u1)) * libm::cos(std::f64::consts::TAU * u2)
}

/// An exponential waiting time with the given rate (per unit); infinite for a zero rate.
pub(crate) fn exponential(rng: &mut ChaCha8Rng, rate: f64) -> f64 {
    if rate <= 0.0 {
        return f64::INFINITY;
    }
    -libm::log(1.0 - rng.random::<f64>()) / rate
}

/// True with probability `p`.
pub(crate) fn chance(rng: &mut ChaCha8Rng, p: f64) -> bool {
    rng.random::<f64>() < p
}

/// Draws session values from spans: uniform in `[min, max]` when randomising, else nominal.
pub(crate) struct Draw<'a> {
    rng: &'a mut ChaCha8Rng,
    randomize: bool,
}

impl<'a> Draw<'a> {
    /// A drawer over `rng`.
    pub(crate) fn new(rng: &'a mut ChaCha8Rng, randomize: bool) -> Self {
        Self { rng, randomize }
    }

    /// The value of `span` for this session.
    pub(crate) fn span(&mut self, span: Span) -> f64 {
        // The number is consumed either way, so switching randomisation keeps streams aligned.
        let u = self.rng.random::<f64>();
        if self.randomize {
            span.min + (span.max - span.min) * u
        } else {
            span.nominal
        }
    }

    /// Whether randomisation is on.
    pub(crate) fn randomizing(&self) -> bool {
        self.randomize
    }

    /// The underlying stream, for event draws that happen in both modes.
    pub(crate) fn rng(&mut self) -> &mut ChaCha8Rng {
        self.rng
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_key_gives_same_numbers_and_other_keys_differ() {
        let a: u64 = stream_rng(7, Stream::SessionPad, 0).random();
        let b: u64 = stream_rng(7, Stream::SessionPad, 0).random();
        let c: u64 = stream_rng(8, Stream::SessionPad, 0).random();
        let d: u64 = stream_rng(7, Stream::SessionRoom, 0).random();
        let e: u64 = stream_rng(7, Stream::SessionPad, 1).random();
        assert_eq!(a, b);
        assert!(a != c && a != d && a != e);
    }

    #[test]
    fn normal_numbers_have_unit_variance() {
        let mut rng = stream_rng(1, Stream::EpisodeLink, 0);
        let n = 20_000;
        let xs: Vec<f64> = (0..n).map(|_| normal(&mut rng)).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.03, "{mean}");
        assert!((var - 1.0).abs() < 0.05, "{var}");
    }

    #[test]
    fn draw_uses_nominal_without_randomisation_and_the_range_with_it() {
        let span = Span::new(2.0, 1.0, 3.0);
        let mut rng = stream_rng(1, Stream::SessionFinger, 0);
        assert_eq!(Draw::new(&mut rng, false).span(span), 2.0);
        let mut draw = Draw::new(&mut rng, true);
        let values: Vec<f64> = (0..100).map(|_| draw.span(span)).collect();
        assert!(values.iter().all(|v| (1.0..=3.0).contains(v)));
        assert!(values.iter().any(|v| (v - 2.0).abs() > 0.5));
    }

    #[test]
    fn zero_rate_never_arrives() {
        let mut rng = stream_rng(1, Stream::EpisodeFaults, 0);
        assert!(exponential(&mut rng, 0.0).is_infinite());
        assert!(exponential(&mut rng, 2.0).is_finite());
    }
}
