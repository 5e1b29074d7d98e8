//! Precomputed noise and a sine table, built once per process and shared: [`NoiseBanks`],
//! [`BankReader`] and [`SineTable`].
//!
//! Filtering noise per sample would dominate the simulator's cost, so every coloured noise is
//! rendered once (about 12 s each, unit RMS, a fixed seed) and read from seeded offsets.

use std::sync::OnceLock;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::filter::{BUTTERWORTH_Q, Biquad};
use super::stream::{Stream, stream_rng};

const BANK_BITS: u32 = 19;
/// Samples per bank (a power of two, about 11.9 s).
pub(crate) const BANK_LEN: usize = 1 << BANK_BITS;
const BANK_SEED: u64 = 0x005E_ED0F_BA4C;
/// Level of the floor's pink part relative to the whole floor (dB).
pub(crate) const FLOOR_PINK_DB: f64 = -13.0;
/// Level of the floor's white part relative to its pink part (dB).
pub(crate) const FLOOR_WHITE_DB: f64 = -10.0;

/// Unit-RMS noise recordings, each [`BANK_LEN`] samples long.
#[derive(Debug)]
pub(crate) struct NoiseBanks {
    /// White noise.
    pub white: Vec<f32>,
    /// The room floor, premixed so it costs one read: brown noise low-passed at 200 Hz and
    /// high-passed at 20 Hz (rumble), pink noise (Kellet's filter, 20 Hz high-pass)
    /// [`FLOOR_PINK_DB`] under the total, and white noise [`FLOOR_WHITE_DB`] under the pink.
    pub floor: Vec<f32>,
    /// White noise band-passed to 1-6 kHz: worm-gear friction.
    pub hiss: Vec<f32>,
    /// White noise band-passed to 0.8-5 kHz: the rubber slap of an impact.
    pub slap: Vec<f32>,
}

fn normalise(mut x: Vec<f64>) -> Vec<f32> {
    let rms = (x.iter().map(|v| v * v).sum::<f64>() / x.len().max(1) as f64).sqrt();
    let scale = if rms > 0.0 { 1.0 / rms } else { 0.0 };
    x.iter_mut().for_each(|v| *v *= scale);
    x.into_iter().map(|v| v as f32).collect()
}

fn filtered(white: &[f64], filters: &mut [Biquad]) -> Vec<f32> {
    // Run one bank length first so the output starts in the filters' steady state.
    for &w in white {
        filters.iter_mut().fold(w, |x, f| f.process(x));
    }
    normalise(
        white
            .iter()
            .map(|&w| filters.iter_mut().fold(w, |x, f| f.process(x)))
            .collect(),
    )
}

impl NoiseBanks {
    fn build() -> Self {
        let mut rng: ChaCha8Rng = stream_rng(BANK_SEED, Stream::SessionAmbience, u64::MAX);
        // Uniform white noise: its filtered versions are Gaussian enough, and it is cheap.
        let white: Vec<f64> = (0..BANK_LEN)
            .map(|_| (rng.random::<f64>() * 2.0 - 1.0) * 3f64.sqrt())
            .collect();
        let mut brown = 0.0;
        let brown_noise: Vec<f64> = white
            .iter()
            .map(|w| {
                brown = 0.998 * brown + w;
                brown
            })
            .collect();
        let rumble = filtered(
            &brown_noise,
            &mut [
                Biquad::lowpass(200.0, BUTTERWORTH_Q),
                Biquad::lowpass(200.0, BUTTERWORTH_Q),
                Biquad::highpass(20.0, BUTTERWORTH_Q),
            ],
        );
        let (mut b0, mut b1, mut b2) = (0.0, 0.0, 0.0);
        let pink_noise: Vec<f64> = white
            .iter()
            .map(|w| {
                b0 = 0.99765 * b0 + w * 0.0990460;
                b1 = 0.96300 * b1 + w * 0.2965164;
                b2 = 0.57000 * b2 + w * 1.0526913;
                b0 + b1 + b2 + w * 0.1848
            })
            .collect();
        let pink = filtered(&pink_noise, &mut [Biquad::highpass(20.0, BUTTERWORTH_Q)]);
        let hiss = filtered(
            &white,
            &mut [
                Biquad::highpass(1000.0, BUTTERWORTH_Q),
                Biquad::lowpass(6000.0, BUTTERWORTH_Q),
            ],
        );
        let slap = filtered(
            &white,
            &mut [
                Biquad::highpass(800.0, BUTTERWORTH_Q),
                Biquad::lowpass(5000.0, BUTTERWORTH_Q),
            ],
        );
        let pink_amp = libm::pow(10.0, FLOOR_PINK_DB / 20.0);
        let white_amp = pink_amp * libm::pow(10.0, FLOOR_WHITE_DB / 20.0);
        let rumble_amp = libm::sqrt(1.0 - pink_amp * pink_amp - white_amp * white_amp);
        let white = normalise(white);
        // Offset the parts against each other so they are independent.
        let floor = normalise(
            (0..BANK_LEN)
                .map(|i| {
                    let at = |bank: &[f32], shift: usize| {
                        f64::from(bank.get((i + shift) % BANK_LEN).copied().unwrap_or(0.0))
                    };
                    rumble_amp * at(&rumble, 0)
                        + pink_amp * at(&pink, BANK_LEN / 3)
                        + white_amp * at(&white, BANK_LEN / 2)
                })
                .collect(),
        );
        Self {
            white,
            floor,
            hiss,
            slap,
        }
    }

    /// The process-wide banks, built on first use.
    pub(crate) fn get() -> &'static Self {
        static BANKS: OnceLock<NoiseBanks> = OnceLock::new();
        BANKS.get_or_init(Self::build)
    }
}

/// A read position in a bank that wraps around.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) struct BankReader {
    pos: usize,
}

impl BankReader {
    /// A reader starting at a random offset.
    pub(crate) fn random(rng: &mut ChaCha8Rng) -> Self {
        Self {
            pos: rng.random_range(0..BANK_LEN),
        }
    }

    /// The next sample of `bank`.
    #[inline]
    pub(crate) fn next(&mut self, bank: &[f32]) -> f32 {
        let v = bank.get(self.pos).copied().unwrap_or(0.0);
        self.pos = (self.pos + 1) & (BANK_LEN - 1);
        v
    }
}

const TABLE_BITS: u32 = 11;
const TABLE_LEN: usize = 1 << TABLE_BITS;
const FRAC_BITS: u32 = 32 - TABLE_BITS;

/// One period of a sine, read by a 32-bit phase (a full turn is 2^32) with linear interpolation.
#[derive(Debug)]
pub(crate) struct SineTable {
    values: Vec<f32>,
}

impl SineTable {
    /// The process-wide table.
    pub(crate) fn get() -> &'static Self {
        static TABLE: OnceLock<SineTable> = OnceLock::new();
        TABLE.get_or_init(|| Self {
            values: (0..=TABLE_LEN)
                .map(|i| libm::sin(std::f64::consts::TAU * i as f64 / TABLE_LEN as f64) as f32)
                .collect(),
        })
    }

    /// `sin(2π · phase / 2^32)`.
    #[inline]
    pub(crate) fn sin(&self, phase: u32) -> f32 {
        let i = (phase >> FRAC_BITS) as usize;
        let frac = (phase & ((1 << FRAC_BITS) - 1)) as f32 * (1.0 / (1u32 << FRAC_BITS) as f32);
        let a = self.values.get(i).copied().unwrap_or(0.0);
        let b = self.values.get(i + 1).copied().unwrap_or(0.0);
        a + (b - a) * frac
    }

    /// The phase increment per sample of a tone at `freq_hz`.
    pub(crate) fn increment(freq_hz: f64) -> u32 {
        let cycles = (freq_hz / super::timebase::FS).rem_euclid(1.0);
        (cycles * 4_294_967_296.0) as u32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn banks_have_unit_rms() {
        let banks = NoiseBanks::get();
        for bank in [&banks.white, &banks.floor, &banks.hiss, &banks.slap] {
            let rms = (bank.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>() / bank.len() as f64)
                .sqrt();
            assert!((rms - 1.0).abs() < 1e-3, "{rms}");
        }
    }

    #[test]
    fn sine_table_matches_sin() {
        let sut = SineTable::get();
        for k in 0..1000u32 {
            let phase = k.wrapping_mul(4_294_967);
            let exact = (std::f64::consts::TAU * f64::from(phase) / 4_294_967_296.0).sin();
            assert!((f64::from(sut.sin(phase)) - exact).abs() < 2e-6);
        }
    }

    #[test]
    fn reader_wraps_around_the_bank() {
        let bank = vec![1.0f32; BANK_LEN];
        let mut sut = BankReader { pos: BANK_LEN - 1 };
        assert_eq!(sut.next(&bank), 1.0);
        assert_eq!(sut, BankReader { pos: 0 });
    }
}
