//! The room's background at the converter (dBFS): [`AmbienceParams`] and [`Ambience`].
//!
//! | Part | Model |
//! |---|---|
//! | Floor | brown rumble under 200 Hz, pink noise 13 dB lower, a white preamp floor 10 dB under that; one premixed noise bank |
//! | Static lines | 0-3 steady tones (30-2000 Hz, whole hertz); nominally the measured 32 Hz and 678 Hz |
//! | Mains hum | with a per-session probability: 50 or 60 Hz and 4 harmonics |
//! | Transients | Poisson arrivals of doors, voices, clicks and buzzes (see `transient`) |

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use shared::config::sim::AmbienceSim;

use super::noise_bank::{BankReader, NoiseBanks};
use super::stream::{Draw, chance, exponential, uniform};
use super::timebase::{FS, SAMPLE_RATE_HZ, SUBSTEP_SAMPLES};
use super::transient::{Transient, TransientKind};

const MAX_TONES: usize = 8;
const HUM_HARMONICS: usize = 5;
const NOMINAL_LINES_HZ: [f64; 3] = [32.0, 678.0, 1250.0];
const MAX_TRANSIENTS: usize = 2;

/// The background's session values.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct AmbienceParams {
    /// Floor RMS (full scale).
    pub floor_amp: f32,
    /// Steady tones: frequency (Hz) and RMS (full scale).
    pub tones: Vec<(f64, f64)>,
    /// Whether this session has mains hum.
    pub hum: bool,
    /// Transient arrivals per second.
    pub transient_rate_per_s: f64,
}

impl AmbienceParams {
    /// Session values.
    pub(crate) fn draw(ambience: &AmbienceSim, draw: &mut Draw<'_>) -> Self {
        let floor = libm::pow(10.0, draw.span(ambience.floor_dbfs) / 20.0);
        let count = draw.span(ambience.static_lines).round().clamp(0.0, 3.0) as usize;
        let mut tones = Vec::with_capacity(MAX_TONES);
        for i in 0..count {
            let level = draw.span(ambience.line_level_dbfs);
            let freq = if draw.randomizing() {
                libm::exp(uniform(draw.rng(), libm::log(30.0), libm::log(2000.0)))
            } else {
                NOMINAL_LINES_HZ.get(i).copied().unwrap_or(1000.0)
            };
            tones.push((freq, libm::pow(10.0, level / 20.0)));
        }
        let hum = chance(draw.rng(), ambience.hum_probability);
        let mains = if draw.rng().random::<bool>() {
            50.0
        } else {
            60.0
        };
        let hum_level = draw.span(ambience.hum_level_dbfs);
        if hum {
            for k in 0..HUM_HARMONICS {
                let db = hum_level - 4.0 * k as f64;
                tones.push((mains * (k + 1) as f64, libm::pow(10.0, db / 20.0)));
            }
        }
        Self {
            floor_amp: floor as f32,
            tones,
            hum,
            transient_rate_per_s: draw.span(ambience.transient_rate_per_s),
        }
    }
}

/// Steady tones, rendered once per session into a one-second loop: each tone is rounded to a
/// whole number of hertz so the loop is seamless, and the background then costs one read.
#[derive(Debug, Clone, PartialEq)]
struct ToneBed {
    samples: Vec<f32>,
    pos: usize,
}

impl ToneBed {
    fn new(tones: &[(f64, f64)], rng: &mut ChaCha8Rng) -> Self {
        let len = SAMPLE_RATE_HZ as usize;
        let mut samples = vec![0.0f32; if tones.is_empty() { 0 } else { len }];
        for (freq, rms) in tones.iter().take(MAX_TONES) {
            let cycles = freq.round().max(1.0);
            let phase = uniform(rng, 0.0, std::f64::consts::TAU);
            let amp = rms * std::f64::consts::SQRT_2;
            for (n, x) in samples.iter_mut().enumerate() {
                let w = std::f64::consts::TAU * cycles * n as f64 / len as f64;
                *x += (amp * libm::sin(w + phase)) as f32;
            }
        }
        Self { samples, pos: 0 }
    }

    fn add(&mut self, out: &mut [f32; SUBSTEP_SAMPLES]) {
        let len = self.samples.len();
        if len == 0 {
            return;
        }
        for o in out.iter_mut() {
            *o += self.samples.get(self.pos).copied().unwrap_or(0.0);
            self.pos += 1;
            if self.pos == len {
                self.pos = 0;
            }
        }
    }
}

/// A transient that has started: its kind, first sample and length.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct TransientStart {
    /// Its kind.
    pub kind: TransientKind,
    /// First sample.
    pub sample: u64,
    /// Length (samples).
    pub len: u64,
}

/// Floor, tones, hum and transients.
#[derive(Debug, Clone)]
pub(crate) struct Ambience {
    params: AmbienceParams,
    tones: ToneBed,
    floor: BankReader,
    transients: [Option<Transient>; MAX_TRANSIENTS],
    next_arrival: f64,
    rng: ChaCha8Rng,
}

impl Ambience {
    /// The background for a session; `rng` drives this episode's events, from `first_sample`.
    pub(crate) fn new(params: AmbienceParams, mut rng: ChaCha8Rng, first_sample: u64) -> Self {
        let tones = ToneBed::new(&params.tones, &mut rng);
        let floor = BankReader::random(&mut rng);
        let mut ambience = Self {
            params,
            tones,
            floor,
            transients: [None, None],
            next_arrival: f64::INFINITY,
            rng,
        };
        ambience.next_arrival = first_sample as f64 + ambience.wait_samples();
        ambience
    }

    /// Starts a new episode's events from `first_sample` (steady parts continue).
    pub(crate) fn begin_episode(&mut self, rng: ChaCha8Rng, first_sample: u64) {
        self.rng = rng;
        self.floor = BankReader::random(&mut self.rng);
        self.transients = [None, None];
        self.next_arrival = first_sample as f64 + self.wait_samples();
    }

    fn wait_samples(&mut self) -> f64 {
        exponential(&mut self.rng, self.params.transient_rate_per_s) * FS
    }

    /// Starts a transient of `kind` now; returns its length (samples), or `None` when two are already playing.
    pub(crate) fn start_transient(&mut self, kind: TransientKind) -> Option<u64> {
        let slot = self.transients.iter_mut().find(|t| t.is_none())?;
        let transient = Transient::draw(kind, &mut self.rng);
        let len = transient.len_samples() as u64;
        *slot = Some(transient);
        Some(len)
    }

    /// Adds the background for the substep starting at `first_sample`; reports a transient that started.
    pub(crate) fn render(
        &mut self,
        first_sample: u64,
        out: &mut [f32; SUBSTEP_SAMPLES],
    ) -> Option<TransientStart> {
        let mut started = None;
        if first_sample as f64 >= self.next_arrival {
            let kind = TransientKind::ALL
                .get(self.rng.random_range(0..TransientKind::ALL.len()))
                .copied()
                .unwrap_or(TransientKind::Click);
            started = self.start_transient(kind).map(|len| TransientStart {
                kind,
                sample: first_sample,
                len,
            });
            self.next_arrival = first_sample as f64 + self.wait_samples();
        }
        let banks = NoiseBanks::get();
        let amp = self.params.floor_amp;
        for o in out.iter_mut() {
            *o += amp * self.floor.next(&banks.floor);
        }
        self.tones.add(out);
        for slot in self.transients.iter_mut() {
            if let Some(t) = slot.as_mut() {
                t.render(out);
                if t.is_done() {
                    *slot = None;
                }
            }
        }
        started
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::stream::{Stream, stream_rng};
    use shared::config::sim::SimSettings;

    fn sut(settings: &AmbienceSim) -> Ambience {
        let mut rng = stream_rng(9, Stream::SessionAmbience, 0);
        let params = AmbienceParams::draw(settings, &mut Draw::new(&mut rng, false));
        Ambience::new(params, stream_rng(9, Stream::EpisodeAmbience, 0), 0)
    }

    fn render(sut: &mut Ambience, seconds: f64) -> (Vec<f32>, Vec<TransientStart>) {
        let mut out = Vec::new();
        let mut starts = Vec::new();
        for s in 0..(seconds * FS) as usize / SUBSTEP_SAMPLES {
            let mut block = [0.0; SUBSTEP_SAMPLES];
            starts.extend(sut.render((s * SUBSTEP_SAMPLES) as u64, &mut block));
            out.extend_from_slice(&block);
        }
        (out, starts)
    }

    #[test]
    fn the_floor_sits_at_its_level() {
        let mut sut = sut(&SimSettings::paper().ambience);
        let (out, _) = render(&mut sut, 2.0);
        let rms =
            (out.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>() / out.len() as f64).sqrt();
        let db = 20.0 * rms.log10();
        assert!((db + 59.0).abs() < 1.5, "{db}");
    }

    #[test]
    fn transients_arrive_at_their_rate_and_are_reported() {
        let mut settings = SimSettings::paper().ambience;
        settings.transient_rate_per_s = shared::config::sim::Span::fixed(2.0);
        let mut sut = sut(&settings);
        let (_, starts) = render(&mut sut, 10.0);
        assert!((8..40).contains(&starts.len()), "{}", starts.len());
    }

    #[test]
    fn hum_appears_only_when_drawn() {
        let mut settings = SimSettings::paper().ambience;
        assert!(!sut(&settings).params.hum);
        settings.hum_probability = 1.0;
        assert!(sut(&settings).params.hum);
    }
}
