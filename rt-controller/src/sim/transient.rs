//! External sounds of the room: [`TransientKind`] and [`Transient`], each rendered from its
//! own drawn shape (levels in dBFS at the converter).
//!
//! | Kind | Shape |
//! |---|---|
//! | Door slam | 60-200 Hz damped thump plus a rattling noise tail, 0.2-1 s, −30…−8 dBFS peak |
//! | Voice | f0 90-250 Hz harmonics under three formants, syllabic bursts, 0.3-2 s, −50…−28 dBFS RMS |
//! | Click | keyboard or mouse, 5-20 ms decaying noise, −55…−35 dBFS peak |
//! | Phone buzz | 150-250 Hz odd harmonics, gated, 0.5-1.5 s, −50…−35 dBFS RMS |

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::noise_bank::{BankReader, NoiseBanks, SineTable};
use super::stream::uniform;
use super::timebase::FS;

const VOICE_HARMONICS: usize = 16;

/// The kinds of external transient.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum TransientKind {
    /// A door slam: low thump and rattle.
    DoorSlam,
    /// Speech from someone in the room.
    Voice,
    /// A keyboard or mouse click.
    Click,
    /// A phone vibrating on the table.
    PhoneBuzz,
}

impl TransientKind {
    /// Every kind, in a fixed order.
    pub const ALL: [Self; 4] = [Self::DoorSlam, Self::Voice, Self::Click, Self::PhoneBuzz];
}

fn db_to_amp(db: f64) -> f64 {
    libm::pow(10.0, db / 20.0)
}

#[derive(Debug, Clone, PartialEq)]
enum Shape {
    Door {
        thump_inc: u32,
        thump_decay: f32,
        rattle_decay: f32,
        thump_amp: f32,
        rattle_amp: f32,
        rattle_inc: u32,
    },
    Voice {
        f0_inc: u32,
        amps: [f32; VOICE_HARMONICS],
        syllable_inc: u32,
    },
    Click {
        amp: f32,
        decay: f32,
    },
    Buzz {
        inc: u32,
        amp: f32,
        gate_samples: usize,
    },
}

/// One external sound in progress.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Transient {
    kind: TransientKind,
    shape: Shape,
    age: usize,
    len: usize,
    phase: u32,
    phase2: u32,
    env: f32,
    env2: f32,
    noise: BankReader,
}

impl Transient {
    /// A transient of `kind` with its shape drawn from `rng`.
    pub(crate) fn draw(kind: TransientKind, rng: &mut ChaCha8Rng) -> Self {
        let seconds = |rng: &mut ChaCha8Rng, lo, hi| (uniform(rng, lo, hi) * FS) as usize;
        let (shape, len) = match kind {
            TransientKind::DoorSlam => {
                let peak = db_to_amp(uniform(rng, -30.0, -8.0));
                (
                    Shape::Door {
                        thump_inc: SineTable::increment(uniform(rng, 60.0, 200.0)),
                        thump_decay: libm::exp(-1.0 / (uniform(rng, 0.04, 0.12) * FS)) as f32,
                        rattle_decay: libm::exp(-1.0 / (uniform(rng, 0.08, 0.3) * FS)) as f32,
                        thump_amp: peak as f32,
                        rattle_amp: (peak * 0.3) as f32,
                        rattle_inc: SineTable::increment(uniform(rng, 12.0, 30.0)),
                    },
                    seconds(rng, 0.2, 1.0),
                )
            }
            TransientKind::Voice => {
                let f0 = uniform(rng, 90.0, 250.0);
                let formants = [500.0, 1500.0, 2500.0].map(|f| f * uniform(rng, 0.9, 1.1));
                let mut amps = [0.0f32; VOICE_HARMONICS];
                for (k, a) in amps.iter_mut().enumerate() {
                    let f = f0 * (k + 1) as f64;
                    let w: f64 = formants
                        .iter()
                        .enumerate()
                        .map(|(i, fm)| {
                            let bw = 120.0 + 60.0 * i as f64;
                            db_to_amp(-6.0 * i as f64) / (1.0 + ((f - fm) / bw).powi(2))
                        })
                        .sum();
                    *a = if f < 4000.0 { w as f32 } else { 0.0 };
                }
                let ms: f64 = amps
                    .iter()
                    .map(|a| f64::from(*a).powi(2) / 2.0)
                    .sum::<f64>()
                    * 0.375;
                let scale = db_to_amp(uniform(rng, -50.0, -28.0)) / ms.sqrt().max(1e-12);
                amps.iter_mut()
                    .for_each(|a| *a = (f64::from(*a) * scale) as f32);
                (
                    Shape::Voice {
                        f0_inc: SineTable::increment(f0),
                        amps,
                        syllable_inc: SineTable::increment(uniform(rng, 2.0, 3.0)),
                    },
                    seconds(rng, 0.3, 2.0),
                )
            }
            TransientKind::Click => {
                let len = seconds(rng, 0.005, 0.02).max(1);
                (
                    Shape::Click {
                        amp: db_to_amp(uniform(rng, -55.0, -35.0)) as f32 / 3.0,
                        decay: libm::exp(-4.0 / len as f64) as f32,
                    },
                    len,
                )
            }
            TransientKind::PhoneBuzz => {
                let rms = db_to_amp(uniform(rng, -50.0, -35.0));
                (
                    Shape::Buzz {
                        inc: SineTable::increment(uniform(rng, 150.0, 250.0)),
                        amp: (rms / 0.62) as f32,
                        gate_samples: (0.4 * FS) as usize,
                    },
                    seconds(rng, 0.5, 1.5),
                )
            }
        };
        Self {
            kind,
            shape,
            age: 0,
            len,
            phase: rng.random(),
            phase2: 0,
            env: 1.0,
            env2: 1.0,
            noise: BankReader::random(rng),
        }
    }

    /// Its length (samples).
    pub(crate) fn len_samples(&self) -> usize {
        self.len
    }

    /// True once it has finished.
    pub(crate) fn is_done(&self) -> bool {
        self.age >= self.len
    }

    /// Adds its next samples to `out`.
    pub(crate) fn render(&mut self, out: &mut [f32]) {
        let table = SineTable::get();
        let banks = NoiseBanks::get();
        for o in out.iter_mut() {
            if self.age >= self.len {
                return;
            }
            let fade = ((self.len - self.age) as f32 / 441.0).min(1.0);
            let v = match &self.shape {
                Shape::Door {
                    thump_inc,
                    thump_decay,
                    rattle_decay,
                    thump_amp,
                    rattle_amp,
                    rattle_inc,
                } => {
                    self.phase = self.phase.wrapping_add(*thump_inc);
                    self.phase2 = self.phase2.wrapping_add(*rattle_inc);
                    self.env *= thump_decay;
                    self.env2 *= rattle_decay;
                    let rattle = table.sin(self.phase2).abs() * self.noise.next(&banks.white);
                    thump_amp * self.env * table.sin(self.phase) + rattle_amp * self.env2 * rattle
                }
                Shape::Voice {
                    f0_inc,
                    amps,
                    syllable_inc,
                } => {
                    self.phase = self.phase.wrapping_add(*f0_inc);
                    self.phase2 = self.phase2.wrapping_add(*syllable_inc);
                    let s = table.sin(self.phase2);
                    let mut sum = 0.0;
                    for (k, a) in amps.iter().enumerate() {
                        sum += a * table.sin(self.phase.wrapping_mul(k as u32 + 1));
                    }
                    sum * s * s
                }
                Shape::Click { amp, decay } => {
                    self.env *= decay;
                    amp * self.env * self.noise.next(&banks.white)
                }
                Shape::Buzz {
                    inc,
                    amp,
                    gate_samples,
                } => {
                    self.phase = self.phase.wrapping_add(*inc);
                    let on = (self.age / gate_samples.max(&1)).is_multiple_of(2);
                    if on {
                        let mut sum = 0.0;
                        for k in [1u32, 3, 5, 7] {
                            sum += table.sin(self.phase.wrapping_mul(k)) / k as f32;
                        }
                        amp * sum
                    } else {
                        0.0
                    }
                }
            };
            *o += v * fade;
            self.age += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::stream::{Stream, stream_rng};

    #[test]
    fn every_kind_makes_sound_within_its_level_range_and_ends() {
        for kind in TransientKind::ALL {
            let mut rng = stream_rng(5, Stream::EpisodeAmbience, 0);
            let mut sut = Transient::draw(kind, &mut rng);
            let mut out = vec![0.0f32; sut.len_samples() + 100];
            sut.render(&mut out);
            assert!(sut.is_done());
            let peak = out.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            let db = 20.0 * peak.log10();
            assert!((-70.0..-5.0).contains(&db), "{kind:?} {db}");
            assert!(out[out.len() - 100..].iter().all(|v| *v == 0.0));
        }
    }
}
