//! The pad's sound: force pulses ([`ContactParams`]) driving a modal bank ([`PadModes`]) in
//! the acceleration form, plus attack noise, press muting and the low bump; all in [`Pad`].
//!
//! | Stage | Model |
//! |---|---|
//! | Force pulse | length `T_c(v) = T_c(0.5)·(v/0.5)^-1/5`, peak `∝ v^α`, a sin² rise then a cosine release (rise faster than release), written at the sub-sample impact time |
//! | Modes | `y = 2r·cos ω·y₁ − r²·y₂ + g·(F − 2F₁ + F₂)`, `r = exp(−6.91/(T60·fs))`; gains fitted so a nominal human pulse (2.5 ms, 0.7 ms rise) rings at the table's levels |
//! | Attack noise | 0.8-5 kHz noise under the pulse envelope, `∝ v^1.75` |
//! | Muting | decay rates × the mute factor while the fingertip rests on the pad |
//! | Low bump | after a strong tap, with some probability, a long weak pulse through the modes below 300 Hz 80-140 ms (sometimes up to 500 ms) later |
//!
//! Output is in *reference units*: a nominal 0.6 m/s tap peaks at 1.0 after the room's
//! reflection (the gain that maps it to dBFS lives in the microphone).

use rand_chacha::ChaCha8Rng;
use shared::config::sim::{ContactSim, PadSim};

use super::noise_bank::{BankReader, NoiseBanks};
use super::stream::{Draw, chance, uniform};
use super::timebase::{FS, SUBSTEP_SAMPLES};

/// Most modes a bank holds.
pub(crate) const MAX_MODES: usize = 16;
const MAX_PULSES: usize = 8;
const MAX_PULSE_SAMPLES: f64 = 400.0;
const LOW_MODE_HZ: f64 = 300.0;
const REFERENCE_SPEED_M_S: f64 = 0.6;
const IDLE_ENERGY: f32 = 1e-9;
/// Peak-to-RMS ratio of the attack noise: its level is set by its peak.
const NOISE_CREST: f64 = 3.0;
const HUMAN_PULSE_S: f64 = 2.5e-3;
const HUMAN_RISE_S: f64 = 0.7e-3;

/// The impact's parameters for a session.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ContactParams {
    /// Contact time at 0.5 m/s (s).
    pub contact_time_s: f64,
    /// Share of the pulse spent rising.
    pub rise_fraction: f64,
    /// Exponent of the pulse peak against speed.
    pub loudness_exponent: f64,
    /// Attack noise relative to the modal peak (dB).
    pub attack_noise_db: f64,
    /// Speed above which a bump may follow (m/s).
    pub bump_min_speed_m_s: f64,
    /// Probability of a bump after a strong tap.
    pub bump_probability: f64,
    /// Bump pulse relative to the tap's (dB).
    pub bump_level_db: f64,
}

impl ContactParams {
    /// Session values.
    pub(crate) fn draw(contact: &ContactSim, pad: &PadSim, draw: &mut Draw<'_>) -> Self {
        Self {
            contact_time_s: draw.span(contact.contact_time_ms) * 1e-3,
            rise_fraction: draw.span(contact.rise_fraction),
            loudness_exponent: draw.span(contact.loudness_exponent),
            attack_noise_db: draw.span(pad.attack_noise_db),
            bump_min_speed_m_s: contact.bump_min_speed_m_s,
            bump_probability: contact.bump_probability,
            bump_level_db: draw.span(contact.bump_level_db),
        }
    }
}

/// One mode's session values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ModeParams {
    /// Frequency (Hz).
    pub freq_hz: f64,
    /// Ring level for the nominal human pulse (dB).
    pub level_db: f64,
    /// Free T60 (s).
    pub t60_s: f64,
}

/// The pad's modes and muting for a session.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct PadModes {
    /// Up to [`MAX_MODES`] modes.
    pub modes: Vec<ModeParams>,
    /// Decay-rate factor while pressed.
    pub mute_factor: f64,
}

impl PadModes {
    /// Session values: a common frequency factor with a spread per mode, a common T60 factor,
    /// a level spread per mode.
    pub(crate) fn draw(pad: &PadSim, draw: &mut Draw<'_>) -> Self {
        let freq_scale = draw.span(pad.freq_scale);
        let t60_scale = draw.span(pad.t60_scale);
        let randomizing = draw.randomizing();
        let modes = pad
            .modes
            .iter()
            .take(MAX_MODES)
            .map(|m| {
                let (spread, level) = if randomizing {
                    let rng = draw.rng();
                    (
                        uniform(rng, -pad.freq_spread_frac, pad.freq_spread_frac),
                        uniform(rng, -pad.level_spread_db, pad.level_spread_db),
                    )
                } else {
                    (0.0, 0.0)
                };
                ModeParams {
                    freq_hz: (m.freq_hz * freq_scale * (1.0 + spread)).min(0.45 * FS),
                    level_db: m.level_db + level,
                    t60_s: m.t60_ms * 1e-3 * t60_scale,
                }
            })
            .collect();
        Self {
            modes,
            mute_factor: draw.span(pad.mute_factor),
        }
    }
}

/// The normalised force pulse: a sin² rise to 1 at `rise`, then a cosine release to 0 at 1.
#[inline]
fn pulse_shape(u: f64, rise: f64) -> f64 {
    if !(0.0..1.0).contains(&u) {
        0.0
    } else if u < rise {
        let s = libm::sin(std::f64::consts::FRAC_PI_2 * u / rise);
        s * s
    } else {
        libm::cos(std::f64::consts::FRAC_PI_2 * (u - rise) / (1.0 - rise))
    }
}

/// Ring amplitude of a unit-gain acceleration-form resonator at `freq_hz` driven by a pulse of
/// `len_samples`, using the pulse spectrum's envelope (flat to 0.7/T, then −12 dB/oct) rather
/// than its exact value, so a mode near a spectral null of the fitting pulse gets no huge gain.
fn ring_amplitude(freq_hz: f64, len_samples: f64, rise: f64) -> f64 {
    let w = std::f64::consts::TAU * freq_hz / FS;
    let area: f64 = (0..=len_samples.ceil() as usize)
        .map(|n| pulse_shape(n as f64 / len_samples, rise))
        .sum();
    let corner = 0.7 * FS / len_samples;
    let envelope = area / (1.0 + (freq_hz / corner).powi(2));
    let half = libm::sin(w / 2.0);
    4.0 * half * half * envelope / libm::sin(w).max(1e-9)
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Pulse {
    start: f64,
    len: f64,
    rise: f64,
    amp: f64,
    noise_amp: f64,
    low_only: bool,
}

impl Pulse {
    fn end(&self) -> f64 {
        self.start + self.len
    }
}

/// Modal bank coefficients and state, one lane per mode.
#[derive(Debug, Clone, PartialEq)]
struct Bank {
    a1_free: [f32; MAX_MODES],
    a2_free: [f32; MAX_MODES],
    a1_mute: [f32; MAX_MODES],
    a2_mute: [f32; MAX_MODES],
    a1: [f32; MAX_MODES],
    a2: [f32; MAX_MODES],
    gain: [f32; MAX_MODES],
    gain_low: [f32; MAX_MODES],
    y1: [f32; MAX_MODES],
    y2: [f32; MAX_MODES],
}

impl Bank {
    fn new(modes: &PadModes) -> Self {
        let mut bank = Self {
            a1_free: [0.0; MAX_MODES],
            a2_free: [0.0; MAX_MODES],
            a1_mute: [0.0; MAX_MODES],
            a2_mute: [0.0; MAX_MODES],
            a1: [0.0; MAX_MODES],
            a2: [0.0; MAX_MODES],
            gain: [0.0; MAX_MODES],
            gain_low: [0.0; MAX_MODES],
            y1: [0.0; MAX_MODES],
            y2: [0.0; MAX_MODES],
        };
        let human_len = HUMAN_PULSE_S * FS;
        let human_rise = HUMAN_RISE_S / HUMAN_PULSE_S;
        for (k, m) in modes.modes.iter().enumerate().take(MAX_MODES) {
            let w = std::f64::consts::TAU * m.freq_hz / FS;
            let coeffs = |t60_s: f64| {
                let r = libm::exp(-6.91 / (t60_s * FS));
                ((2.0 * r * libm::cos(w)) as f32, (-r * r) as f32)
            };
            let (a1, a2) = coeffs(m.t60_s);
            let (m1, m2) = coeffs(m.t60_s / modes.mute_factor);
            let g = libm::pow(10.0, m.level_db / 20.0)
                / ring_amplitude(m.freq_hz, human_len, human_rise).max(1e-12);
            let lanes = [
                (&mut bank.a1_free, a1),
                (&mut bank.a2_free, a2),
                (&mut bank.a1_mute, m1),
                (&mut bank.a2_mute, m2),
                (&mut bank.gain, g as f32),
                (
                    &mut bank.gain_low,
                    if m.freq_hz < LOW_MODE_HZ {
                        g as f32
                    } else {
                        0.0
                    },
                ),
            ];
            for (lane, value) in lanes {
                if let Some(slot) = lane.get_mut(k) {
                    *slot = value;
                }
            }
        }
        bank.a1 = bank.a1_free;
        bank.a2 = bank.a2_free;
        bank
    }

    #[inline]
    fn tick(&mut self, d: f32, d_low: f32) -> f32 {
        let mut sum = 0.0;
        let lanes = self
            .y1
            .iter_mut()
            .zip(self.y2.iter_mut())
            .zip(self.a1.iter().zip(self.a2.iter()))
            .zip(self.gain.iter().zip(self.gain_low.iter()));
        for (((y1, y2), (a1, a2)), (g, gl)) in lanes {
            let y = a1 * *y1 + a2 * *y2 + g * d + gl * d_low;
            *y2 = *y1;
            *y1 = y;
            sum += y;
        }
        sum
    }

    fn energy(&self) -> f32 {
        self.y1
            .iter()
            .zip(self.y2.iter())
            .map(|(a, b)| a * a + b * b)
            .sum()
    }

    fn silence(&mut self) {
        self.y1 = [0.0; MAX_MODES];
        self.y2 = [0.0; MAX_MODES];
    }
}

/// The pad: pending force pulses, the modal bank and the attack noise.
#[derive(Debug, Clone)]
pub(crate) struct Pad {
    contact: ContactParams,
    bank: Bank,
    pulses: [Option<Pulse>; MAX_PULSES],
    force: [f64; 2],
    force_low: [f64; 2],
    norm: f32,
    muted: bool,
    active: bool,
    quiet: bool,
    slap: BankReader,
}

impl Pad {
    /// A silent pad; `norm` scales the bank's sum into reference units.
    pub(crate) fn new(
        contact: ContactParams,
        modes: &PadModes,
        norm: f64,
        rng: &mut ChaCha8Rng,
    ) -> Self {
        Self {
            contact,
            bank: Bank::new(modes),
            pulses: [None; MAX_PULSES],
            force: [0.0; 2],
            force_low: [0.0; 2],
            norm: norm as f32,
            muted: false,
            active: false,
            quiet: true,
            slap: BankReader::random(rng),
        }
    }

    /// Switches press muting on or off.
    pub(crate) fn set_muted(&mut self, muted: bool) {
        if muted != self.muted {
            self.muted = muted;
            if muted {
                self.bank.a1 = self.bank.a1_mute;
                self.bank.a2 = self.bank.a2_mute;
            } else {
                self.bank.a1 = self.bank.a1_free;
                self.bank.a2 = self.bank.a2_free;
            }
        }
    }

    /// Silences the pad, forgets pending pulses and reads its attack noise from a new offset.
    pub(crate) fn reset(&mut self, rng: &mut ChaCha8Rng) {
        self.slap = BankReader::random(rng);
        self.pulses = [None; MAX_PULSES];
        self.force = [0.0; 2];
        self.force_low = [0.0; 2];
        self.bank.silence();
        self.active = false;
        self.quiet = true;
        self.set_muted(false);
    }

    fn push(&mut self, pulse: Pulse) {
        if let Some(slot) = self.pulses.iter_mut().find(|p| p.is_none()) {
            *slot = Some(pulse);
            self.active = true;
        }
    }

    /// An impact at (fractional) sample position `at_sample` with normal tip speed `speed_m_s`.
    pub(crate) fn strike(&mut self, at_sample: f64, speed_m_s: f64, rng: &mut ChaCha8Rng) {
        let c = self.contact;
        let rel = speed_m_s / REFERENCE_SPEED_M_S;
        let len = (c.contact_time_s * libm::pow(speed_m_s.max(1e-3) / 0.5, -0.2) * FS)
            .clamp(2.0, MAX_PULSE_SAMPLES);
        let amp = libm::pow(rel, c.loudness_exponent);
        self.push(Pulse {
            start: at_sample,
            len,
            rise: c.rise_fraction,
            amp,
            noise_amp: libm::pow(10.0, c.attack_noise_db / 20.0) / NOISE_CREST
                * libm::pow(rel, 1.75),
            low_only: false,
        });
        if speed_m_s >= c.bump_min_speed_m_s && chance(rng, c.bump_probability) {
            let delay_s = if chance(rng, 0.85) {
                uniform(rng, 0.08, 0.14)
            } else {
                uniform(rng, 0.14, 0.5)
            };
            self.push(Pulse {
                start: at_sample + delay_s * FS,
                len: uniform(rng, 6e-3, 10e-3) * FS,
                rise: 0.5,
                amp: amp * libm::pow(10.0, c.bump_level_db / 20.0),
                noise_amp: 0.0,
                low_only: true,
            });
        }
    }

    fn live_in(&self, first: f64, last: f64) -> bool {
        self.pulses
            .iter()
            .flatten()
            .any(|p| p.start <= last && p.end() + 2.0 >= first)
    }

    /// Writes the pad's sound for the samples starting at `first_sample` into `out`.
    pub(crate) fn render(&mut self, first_sample: u64, out: &mut [f32; SUBSTEP_SAMPLES]) {
        let first = first_sample as f64;
        let last = first + (SUBSTEP_SAMPLES - 1) as f64;
        let pulsing = self.active && self.live_in(first, last);
        if !pulsing && self.quiet {
            out.fill(0.0);
            self.active = self.pulses.iter().any(Option::is_some);
            return;
        }
        self.quiet = false;
        let banks = NoiseBanks::get();
        for (i, o) in out.iter_mut().enumerate() {
            let n = first + i as f64;
            let (mut f, mut f_low, mut env) = (0.0, 0.0, 0.0);
            if pulsing {
                for p in self.pulses.iter().flatten() {
                    let s = pulse_shape((n - p.start) / p.len, p.rise);
                    if p.low_only {
                        f_low += s * p.amp;
                    } else {
                        f += s * p.amp;
                        env += s * p.noise_amp;
                    }
                }
            }
            let [f1, f2] = self.force;
            let [l1, l2] = self.force_low;
            let d = (f - 2.0 * f1 + f2) as f32;
            let d_low = (f_low - 2.0 * l1 + l2) as f32;
            self.force = [f, f1];
            self.force_low = [f_low, l1];
            let noise = if env > 0.0 {
                self.slap.next(&banks.slap) * env as f32
            } else {
                0.0
            };
            *o = self.norm * self.bank.tick(d, d_low) + noise;
        }
        for slot in self.pulses.iter_mut() {
            if slot.is_some_and(|p| p.end() + 2.0 < last) {
                *slot = None;
            }
        }
        if self.bank_idle() {
            self.bank.silence();
            self.quiet = true;
        }
    }

    fn bank_idle(&self) -> bool {
        self.bank.energy() * self.norm * self.norm < IDLE_ENERGY
            && self.force == [0.0; 2]
            && self.force_low == [0.0; 2]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::stream::{Stream, stream_rng};
    use shared::config::sim::SimSettings;

    fn nominal_pad() -> Pad {
        let settings = SimSettings::paper();
        let mut rng = stream_rng(1, Stream::SessionPad, 0);
        let mut draw = Draw::new(&mut rng, false);
        let contact = ContactParams::draw(&settings.contact, &settings.pad, &mut draw);
        let modes = PadModes::draw(&settings.pad, &mut draw);
        let mut contact = contact;
        contact.bump_probability = 0.0;
        Pad::new(contact, &modes, 1.0, &mut rng)
    }

    fn render(sut: &mut Pad, samples: usize) -> Vec<f32> {
        let mut out = Vec::new();
        let mut block = [0.0; SUBSTEP_SAMPLES];
        for s in 0..samples / SUBSTEP_SAMPLES {
            sut.render((s * SUBSTEP_SAMPLES) as u64, &mut block);
            out.extend_from_slice(&block);
        }
        out
    }

    fn peak(x: &[f32]) -> f32 {
        x.iter().fold(0.0, |m, v| m.max(v.abs()))
    }

    #[test]
    fn a_pad_without_impacts_is_silent() {
        let mut sut = nominal_pad();
        assert!(render(&mut sut, 4410).iter().all(|v| *v == 0.0));
    }

    #[test]
    fn pulse_rises_faster_than_it_releases() {
        let rise = 0.35;
        assert_eq!(pulse_shape(rise, rise), 1.0);
        assert_eq!(pulse_shape(0.0, rise), 0.0);
        assert!(pulse_shape(0.1, rise) < pulse_shape(0.9, rise) + 0.5);
        assert_eq!(pulse_shape(1.0, rise), 0.0);
    }

    #[test]
    fn peak_grows_with_impact_speed() {
        let peaks: Vec<f32> = [0.1, 0.3, 0.5, 0.7, 0.9]
            .iter()
            .map(|v| {
                let mut sut = nominal_pad();
                let mut rng = stream_rng(2, Stream::EpisodePad, 0);
                sut.strike(100.3, *v, &mut rng);
                peak(&render(&mut sut, 8820))
            })
            .collect();
        assert!(peaks.windows(2).all(|w| w[1] > w[0]), "{peaks:?}");
    }

    #[test]
    fn the_ring_decays_to_silence_and_the_bank_goes_idle() {
        let mut sut = nominal_pad();
        let mut rng = stream_rng(2, Stream::EpisodePad, 0);
        sut.strike(10.0, 0.6, &mut rng);
        let out = render(&mut sut, 44_100 * 3);
        assert!(peak(&out[..4410]) > 1e-3);
        assert!(!sut.active);
        assert!(out[44_100 * 2..].iter().all(|v| *v == 0.0));
    }

    #[test]
    fn muting_shortens_the_ring() {
        let tail = |muted: bool| {
            let mut sut = nominal_pad();
            sut.set_muted(muted);
            let mut rng = stream_rng(2, Stream::EpisodePad, 0);
            sut.strike(10.0, 0.6, &mut rng);
            let out = render(&mut sut, 8820);
            out[2205..].iter().map(|v| v * v).sum::<f32>()
        };
        assert!(tail(true) < tail(false) * 0.1);
    }

    #[test]
    fn a_long_pulse_sounds_far_duller_and_quieter_than_a_short_one() {
        let peak_for = |contact_time_s: f64| {
            let mut sut = nominal_pad();
            sut.contact.contact_time_s = contact_time_s;
            sut.contact.attack_noise_db = -300.0;
            let mut rng = stream_rng(2, Stream::EpisodePad, 0);
            sut.strike(10.0, 0.6, &mut rng);
            peak(&render(&mut sut, 4410))
        };
        let (short, long) = (peak_for(1e-3), peak_for(8e-3));
        assert!(short > 3.0 * long, "{short} {long}");
    }
}
