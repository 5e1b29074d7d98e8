//! Small recursive filters: [`Biquad`] (RBJ cookbook designs, transposed direct form II, f64).

use super::timebase::FS;

/// Quality of a second-order Butterworth section.
pub(crate) const BUTTERWORTH_Q: f64 = std::f64::consts::FRAC_1_SQRT_2;

/// A second-order IIR section.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Biquad {
    b0: f64,
    b1: f64,
    b2: f64,
    a1: f64,
    a2: f64,
    z1: f64,
    z2: f64,
}

impl Biquad {
    fn normalised(b: [f64; 3], a: [f64; 3]) -> Self {
        let [b0, b1, b2] = b;
        let [a0, a1, a2] = a;
        Self {
            b0: b0 / a0,
            b1: b1 / a0,
            b2: b2 / a0,
            a1: a1 / a0,
            a2: a2 / a0,
            z1: 0.0,
            z2: 0.0,
        }
    }

    fn angle(freq_hz: f64) -> (f64, f64) {
        let w0 = std::f64::consts::TAU * freq_hz / FS;
        (libm::cos(w0), libm::sin(w0))
    }

    /// A low-pass at `freq_hz` with quality `q` (0.7071 is Butterworth).
    pub(crate) fn lowpass(freq_hz: f64, q: f64) -> Self {
        let (c, s) = Self::angle(freq_hz);
        let alpha = s / (2.0 * q);
        Self::normalised(
            [(1.0 - c) / 2.0, 1.0 - c, (1.0 - c) / 2.0],
            [1.0 + alpha, -2.0 * c, 1.0 - alpha],
        )
    }

    /// A high-pass at `freq_hz` with quality `q`.
    pub(crate) fn highpass(freq_hz: f64, q: f64) -> Self {
        let (c, s) = Self::angle(freq_hz);
        let alpha = s / (2.0 * q);
        Self::normalised(
            [(1.0 + c) / 2.0, -(1.0 + c), (1.0 + c) / 2.0],
            [1.0 + alpha, -2.0 * c, 1.0 - alpha],
        )
    }

    /// A high shelf at `freq_hz` raising the highs by `gain_db`, with a gentle slope (S = 0.5).
    pub(crate) fn high_shelf(freq_hz: f64, gain_db: f64) -> Self {
        let a = libm::pow(10.0, gain_db / 40.0);
        let (c, s) = Self::angle(freq_hz);
        let slope = 0.5;
        let alpha = s / 2.0 * libm::sqrt((a + 1.0 / a) * (1.0 / slope - 1.0) + 2.0);
        let sq = 2.0 * libm::sqrt(a) * alpha;
        Self::normalised(
            [
                a * ((a + 1.0) + (a - 1.0) * c + sq),
                -2.0 * a * ((a - 1.0) + (a + 1.0) * c),
                a * ((a + 1.0) + (a - 1.0) * c - sq),
            ],
            [
                (a + 1.0) - (a - 1.0) * c + sq,
                2.0 * ((a - 1.0) - (a + 1.0) * c),
                (a + 1.0) - (a - 1.0) * c - sq,
            ],
        )
    }

    /// Filters one sample.
    #[inline]
    pub(crate) fn process(&mut self, x: f64) -> f64 {
        let y = self.b0 * x + self.z1;
        self.z1 = self.b1 * x - self.a1 * y + self.z2;
        self.z2 = self.b2 * x - self.a2 * y;
        y
    }

    /// Clears the state.
    pub(crate) fn reset(&mut self) {
        self.z1 = 0.0;
        self.z2 = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gain_at(mut sut: Biquad, freq_hz: f64) -> f64 {
        let w = std::f64::consts::TAU * freq_hz / FS;
        let mut peak: f64 = 0.0;
        for n in 0..44_100 {
            let y = sut.process((w * n as f64).sin());
            if n > 22_050 {
                peak = peak.max(y.abs());
            }
        }
        peak
    }

    #[test]
    fn lowpass_passes_lows_and_cuts_highs() {
        assert!((gain_at(Biquad::lowpass(200.0, BUTTERWORTH_Q), 50.0) - 1.0).abs() < 0.02);
        assert!(gain_at(Biquad::lowpass(200.0, BUTTERWORTH_Q), 2000.0) < 0.02);
    }

    #[test]
    fn highpass_blocks_dc_and_passes_highs() {
        assert!(gain_at(Biquad::highpass(20.0, BUTTERWORTH_Q), 2.0) < 0.02);
        assert!((gain_at(Biquad::highpass(20.0, BUTTERWORTH_Q), 1000.0) - 1.0).abs() < 0.01);
    }

    #[test]
    fn high_shelf_raises_highs_by_its_gain() {
        let high = gain_at(Biquad::high_shelf(1000.0, 6.0), 15_000.0);
        let low = gain_at(Biquad::high_shelf(1000.0, 6.0), 50.0);
        assert!((20.0 * high.log10() - 6.0).abs() < 0.5, "{high}");
        assert!((20.0 * low.log10()).abs() < 0.5, "{low}");
    }
}
