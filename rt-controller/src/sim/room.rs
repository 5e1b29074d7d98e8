//! The path from the pad to the converter: [`RoomParams`] / [`Room`] (table reflection and a
//! diffuse tail) and [`MicParams`] / [`MicChain`] (coupling high-pass, optional LO-CUT,
//! spectral tilt and gain).
//!
//! Every stage is linear and time-invariant, so the order is free: the microphone's filters
//! and gain run first, where the signal (pad and motor) is silent most of the time and the
//! stage can be skipped, and the room runs on full-scale samples.
//!
//! The tail is a 4-line feedback delay network with an orthogonal (Hadamard) mix; each line's
//! loop gain gives the drawn RT60, and the input gain is set once per session so the tail's
//! impulse-response energy is `tail_level_db` relative to the direct sound. The network is
//! skipped while its input and state are silent.

use shared::config::sim::{MicSim, RoomSim};

use super::filter::{BUTTERWORTH_Q, Biquad};
use super::stream::Draw;
use super::timebase::{FS, SUBSTEP_SAMPLES};

const REFLECTION_LEN: usize = 256;
const TAIL_DELAYS: [usize; 4] = [1423, 1777, 2137, 2593];
const TAIL_LEN: usize = 4096;
/// Below this (full scale, about −110 dBFS, far under one int16 step) a stage counts as silent.
const SILENT: f32 = 3e-6;
const TAIL_MASK: usize = TAIL_LEN - 1;
const REFLECTION_MASK: usize = REFLECTION_LEN - 1;
/// Speed of sound (m/s).
const SOUND_M_S: f64 = 343.0;
/// Distance at which the microphone gain is nominal (m).
const NOMINAL_DISTANCE_M: f64 = 0.3;

/// The room's session values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct RoomParams {
    /// Reflection delay after the direct sound (samples).
    pub reflection_delay: usize,
    /// Reflection gain.
    pub reflection_gain: f32,
    /// Tail RT60 (s).
    pub rt60_s: f64,
    /// Tail energy relative to the direct sound (dB).
    pub tail_level_db: f64,
}

impl RoomParams {
    /// Session values.
    pub(crate) fn draw(room: &RoomSim, draw: &mut Draw<'_>) -> Self {
        Self {
            reflection_delay: ((draw.span(room.reflection_delay_ms) * 1e-3 * FS).round() as usize)
                .clamp(1, REFLECTION_LEN - 1),
            reflection_gain: draw.span(room.reflection_gain) as f32,
            rt60_s: draw.span(room.rt60_s),
            tail_level_db: draw.span(room.tail_level_db),
        }
    }
}

/// Table reflection plus diffuse tail.
#[derive(Debug, Clone)]
pub(crate) struct Room {
    params: RoomParams,
    direct: Box<[f32; REFLECTION_LEN]>,
    direct_pos: usize,
    lines: [Box<[f32; TAIL_LEN]>; 4],
    line_pos: usize,
    loop_gain: [f32; 4],
    input_gain: f32,
    quiet_samples: usize,
}

impl Room {
    /// A silent room.
    pub(crate) fn new(params: RoomParams) -> Self {
        let loop_gain =
            TAIL_DELAYS.map(|d| libm::pow(10.0, -3.0 * d as f64 / (params.rt60_s * FS)) as f32);
        let mut room = Self {
            params,
            direct: Box::new([0.0; REFLECTION_LEN]),
            direct_pos: 0,
            lines: std::array::from_fn(|_| Box::new([0.0; TAIL_LEN])),
            line_pos: 0,
            loop_gain,
            input_gain: 1.0,
            quiet_samples: usize::MAX,
        };
        room.input_gain = room.calibrated_input_gain();
        room.reset();
        room
    }

    /// Input gain that makes the tail's impulse-response energy `tail_level_db`.
    fn calibrated_input_gain(&mut self) -> f32 {
        self.reset();
        self.input_gain = 1.0;
        self.quiet_samples = 0;
        let mut energy = 0.0f64;
        let n = (self.params.rt60_s * FS * 1.2) as usize;
        for i in 0..n {
            let y = self.tail_tick(if i == 0 { 1.0 } else { 0.0 });
            energy += f64::from(y) * f64::from(y);
        }
        let target = libm::pow(10.0, self.params.tail_level_db / 10.0);
        libm::sqrt(target / energy.max(1e-30)) as f32
    }

    /// Silences the room.
    pub(crate) fn reset(&mut self) {
        self.direct.iter_mut().for_each(|v| *v = 0.0);
        self.lines
            .iter_mut()
            .for_each(|l| l.iter_mut().for_each(|v| *v = 0.0));
        self.quiet_samples = usize::MAX;
    }

    #[inline]
    fn tail_tick(&mut self, x: f32) -> f32 {
        let pos = self.line_pos;
        let mut outs = [0.0f32; 4];
        for ((out, line), d) in outs.iter_mut().zip(self.lines.iter()).zip(TAIL_DELAYS) {
            *out = line
                .get((pos + TAIL_LEN - d) & TAIL_MASK)
                .copied()
                .unwrap_or(0.0);
        }
        let [a, b, c, d] = outs;
        let mixed = [
            0.5 * (a + b + c + d),
            0.5 * (a - b + c - d),
            0.5 * (a + b - c - d),
            0.5 * (a - b - c + d),
        ];
        let input = self.input_gain * x;
        for ((line, m), g) in self.lines.iter_mut().zip(mixed).zip(self.loop_gain) {
            if let Some(slot) = line.get_mut(pos & TAIL_MASK) {
                *slot = g * m + input;
            }
        }
        self.line_pos = (pos + 1) & TAIL_MASK;
        0.5 * (a + b + c + d)
    }

    /// Replaces `block` with the direct sound plus reflection plus tail.
    pub(crate) fn process(&mut self, block: &mut [f32; SUBSTEP_SAMPLES]) {
        let input_silent = block.iter().all(|v| v.abs() < SILENT);
        if input_silent && self.quiet_samples > TAIL_LEN {
            // Nothing in flight: the reflection line and the tail are all zeros.
            block.fill(0.0);
            return;
        }
        for x in block.iter_mut() {
            let dry = *x;
            let delayed = self
                .direct
                .get(
                    (self.direct_pos + REFLECTION_LEN - self.params.reflection_delay)
                        & REFLECTION_MASK,
                )
                .copied()
                .unwrap_or(0.0);
            if let Some(slot) = self.direct.get_mut(self.direct_pos & REFLECTION_MASK) {
                *slot = dry;
            }
            self.direct_pos = (self.direct_pos + 1) & REFLECTION_MASK;
            let early = dry + self.params.reflection_gain * delayed;
            let tail = self.tail_tick(early);
            *x = early + tail;
            if x.abs() < SILENT && dry.abs() < SILENT {
                self.quiet_samples = self.quiet_samples.saturating_add(1);
            } else {
                self.quiet_samples = 0;
            }
        }
        if self.quiet_samples > TAIL_LEN {
            self.reset();
        }
    }
}

/// The microphone's session values (the episode varies only the gain).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct MicParams {
    /// Gain from reference units to full scale, including distance (linear).
    pub gain: f64,
    /// Level of this microphone set-up against the nominal one (dB): the gain's offset plus
    /// the 1/r law of the distance.
    pub level_offset_db: f64,
    /// Acoustic delay from pad to capsule (samples).
    pub propagation_samples: f64,
    /// Spectral tilt (dB per decade).
    pub tilt_db_per_decade: f64,
    /// Coupling high-pass corner (Hz).
    pub highpass_hz: f64,
    /// LO-CUT corner (Hz), 0 when off.
    pub lo_cut_hz: f64,
}

impl MicParams {
    /// Session values; `reference_peak_dbfs` is where a nominal tap lands at nominal gain.
    pub(crate) fn draw(mic: &MicSim, reference_peak_dbfs: f64, draw: &mut Draw<'_>) -> Self {
        let gain_db = draw.span(mic.gain_db);
        let distance_m = draw.span(mic.distance_m).max(0.01);
        Self {
            gain: libm::pow(10.0, (reference_peak_dbfs + gain_db) / 20.0) * NOMINAL_DISTANCE_M
                / distance_m,
            level_offset_db: gain_db + 20.0 * libm::log10(NOMINAL_DISTANCE_M / distance_m),
            propagation_samples: distance_m / SOUND_M_S * FS,
            tilt_db_per_decade: draw.span(mic.tilt_db_per_decade),
            highpass_hz: mic.highpass_hz,
            lo_cut_hz: mic.lo_cut_hz,
        }
    }
}

/// High-pass, optional LO-CUT, tilt and gain.
#[derive(Debug, Clone)]
pub(crate) struct MicChain {
    highpass: Biquad,
    lo_cut: Option<Biquad>,
    tilt: Option<Biquad>,
    tilt_trim: f64,
    gain: f64,
    idle: bool,
}

impl MicChain {
    /// A chain for the session's microphone with the episode's gain offset (dB).
    pub(crate) fn new(params: &MicParams, episode_gain_db: f64) -> Self {
        let tilt = (params.tilt_db_per_decade != 0.0)
            .then(|| Biquad::high_shelf(1000.0, 2.0 * params.tilt_db_per_decade));
        Self {
            highpass: Biquad::highpass(params.highpass_hz, BUTTERWORTH_Q),
            lo_cut: (params.lo_cut_hz > 0.0)
                .then(|| Biquad::highpass(params.lo_cut_hz, BUTTERWORTH_Q)),
            tilt,
            tilt_trim: libm::pow(10.0, -params.tilt_db_per_decade / 20.0),
            gain: params.gain * libm::pow(10.0, episode_gain_db / 20.0),
            idle: true,
        }
    }

    /// Sets the episode's gain (linear, already including the session gain).
    pub(crate) fn set_gain(&mut self, params: &MicParams, episode_gain_db: f64) {
        self.gain = params.gain * libm::pow(10.0, episode_gain_db / 20.0);
    }

    /// Clears the filter state.
    pub(crate) fn reset(&mut self) {
        self.idle = true;
        self.highpass.reset();
        if let Some(f) = self.lo_cut.as_mut() {
            f.reset();
        }
        if let Some(f) = self.tilt.as_mut() {
            f.reset();
        }
    }

    /// Filters and scales `block` into full-scale units; skipped while input and output are silent.
    pub(crate) fn process(&mut self, block: &mut [f32; SUBSTEP_SAMPLES]) {
        let input_silent = block.iter().all(|v| *v == 0.0);
        if input_silent && self.idle {
            return;
        }
        let mut loud = false;
        for x in block.iter_mut() {
            let mut y = self.highpass.process(f64::from(*x));
            if let Some(f) = self.lo_cut.as_mut() {
                y = f.process(y);
            }
            if let Some(f) = self.tilt.as_mut() {
                y = f.process(y) * self.tilt_trim;
            }
            *x = (y * self.gain) as f32;
            loud |= x.abs() >= SILENT;
        }
        if input_silent && !loud {
            // The filters' decaying state is inaudible; clearing it also keeps it from denormals.
            self.reset();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(tail_level_db: f64) -> RoomParams {
        RoomParams {
            reflection_delay: 110,
            reflection_gain: 0.5,
            rt60_s: 0.4,
            tail_level_db,
        }
    }

    fn impulse_response(sut: &mut Room, samples: usize) -> Vec<f32> {
        let mut out = Vec::new();
        for s in 0..samples / SUBSTEP_SAMPLES {
            let mut block = [0.0; SUBSTEP_SAMPLES];
            if s == 0 {
                block[0] = 1.0;
            }
            sut.process(&mut block);
            out.extend_from_slice(&block);
        }
        out
    }

    #[test]
    fn the_reflection_arrives_after_its_delay_with_its_gain() {
        let mut sut = Room::new(params(-60.0));
        let ir = impulse_response(&mut sut, 400);
        assert!((ir[0] - 1.0).abs() < 1e-3);
        assert!((ir[110] - 0.5).abs() < 1e-2, "{}", ir[110]);
    }

    #[test]
    fn the_tail_energy_matches_its_level() {
        let mut sut = Room::new(params(-16.0));
        let ir = impulse_response(&mut sut, 44_100);
        let early: f32 = 1.0 + 0.25;
        let tail: f32 = ir[1400..].iter().map(|v| v * v).sum();
        let db = 10.0 * (tail / early).log10();
        assert!((-20.0..-13.0).contains(&db), "{db}");
    }

    #[test]
    fn a_silent_room_stays_silent_and_goes_idle_after_a_sound() {
        let mut sut = Room::new(params(-16.0));
        let ir = impulse_response(&mut sut, 44_100 * 3);
        assert!(ir[44_100 * 2..].iter().all(|v| *v == 0.0));
    }

    #[test]
    fn mic_gain_follows_the_inverse_distance_law() {
        let mic = MicSim::default();
        let mut rng = crate::sim::stream::stream_rng(1, crate::sim::stream::Stream::SessionRoom, 0);
        let near = MicParams::draw(&mic, -6.0, &mut Draw::new(&mut rng, false));
        let mut far_mic = mic.clone();
        far_mic.distance_m.nominal = 0.45;
        let far = MicParams::draw(&far_mic, -6.0, &mut Draw::new(&mut rng, false));
        assert!((near.gain / far.gain - 1.5).abs() < 1e-9);
        assert!(far.propagation_samples > near.propagation_samples);
    }
}
