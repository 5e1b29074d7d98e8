//! Noise of the finger's actuator, tied to joint speed: [`MotorParams`] and [`MotorNoise`].
//!
//! | Part | Model |
//! |---|---|
//! | Rotor lines | `k·f_r`, `f_r = 649·|ω|/2π` (103.3 Hz per rad/s), k = 1..6, falling by the harmonic slope; the pole-pair harmonic +3 dB |
//! | Gear mesh | one line at `z·f_r` (z worm-wheel teeth), 10 dB under the fundamental |
//! | Friction hiss | 1-6 kHz noise, a set level under the tonal sum |
//! | Level | `A_max·(|ω|/ω_max)^β`, calibrated as RMS at top speed, ±2 dB slow wobble (3-10 Hz) |
//! | Clicks | 1-3 ms bursts 15 dB over the running level at starts, stops and reversals |
//! | Press hum | a faint hum while the motor pushes on the pad; silence when `ω = 0` otherwise |
//!
//! Output is in reference units (see `pad`); `level_dbfs` holds at nominal microphone gain.

use rand_chacha::ChaCha8Rng;
use shared::config::sim::MotorSim;

use super::noise_bank::{BankReader, NoiseBanks, SineTable};
use super::stream::{Draw, normal, uniform};
use super::timebase::{FS, SUBSTEP_S, SUBSTEP_SAMPLES};

const GEAR_RATIO: f64 = 649.0;
const HARMONICS: usize = 6;
const QUARTER_TURN: u32 = 1 << 30;
const SILENT_RAD_S: f64 = 1e-3;
/// Substeps between updates of the running level (it is interpolated in between).
const LEVEL_EVERY: u32 = 4;

/// The motor noise's session values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct MotorParams {
    /// RMS at top speed in reference units.
    pub level_ref: f64,
    /// Exponent of level against speed.
    pub speed_exponent: f64,
    /// Amplitudes of rotor harmonics 1..6 (unit total RMS with gear line and hiss).
    pub harmonic_amps: [f32; HARMONICS],
    /// Order of the gear-mesh line (worm-wheel teeth).
    pub gear_teeth: u32,
    /// Amplitude of the gear-mesh line.
    pub gear_amp: f32,
    /// Hiss amplitude, same scale as the lines.
    pub hiss_amp: f32,
    /// Click amplitude relative to the running level.
    pub click_gain: f64,
    /// Standard deviation of the wobble (dB).
    pub wobble_db: f64,
    /// Press hum RMS in reference units.
    pub press_hum_ref: f32,
}

impl MotorParams {
    /// Session values; `ref_per_dbfs` converts a dBFS level to reference units at nominal gain.
    pub(crate) fn draw(motor: &MotorSim, ref_per_fs: f64, draw: &mut Draw<'_>) -> Self {
        let level = draw.span(motor.level_dbfs);
        let speed_exponent = draw.span(motor.speed_exponent);
        let pole = draw.span(motor.pole_pairs).round().clamp(1.0, 4.0) as usize;
        let teeth = draw.span(motor.gear_teeth).round().clamp(8.0, 14.0) as u32;
        let mut harmonic_amps = [0.0f32; HARMONICS];
        for (k, amp) in harmonic_amps.iter_mut().enumerate() {
            let boost = if k + 1 == pole { 3.0 } else { 0.0 };
            *amp = libm::pow(10.0, (motor.harmonic_slope_db * k as f64 + boost) / 20.0) as f32;
        }
        let gear = libm::pow(10.0, -10.0 / 20.0);
        let tonal_ms: f64 = harmonic_amps
            .iter()
            .map(|a| f64::from(*a).powi(2) / 2.0)
            .sum::<f64>()
            + gear * gear / 2.0;
        let hiss = libm::sqrt(tonal_ms) * libm::pow(10.0, motor.hiss_db / 20.0);
        let total = libm::sqrt(tonal_ms + hiss * hiss);
        harmonic_amps
            .iter_mut()
            .for_each(|a| *a = (f64::from(*a) / total) as f32);
        Self {
            level_ref: libm::pow(10.0, level / 20.0) * ref_per_fs,
            speed_exponent,
            harmonic_amps,
            gear_teeth: teeth,
            gear_amp: (gear / total) as f32,
            hiss_amp: (hiss / total) as f32,
            click_gain: libm::pow(10.0, motor.click_db / 20.0),
            wobble_db: motor.wobble_db,
            press_hum_ref: (libm::pow(10.0, motor.press_hum_dbfs / 20.0) * ref_per_fs) as f32,
        }
    }
}

/// What the joint did in one substep, as the motor noise needs it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct MotorDrive {
    /// Joint velocity at the substep's start (rad/s).
    pub velocity_start_rad_s: f64,
    /// Joint velocity at its end (rad/s).
    pub velocity_end_rad_s: f64,
    /// The controller's desired velocity (rad/s).
    pub desired_rad_s: f64,
    /// The motor pushes the finger against the pad.
    pub pressing: bool,
    /// The joint's top speed (rad/s).
    pub max_speed_rad_s: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Click {
    left: usize,
    amp: f32,
    decay: f32,
}

/// The motor noise generator.
#[derive(Debug, Clone)]
pub(crate) struct MotorNoise {
    params: MotorParams,
    phase: u32,
    level: f32,
    level_step: f32,
    level_countdown: u32,
    wobble_db: f64,
    prev_desired: f64,
    segment_peak: f64,
    click: Option<Click>,
    hiss: BankReader,
    burst: BankReader,
    rng: ChaCha8Rng,
}

impl MotorNoise {
    /// A quiet motor; `rng` drives wobble and clicks.
    pub(crate) fn new(params: MotorParams, mut rng: ChaCha8Rng) -> Self {
        Self {
            params,
            phase: 0,
            level: 0.0,
            level_step: 0.0,
            level_countdown: 0,
            wobble_db: 0.0,
            prev_desired: 0.0,
            segment_peak: 0.0,
            click: None,
            hiss: BankReader::random(&mut rng),
            burst: BankReader::random(&mut rng),
            rng,
        }
    }

    /// Forgets motion history and takes a new random stream (a new episode).
    pub(crate) fn reset(&mut self, rng: ChaCha8Rng) {
        *self = Self::new(self.params, rng);
    }

    fn running_level(&self, speed_rad_s: f64, max_speed_rad_s: f64) -> f64 {
        self.params.level_ref
            * libm::pow(
                (speed_rad_s.abs() / max_speed_rad_s.max(1e-6)).min(1.0),
                self.params.speed_exponent,
            )
    }

    fn update_clicks(&mut self, drive: &MotorDrive) {
        let now = drive.desired_rad_s;
        let before = self.prev_desired;
        let started = before == 0.0 && now != 0.0;
        let stopped = before != 0.0 && now == 0.0;
        let reversed = before * now < 0.0;
        if started || stopped || reversed {
            let speed = if started {
                now.abs()
            } else {
                self.segment_peak
            };
            let amp = self.running_level(speed, drive.max_speed_rad_s) * self.params.click_gain;
            let len = (uniform(&mut self.rng, 1e-3, 3e-3) * FS) as usize;
            self.click = Some(Click {
                left: len,
                amp: amp as f32,
                decay: libm::exp(-4.0 / len.max(1) as f64) as f32,
            });
            self.segment_peak = 0.0;
        }
        self.segment_peak = self.segment_peak.max(drive.velocity_end_rad_s.abs());
        self.prev_desired = now;
    }

    /// Adds the motor's sound for one substep to `out`.
    pub(crate) fn render(&mut self, drive: &MotorDrive, out: &mut [f32; SUBSTEP_SAMPLES]) {
        self.update_clicks(drive);
        let banks = NoiseBanks::get();
        let moving = drive
            .velocity_start_rad_s
            .abs()
            .max(drive.velocity_end_rad_s.abs())
            > SILENT_RAD_S;
        if moving {
            if self.level_countdown == 0 {
                let rho =
                    libm::exp(-std::f64::consts::TAU * 6.0 * SUBSTEP_S * f64::from(LEVEL_EVERY));
                let sigma = self.params.wobble_db / 2.0;
                self.wobble_db = self.wobble_db * rho
                    + sigma * libm::sqrt(1.0 - rho * rho) * normal(&mut self.rng);
                let target = self.running_level(drive.velocity_end_rad_s, drive.max_speed_rad_s)
                    * libm::exp(self.wobble_db * std::f64::consts::LN_10 / 20.0);
                self.level_step =
                    (target as f32 - self.level) / (LEVEL_EVERY as usize * SUBSTEP_SAMPLES) as f32;
                self.level_countdown = LEVEL_EVERY;
            }
            self.level_countdown -= 1;
            let table = SineTable::get();
            let rate = GEAR_RATIO / std::f64::consts::TAU / FS * 4_294_967_296.0;
            let (w0, w1) = (
                drive.velocity_start_rad_s.abs(),
                drive.velocity_end_rad_s.abs(),
            );
            let [a1, a2, a3, a4, a5, a6] = self.params.harmonic_amps;
            let (gear, gear_amp) = (self.params.gear_teeth, self.params.gear_amp);
            for (i, o) in out.iter_mut().enumerate() {
                let t = (i + 1) as f64 / SUBSTEP_SAMPLES as f64;
                let inc = ((w0 + (w1 - w0) * t) * rate) as u32;
                self.phase = self.phase.wrapping_add(inc);
                self.level = (self.level + self.level_step).max(0.0);
                // sin(kφ) for k = 1..6 by the Chebyshev recurrence from one sine and one cosine.
                let s1 = table.sin(self.phase);
                let c2 = 2.0 * table.sin(self.phase.wrapping_add(QUARTER_TURN));
                let s2 = c2 * s1;
                let s3 = c2 * s2 - s1;
                let s4 = c2 * s3 - s2;
                let s5 = c2 * s4 - s3;
                let s6 = c2 * s5 - s4;
                let tone = a1 * s1
                    + a2 * s2
                    + a3 * s3
                    + a4 * s4
                    + a5 * s5
                    + a6 * s6
                    + gear_amp * table.sin(self.phase.wrapping_mul(gear));
                let hiss = self.params.hiss_amp * self.hiss.next(&banks.hiss);
                *o += self.level * (tone + hiss);
            }
        } else {
            self.level = 0.0;
            self.level_countdown = 0;
            if drive.pressing {
                for o in out.iter_mut() {
                    *o += self.params.press_hum_ref * self.hiss.next(&banks.hiss);
                }
            }
        }
        if let Some(click) = self.click.as_mut() {
            for o in out.iter_mut().take(click.left) {
                *o += click.amp * self.burst.next(&banks.white);
                click.amp *= click.decay;
            }
            click.left = click.left.saturating_sub(SUBSTEP_SAMPLES);
            if click.left == 0 {
                self.click = None;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::stream::{Stream, stream_rng};
    use shared::config::sim::SimSettings;

    fn sut() -> MotorNoise {
        let settings = SimSettings::paper();
        let mut rng = stream_rng(3, Stream::SessionMotor, 0);
        let params = MotorParams::draw(&settings.motor, 1.0, &mut Draw::new(&mut rng, false));
        MotorNoise::new(params, stream_rng(3, Stream::EpisodeMotor, 0))
    }

    fn rms_at(speed: f64, substeps: usize) -> f64 {
        let mut sut = sut();
        let drive = MotorDrive {
            velocity_start_rad_s: speed,
            velocity_end_rad_s: speed,
            desired_rad_s: speed,
            pressing: false,
            max_speed_rad_s: 8.07,
        };
        let mut sum = 0.0;
        let mut count = 0;
        for s in 0..substeps {
            let mut block = [0.0; SUBSTEP_SAMPLES];
            sut.render(&drive, &mut block);
            if s > 100 {
                sum += block.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>();
                count += SUBSTEP_SAMPLES;
            }
        }
        (sum / count.max(1) as f64).sqrt()
    }

    #[test]
    fn level_at_top_speed_matches_the_setting() {
        let db = 20.0 * rms_at(8.07, 4410).log10();
        assert!((db + 48.0).abs() < 1.5, "{db}");
    }

    #[test]
    fn the_motor_is_silent_at_rest_and_quieter_when_slow() {
        assert_eq!(rms_at(0.0, 500), 0.0);
        assert!(rms_at(2.0, 2000) < rms_at(8.0, 2000) * 0.3);
    }

    #[test]
    fn a_start_clicks() {
        let mut sut = sut();
        let mut block = [0.0; SUBSTEP_SAMPLES];
        let drive = MotorDrive {
            desired_rad_s: 8.0,
            max_speed_rad_s: 8.07,
            ..MotorDrive::default()
        };
        sut.render(&drive, &mut block);
        assert!(block.iter().any(|v| v.abs() > 1e-4));
    }

    #[test]
    fn the_rotor_fundamental_is_at_103_hz_per_rad_s() {
        let f_r = GEAR_RATIO / std::f64::consts::TAU;
        assert!((f_r - 103.3).abs() < 0.1);
    }
}
