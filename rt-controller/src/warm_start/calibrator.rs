//! [`Calibrator`]: fits the scripted tap to the reference on the rig, one probe episode at a
//! time, with nothing assumed about the rig but its control settings.
//!
//! The script has one stroke per reference beat. Two models are fitted from the probes:
//! - **loudness**: a stroke's peak rises with its ramp speed as `peak = c + 20 α log10(v)`. The
//!   first probe strikes at the velocity limit, the second at [`SLOPE_SPEED_RATIO`] of it; the
//!   two peaks give each stroke's `α` (within [`ALPHA_MIN`], [`ALPHA_MAX`]) and `c`. Every
//!   further probe refits both over all the stroke's probes (least squares).
//! - **lead**: the time from a stroke's start to its attack is the travel to the pad at the
//!   ramp speed plus a lag, `lead = d / v + lag`, with `d` the pad's contact angle as the loop
//!   measured it (where the finger stopped, `PadContact`) less the rest angle, and `lag` the
//!   latest probe's lead less its travel time. Before the first probe, `d` is taken as the whole
//!   joint range and the lag as zero. A quiet beat's slow ramp from rest can need a lead longer
//!   than the time there is: from the episode's start for the first beat, from the previous
//!   beat's aimed attack for a later one. Such a stroke starts then, and its ramp starts nearer
//!   the pad (`ScriptedTap::ramp_from_rad`), so that `d` less the ramp's head start, at `v`,
//!   plus the lag, still meets its attack; its lag is measured over the ramp it played.
//!
//! After each probe the strokes are paired with the beats heard (in order when the counts
//! agree, else each reference beat with the nearest unused one) and each paired stroke is set
//! for the next probe: its speed to the one the loudness model puts at the reference's level
//! (within `[MIN_SPEED_RAD_S, control.velocity_limit_rad_s]`), its start to the aimed attack
//! ([`crate::score::aim`]) less the lead at that speed. The aim is measured on the rig's own
//! sound: the rig's tap rises differently from a person's (the motor is heard before it), so
//! its librosa beat may fall in another frame than the reference's for the same attack. Each
//! probe is shifted in time and analysed again ([`landing_windows_s`]) to find the attacks that
//! put each beat in the reference beat's frame; the aim is the middle of those that also keep
//! the attack within the success bound of the reference's. A stroke nobody heard is sped up by
//! 40 % (it was too soft to count, or missed the pad).
//!
//! A probe that succeeds (by [`EpisodeSummary::judge`]) leaves the script as it is; calibration
//! is done after two successes in a row, once both slope probes were played.
//!
//! Started from a [`RigFit`] ([`Calibrator::starting_from`]), the slope probes are skipped:
//! every stroke is set from the fit's models before the first probe, and a probe at a single
//! probe moves the loudness model's level and keeps the fit's slope.
//! A finished calibration gives its own fit ([`Calibrator::rig_fit`]).

use shared::config::ControlSettings;
use shared::features::{ClipAnalyzer, ClipFeatures, FeatureError};
use shared::msg::{EpisodeSummary, SuccessCriterion};
use shared::reference::ReferenceTap;
use thiserror::Error;

use super::RigFit;
use crate::score::aim::{ReferenceAim, ShiftWindow, landing_windows_s};
use crate::score::attack::{StrokeSound, measure_strokes};
use crate::script::{MAX_STROKES, ScriptedTap};

/// Speed of the second slope probe, as a share of the first's (the velocity limit): far enough
/// apart that the level difference stands well above the rig's episode-to-episode spread.
pub const SLOPE_SPEED_RATIO: f64 = 0.6;
/// Smallest loudness exponent the fit accepts (a peak that barely grows with speed).
pub const ALPHA_MIN: f64 = 0.3;
/// Largest loudness exponent the fit accepts.
pub const ALPHA_MAX: f64 = 4.0;
/// Slowest stroke the calibration sets (rad/s).
const MIN_SPEED_RAD_S: f64 = 0.5;
/// Factor on the speed of a stroke nobody heard.
const UNHEARD_SPEED_FACTOR: f64 = 1.4;
/// Farthest a heard beat may be from a reference beat to be paired with it (s).
const PAIRING_WINDOW_S: f64 = 0.15;
/// Shortest travel assumed for the lead model (rad).
const MIN_TRAVEL_RAD: f64 = 0.05;
/// Successes in a row that end the calibration.
const SUCCESSES_TO_FINISH: u32 = 2;
/// Probes that measure the loudness slope before any fit: the velocity limit, then
/// [`SLOPE_SPEED_RATIO`] of it.
const SLOPE_PROBES: u32 = 2;

/// Why the script cannot be fitted to a reference.
#[derive(Debug, Error, PartialEq)]
pub enum CalibrationError {
    /// The reference has no beat to imitate.
    #[error("the reference has no beat, so there is no tap to fit the script to")]
    NoBeat,
    /// The reference has more beats than a script holds.
    #[error("the reference has {0} beats; the scripted tap holds at most {MAX_STROKES}")]
    TooManyBeats(usize),
    /// The clip analysis failed.
    #[error("analysing a probe: {0}")]
    Features(#[from] FeatureError),
}

/// How a probe went.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProbeOutcome {
    /// The probe matched the reference (beat count, onset and peak).
    pub success: bool,
    /// Strokes paired with a heard beat.
    pub paired: usize,
    /// Largest attack error of a paired stroke (ms, signed: late is positive).
    pub worst_attack_error_ms: f64,
    /// Largest level error of a paired stroke (dB, signed: loud is positive).
    pub worst_level_error_db: f64,
    /// The first stroke's fitted loudness exponent, once two speeds were heard.
    pub alpha: Option<f64>,
    /// How far below the reference the quietest stroke played at the velocity limit fell (dB,
    /// negative), when it fell short by more than the success bound: that beat's level is out
    /// of the rig's reach.
    pub short_at_full_speed_db: Option<f64>,
}

/// One stroke's loudness model: the `(log10 speed, peak dBFS)` of every probe it was heard in,
/// and the `(20 α, c)` of a rig fit it started from, if it did.
#[derive(Debug, Clone, Default, PartialEq)]
struct LevelModel {
    points: Vec<(f64, f64)>,
    prior: Option<(f64, f64)>,
}

impl LevelModel {
    fn add(&mut self, speed_rad_s: f64, peak_dbfs: f64) {
        if speed_rad_s > 0.0 && peak_dbfs.is_finite() {
            self.points.push((speed_rad_s.log10(), peak_dbfs));
        }
    }

    /// The fitted `(20 α, c)` of `peak = c + 20 α log10(v)`. With a prior, its slope through
    /// the probes heard (the prior itself when none was): the slope is the rig's, measured once
    /// at speeds far apart, and the probes of one reference play nearly one speed, which would
    /// fit a slope from noise. Without one, least squares once two speeds were heard.
    fn fit(&self) -> Option<(f64, f64)> {
        let n = self.points.len() as f64;
        let (sx, sy) = self
            .points
            .iter()
            .fold((0.0, 0.0), |(sx, sy), (x, y)| (sx + x, sy + y));
        let (mx, my) = (sx / n.max(1.0), sy / n.max(1.0));
        if let Some((slope, intercept)) = self.prior {
            return Some(if self.points.is_empty() {
                (slope, intercept)
            } else {
                (slope, my - slope * mx)
            });
        }
        let sxx: f64 = self.points.iter().map(|(x, _)| (x - mx).powi(2)).sum();
        if sxx < 1e-6 {
            return None;
        }
        let sxy: f64 = self.points.iter().map(|(x, y)| (x - mx) * (y - my)).sum();
        let slope = (sxy / sxx).clamp(20.0 * ALPHA_MIN, 20.0 * ALPHA_MAX);
        Some((slope, my - slope * mx))
    }

    /// The speed whose fitted peak is `peak_dbfs`, if the model is fitted.
    fn speed_for(&self, peak_dbfs: f64) -> Option<f64> {
        let (slope, intercept) = self.fit()?;
        Some(10f64.powf((peak_dbfs - intercept) / slope))
    }
}

/// What a calibration has learned of one reference on one rig, to go on with later
/// ([`Calibrator::state`], [`Calibrator::resume`]): its script, each stroke's lag and where
/// each stroke's attack is aimed from the reference's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationState {
    /// The script to play next.
    pub script: ScriptedTap,
    /// Each stroke's lag, from the end of its ramp's travel to its attack (s).
    pub lag_s: [f64; MAX_STROKES],
    /// Each stroke's aimed attack, from the reference's attack (s).
    pub frame_offsets_s: [f64; MAX_STROKES],
}

/// The scripted tap being fitted to one reference, and what fitting it needs.
#[derive(Debug)]
pub struct Calibrator {
    script: ScriptedTap,
    reference: Vec<StrokeSound>,
    frame_offsets_s: [f64; MAX_STROKES],
    max_speed_rad_s: f64,
    levels: [LevelModel; MAX_STROKES],
    lag_s: [f64; MAX_STROKES],
    travel_rad: f64,
    probes: u32,
    slope_probes: u32,
    analyzer: ClipAnalyzer,
    features: ClipFeatures,
    criterion: SuccessCriterion,
    successes_in_a_row: u32,
    /// While following the rig ([`Calibrator::following`]): the least share of a matched
    /// episode's lag error a stroke's lag moves by, after which the stroke is aimed again.
    follow_gain: Option<f64>,
    /// Each stroke's lags heard since it was last set from one episode alone.
    lags_heard: [u32; MAX_STROKES],
}

impl Calibrator {
    /// A calibrator for `reference`, whose strokes and frame offsets are `aim`, with the joint
    /// limits of `control`, judging probes by `criterion`; the first probe strikes every
    /// stroke at the velocity limit, aimed with the lead of a travel over the whole joint
    /// range.
    pub fn new(
        reference: &ReferenceTap,
        aim: &ReferenceAim,
        control: &ControlSettings,
        criterion: SuccessCriterion,
    ) -> Result<Self, CalibrationError> {
        let rate = reference.features().sample_rate_hz;
        let strokes = aim.strokes().to_vec();
        match strokes.len() {
            0 => return Err(CalibrationError::NoBeat),
            n if n > MAX_STROKES => return Err(CalibrationError::TooManyBeats(n)),
            _ => {}
        }
        let max_speed_rad_s = control.velocity_limit_rad_s.max(MIN_SPEED_RAD_S);
        let max_len = reference.samples().len() + reference.samples_per_step();
        let mut sut = Self {
            script: ScriptedTap {
                starts_s: [0.0; MAX_STROKES],
                speeds_rad_s: [max_speed_rad_s; MAX_STROKES],
                ramp_from_rad: [control.rest_angle_rad; MAX_STROKES],
                strokes: strokes.len(),
                rest_rad: control.rest_angle_rad,
                reach_rad: control.angle_max_rad,
                dwell_s: ScriptedTap::DEFAULT_DWELL_S,
            },
            reference: strokes,
            frame_offsets_s: aim.aim_offsets_s(),
            max_speed_rad_s,
            levels: Default::default(),
            lag_s: [0.0; MAX_STROKES],
            travel_rad: (control.angle_max_rad - control.rest_angle_rad).max(MIN_TRAVEL_RAD),
            probes: 0,
            slope_probes: SLOPE_PROBES,
            analyzer: ClipAnalyzer::new(rate, max_len)?,
            features: ClipFeatures::with_capacity(max_len),
            criterion,
            successes_in_a_row: 0,
            follow_gain: None,
            lags_heard: [0; MAX_STROKES],
        };
        for k in 0..sut.reference.len() {
            sut.aim_stroke(k, 0.0);
        }
        sut.keep_strokes_in_order();
        Ok(sut)
    }

    /// This calibrator, with every stroke set from `fit` instead of the first probe's guess:
    /// the speed its loudness model puts at the beat's level, the start its lead model puts at
    /// the aimed attack. The slope probes are skipped.
    pub fn starting_from(mut self, fit: &RigFit) -> Self {
        let prior = (fit.level_slope_db_per_decade, fit.level_at_1_rad_s_dbfs);
        for level in &mut self.levels {
            level.prior = Some(prior);
        }
        self.lag_s = [fit.lag_s; MAX_STROKES];
        self.travel_rad = fit.travel_rad.max(MIN_TRAVEL_RAD);
        self.slope_probes = 0;
        for (k, reference) in self.reference.iter().enumerate() {
            if let Some(v) = self.script.speeds_rad_s.get_mut(k) {
                *v = fit
                    .speed_for(reference.peak_dbfs)
                    .clamp(MIN_SPEED_RAD_S, self.max_speed_rad_s);
            }
        }
        for k in 0..self.reference.len() {
            self.aim_stroke(k, 0.0);
        }
        self.keep_strokes_in_order();
        self
    }

    /// This calibrator, following a rig whose plan already matches: after an episode that
    /// matched, each stroke's lag becomes the mean of the lags heard since the stroke was last
    /// set from one episode alone, or moves by `gain` (0 to 1) of the error once that mean
    /// would weigh the episode less, and its speed is set from the loudness model again. A plan
    /// that matched near the edge of the success bound is so moved to its middle, without
    /// chasing one episode's noise, and a plan played from elsewhere (a fine-tune's) takes the
    /// lag its first episode shows. After a miss a stroke is set from that episode alone, as
    /// after a probe.
    pub fn following(mut self, gain: f64) -> Self {
        self.follow_gain = Some(gain.clamp(0.0, 1.0));
        self
    }

    /// What this calibration has learned so far.
    pub fn state(&self) -> CalibrationState {
        CalibrationState {
            script: self.script,
            lag_s: self.lag_s,
            frame_offsets_s: self.frame_offsets_s,
        }
    }

    /// Goes on from `state`, what a calibration of the same reference learned before (a
    /// fine-tune's probes): its script plays next, and its lags and aims replace these, each
    /// lag counted as heard once. A state of another stroke count is ignored.
    pub fn resume(&mut self, state: CalibrationState) {
        if state.script.strokes == self.script.strokes {
            self.script = state.script;
            self.lag_s = state.lag_s;
            self.frame_offsets_s = state.frame_offsets_s;
            self.lags_heard = [1; MAX_STROKES];
        }
    }

    /// Plays `script` next (one a calibration fitted before, with as many strokes as the
    /// reference has beats) instead of the one it set; a script of another stroke count is
    /// ignored.
    pub fn play_next(&mut self, script: ScriptedTap) {
        if script.strokes == self.script.strokes {
            self.script = script;
        }
    }

    /// How far below the reference's level the quietest beat falls at the velocity limit by
    /// `fit` (dB, negative), when by more than the success bound: the fit says, before any
    /// probe, that the rig cannot make that beat's level.
    pub fn short_by_fit_db(&self, fit: &RigFit) -> Option<f64> {
        let full_speed_dbfs = fit.level_at_1_rad_s_dbfs
            + fit.level_slope_db_per_decade * self.max_speed_rad_s.log10();
        self.reference
            .iter()
            .map(|stroke| full_speed_dbfs - stroke.peak_dbfs)
            .filter(|short| *short < -f64::from(self.criterion.peak_error_db_max))
            .min_by(f64::total_cmp)
    }

    /// The rig's models as this calibration measured them on its first stroke, once it is done
    /// ([`Calibrator::is_done`]); `None` before, or when the loudness model has no fit.
    pub fn rig_fit(&self) -> Option<RigFit> {
        if !self.is_done() {
            return None;
        }
        let (slope, intercept) = self.levels.first()?.fit()?;
        Some(RigFit {
            level_slope_db_per_decade: slope,
            level_at_1_rad_s_dbfs: intercept,
            travel_rad: self.travel_rad,
            lag_s: *self.lag_s.first()?,
        })
    }

    /// The script to play next.
    pub fn script(&self) -> &ScriptedTap {
        &self.script
    }

    /// Where each stroke's attack is aimed (s): the reference's attack moved to the middle of
    /// the attacks that put the rig's beat in the reference's frame within the success bound.
    pub fn aimed_attacks_s(&self) -> Vec<f64> {
        self.reference
            .iter()
            .zip(&self.frame_offsets_s)
            .map(|(stroke, offset)| stroke.attack_s + offset)
            .collect()
    }

    /// Starts calibrating again from the current script (after the rig changed): the next
    /// probes must match anew.
    pub fn recalibrate(&mut self) {
        self.successes_in_a_row = 0;
    }

    /// True once both slope probes were played and enough probes in a row have matched.
    pub fn is_done(&self) -> bool {
        self.probes >= self.slope_probes && self.successes_in_a_row >= SUCCESSES_TO_FINISH
    }

    /// Learns from one probe: `clip` is its aligned audio, `summary` its score and `pad_rad`
    /// the pad's contact angle as the loop measured it, if the finger has touched it.
    pub fn observe(
        &mut self,
        clip: &[f32],
        summary: &EpisodeSummary,
        pad_rad: Option<f64>,
    ) -> Result<ProbeOutcome, CalibrationError> {
        self.analyzer.analyze_into(clip, &mut self.features)?;
        let heard = measure_strokes(
            clip,
            self.features.sample_rate_hz,
            &self.features.beat_times_s,
        );
        let pairs = pair(&self.reference, &heard);
        let success = summary.judge(&self.criterion).success;
        let reference_beats: Vec<f64> = self.reference.iter().map(|r| r.beat_s).collect();
        let landing = landing_windows_s(
            clip,
            self.features.sample_rate_hz,
            &reference_beats,
            &mut self.analyzer,
            &mut self.features,
        )?;
        if let Some(pad_rad) = pad_rad {
            self.travel_rad = (pad_rad - self.script.rest_rad).max(MIN_TRAVEL_RAD);
        }
        self.probes += 1;
        let mut outcome = ProbeOutcome {
            success,
            paired: pairs.iter().flatten().count(),
            worst_attack_error_ms: 0.0,
            worst_level_error_db: 0.0,
            alpha: None,
            short_at_full_speed_db: None,
        };
        let played = self.script;
        let references = self.reference.clone();
        for (k, (reference, paired)) in references.iter().zip(&pairs).enumerate() {
            let heard_stroke = paired.and_then(|j| heard.get(j));
            let (Some(&start), Some(&speed)) = (played.starts_s.get(k), played.speeds_rad_s.get(k))
            else {
                continue;
            };
            let Some(h) = heard_stroke else {
                if !success {
                    self.set_speed_and_aim(k, speed * UNHEARD_SPEED_FACTOR);
                }
                continue;
            };
            let attack_error_s = h.attack_s - reference.attack_s;
            let level_error_db = h.peak_dbfs - reference.peak_dbfs;
            if attack_error_s.abs() > outcome.worst_attack_error_ms.abs() * 1e-3 {
                outcome.worst_attack_error_ms = attack_error_s * 1e3;
            }
            if level_error_db.abs() > outcome.worst_level_error_db.abs() {
                outcome.worst_level_error_db = level_error_db;
            }
            if speed >= self.max_speed_rad_s
                && level_error_db < -f64::from(self.criterion.peak_error_db_max)
            {
                outcome.short_at_full_speed_db = Some(
                    outcome
                        .short_at_full_speed_db
                        .map_or(level_error_db, |short| short.min(level_error_db)),
                );
            }
            if let Some(model) = self.levels.get_mut(k) {
                model.add(speed, h.peak_dbfs);
            }
            let ramp_rad = self.ramp_rad(played.ramp_from_rad.get(k).copied());
            let heard_lag_s = h.attack_s - start - ramp_rad / speed;
            let gain = self.lag_gain(k, success);
            if let Some(lag) = self.lag_s.get_mut(k) {
                *lag = if gain >= 1.0 {
                    heard_lag_s
                } else {
                    *lag + gain * (heard_lag_s - *lag)
                };
            }
            if !success || self.probes < self.slope_probes {
                let window = landing.get(k).copied().flatten();
                self.set_stroke(k, reference, h, window);
            } else if self.follow_gain.is_some() {
                self.refine_stroke(k, reference);
            }
        }
        outcome.alpha = self
            .levels
            .first()
            .and_then(LevelModel::fit)
            .map(|(slope, _)| slope / 20.0);
        self.successes_in_a_row = if success && self.probes >= self.slope_probes {
            self.successes_in_a_row + 1
        } else {
            0
        };
        self.keep_strokes_in_order();
        Ok(outcome)
    }

    /// Sets stroke `k` for the next probe after it sounded as `heard`, where `landing` is the
    /// range of shifts of its sound that put its beat in the reference beat's frame: the second
    /// slope probe plays it at [`SLOPE_SPEED_RATIO`] of the velocity limit, later ones at the
    /// speed the loudness model puts at the reference's level. Its start aims the attack with
    /// the lead model at the middle of the attacks that land in the frame and keep within the
    /// success bound.
    fn set_stroke(
        &mut self,
        k: usize,
        reference: &StrokeSound,
        heard: &StrokeSound,
        landing: Option<ShiftWindow>,
    ) {
        let bound_s = self
            .criterion
            .attack_error_ms_max
            .map(|ms| f64::from(ms) * 1e-3);
        if let (Some(landing), Some(offset)) = (landing, self.frame_offsets_s.get_mut(k)) {
            let from_reference = heard.attack_s - reference.attack_s;
            let lands = ShiftWindow {
                early_s: from_reference + landing.early_s,
                late_s: from_reference + landing.late_s,
            };
            let bounded = bound_s.map_or(lands, |b| lands.within(b));
            *offset = if bounded.early_s <= bounded.late_s {
                bounded.middle_s()
            } else {
                bound_s.map_or(lands.middle_s(), |b| lands.middle_s().clamp(-b, b))
            };
        }
        let speed = if self.probes < self.slope_probes {
            self.max_speed_rad_s * SLOPE_SPEED_RATIO
        } else {
            self.speed_at_level(k, reference)
                .unwrap_or(self.max_speed_rad_s)
        };
        self.set_speed_and_aim(k, speed);
    }

    /// The speed stroke `k`'s loudness model puts at `reference`'s level, once it is fitted.
    fn speed_at_level(&self, k: usize, reference: &StrokeSound) -> Option<f64> {
        self.levels
            .get(k)
            .and_then(|model| model.speed_for(reference.peak_dbfs))
    }

    /// Sets stroke `k`'s speed to `speed_rad_s`, within the speeds a stroke may have, and aims
    /// it again at that speed.
    fn set_speed_and_aim(&mut self, k: usize, speed_rad_s: f64) {
        if let Some(v) = self.script.speeds_rad_s.get_mut(k) {
            *v = speed_rad_s.clamp(MIN_SPEED_RAD_S, self.max_speed_rad_s);
        }
        self.aim_stroke(k, 0.0);
    }

    /// The share of stroke `k`'s lag error an episode that `success`fully matched, or not,
    /// moves its lag by: all of it, but while following after a match, where the lags heard
    /// since the stroke was last set from one episode are averaged, down to the follow gain.
    fn lag_gain(&mut self, k: usize, success: bool) -> f64 {
        let Some(heard) = self.lags_heard.get_mut(k) else {
            return 1.0;
        };
        match self.follow_gain {
            Some(least) if success => {
                *heard += 1;
                (1.0 / f64::from(*heard)).max(least)
            }
            _ => {
                *heard = 1;
                1.0
            }
        }
    }

    /// Sets stroke `k`, which matched, again from the models: the speed the loudness model
    /// puts at the reference's level, the start the lead model puts at its aimed attack.
    fn refine_stroke(&mut self, k: usize, reference: &StrokeSound) {
        match self.speed_at_level(k, reference) {
            Some(speed) => self.set_speed_and_aim(k, speed),
            None => self.aim_stroke(k, 0.0),
        }
    }

    /// Starts stroke `k` so that, by the lead model at its speed, its attack meets the
    /// reference's aimed attack moved by `shift_s`. A stroke whose lead from rest would have it
    /// start before the episode, or before the previous stroke's aimed attack, ramps from
    /// nearer the pad instead, starting then: a quiet stroke's slow ramp from rest is too long
    /// for an early beat, or for two beats close together.
    fn aim_stroke(&mut self, k: usize, shift_s: f64) {
        let (Some(reference), Some(offset), Some(&lag), Some(&speed)) = (
            self.reference.get(k),
            self.frame_offsets_s.get(k),
            self.lag_s.get(k),
            self.script.speeds_rad_s.get(k),
        ) else {
            return;
        };
        let speed = speed.max(MIN_SPEED_RAD_S);
        let aimed_s = reference.attack_s + offset + shift_s;
        let earliest_s = k
            .checked_sub(1)
            .and_then(|previous| self.aimed_attack_s(previous))
            .unwrap_or(0.0);
        let ramp_rad = (speed * (aimed_s - earliest_s - lag)).clamp(0.0, self.travel_rad);
        if let (Some(start), Some(from)) = (
            self.script.starts_s.get_mut(k),
            self.script.ramp_from_rad.get_mut(k),
        ) {
            *from = self.script.rest_rad + (self.travel_rad - ramp_rad);
            *start = (aimed_s - ramp_rad / speed - lag).max(0.0);
        }
    }

    /// Where stroke `k`'s attack is aimed (s), if there is a stroke `k`.
    fn aimed_attack_s(&self, k: usize) -> Option<f64> {
        Some(self.reference.get(k)?.attack_s + self.frame_offsets_s.get(k)?)
    }

    /// The travel of a ramp from `from_rad` to the pad (rad): all of it from rest, or with no
    /// start given.
    fn ramp_rad(&self, from_rad: Option<f64>) -> f64 {
        let above_rest_rad = from_rad.map_or(0.0, |from| (from - self.script.rest_rad).max(0.0));
        (self.travel_rad - above_rest_rad).max(0.0)
    }

    /// Keeps each stroke's start after the previous one's.
    fn keep_strokes_in_order(&mut self) {
        let strokes = self.script.strokes;
        let mut previous = f64::NEG_INFINITY;
        for start in self.script.starts_s.iter_mut().take(strokes) {
            *start = start.max(previous);
            previous = *start;
        }
    }
}

/// For each reference stroke, the index of the heard stroke paired with it: in order when the
/// counts agree, else the nearest unused one within [`PAIRING_WINDOW_S`].
fn pair(reference: &[StrokeSound], heard: &[StrokeSound]) -> Vec<Option<usize>> {
    if reference.len() == heard.len() {
        return (0..heard.len()).map(Some).collect();
    }
    let mut used = vec![false; heard.len()];
    reference
        .iter()
        .map(|r| {
            let nearest = heard
                .iter()
                .enumerate()
                .filter(|(j, h)| {
                    !used.get(*j).copied().unwrap_or(true)
                        && (h.attack_s - r.attack_s).abs() <= PAIRING_WINDOW_S
                })
                .min_by(|(_, a), (_, b)| {
                    (a.attack_s - r.attack_s)
                        .abs()
                        .total_cmp(&(b.attack_s - r.attack_s).abs())
                })
                .map(|(j, _)| j);
            if let Some(slot) = nearest.and_then(|j| used.get_mut(j)) {
                *slot = true;
            }
            nearest
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::score::SoundtapScorer;
    use crate::sim::generated::GeneratedBeat;
    use crate::sim::reference::{synthesize_beats, to_float};
    use shared::config::RewardSettings;

    /// One second of low noise with a decaying 600 Hz tap of `amplitude` at `at_s`.
    fn tap_clip(at_s: f64, amplitude: f32) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        (0..44_100)
            .map(|i| {
                let t = i as f64 / 44_100.0 - at_s;
                let tap = if t >= 0.0 {
                    amplitude
                        * (-(t as f32) / 0.03).exp()
                        * (std::f32::consts::TAU * 600.0 * t as f32).sin()
                } else {
                    0.0
                };
                tap + 1e-3 * rng.random_range(-1.0f32..1.0)
            })
            .collect()
    }

    /// A calibrator for `reference`, aimed as the episode scorer aims it.
    fn calibrator_for(reference: &ReferenceTap) -> Result<Calibrator, CalibrationError> {
        let scorer = SoundtapScorer::new(
            &RewardSettings::default(),
            &SuccessCriterion::SOUNDTAP,
            reference,
        )
        .unwrap();
        Calibrator::new(
            reference,
            scorer.reference_aim(),
            &ControlSettings::default(),
            SuccessCriterion::SOUNDTAP,
        )
    }

    /// Beats at `onsets_s`, each at `level_db`.
    fn generated_beats<const N: usize>(onsets_s: [f64; N], level_db: f64) -> [GeneratedBeat; N] {
        onsets_s.map(|onset_s| GeneratedBeat { onset_s, level_db })
    }

    /// The reference the generator synthesizes for `beats`, as loaded.
    fn generated_reference(beats: &[GeneratedBeat]) -> ReferenceTap {
        let samples = to_float(&synthesize_beats(beats, 3));
        ReferenceTap::from_samples(&samples, 50, 1.0).unwrap()
    }

    fn calibrator(reference_at_s: f64) -> Calibrator {
        let reference =
            ReferenceTap::from_samples(&tap_clip(reference_at_s, 0.5), 50, 1.0).unwrap();
        calibrator_for(&reference).unwrap()
    }

    fn summary(peak_error_db: f32, matched: bool) -> EpisodeSummary {
        EpisodeSummary {
            beat_count: 1,
            reference_beat_count: 1,
            onset_error_ms: if matched { 0.0 } else { 23.2 },
            attack_error_ms: if matched { 0.5 } else { 20.0 },
            peak_error_db,
            ..EpisodeSummary::default()
        }
    }

    /// The amplitude of a tap `db` louder than 0.5.
    fn louder(db: f64) -> f32 {
        0.5 * 10f64.powf(db / 20.0) as f32
    }

    #[test]
    fn the_first_probe_strikes_at_the_velocity_limit_with_the_lead_of_the_whole_range() {
        let sut = calibrator(0.3);
        let control = ControlSettings::default();
        assert_eq!(sut.script().strokes, 1);
        assert_eq!(sut.script().speeds_rad_s[0], control.velocity_limit_rad_s);
        let aim_s = sut.frame_offsets_s[0];
        assert!(aim_s.abs() <= 0.005, "{aim_s}");
        let lead_s =
            (control.angle_max_rad - control.rest_angle_rad) / control.velocity_limit_rad_s;
        assert!((sut.script().starts_s[0] - (0.3 + aim_s - lead_s)).abs() < 0.002);
    }

    #[test]
    fn a_generated_triple_gets_one_stroke_per_beat_each_led_to_its_attack() {
        let beats = generated_beats([0.2, 0.45, 0.7], -3.0);
        let reference = generated_reference(&beats);
        let sut = calibrator_for(&reference).unwrap();
        let script = sut.script();
        assert_eq!(script.strokes, 3);
        let control = ControlSettings::default();
        let lead_s =
            (control.angle_max_rad - control.rest_angle_rad) / control.velocity_limit_rad_s;
        for (k, beat) in beats.iter().enumerate() {
            let aimed_s = script.starts_s[k] + lead_s;
            assert!(
                (aimed_s - beat.onset_s).abs() < 0.012,
                "stroke {k}: {script:?}"
            );
        }
    }

    #[test]
    fn two_slope_probes_fit_the_loudness_exponent_and_the_lead_from_the_measured_pad() {
        let mut sut = calibrator(0.3);
        let first = *sut.script();
        // The full-speed probe lands 20 ms late and 3 dB loud; the pad stopped the finger at
        // 0.6 rad.
        let one = sut
            .observe(
                &tap_clip(0.32, louder(3.0)),
                &summary(3.0, false),
                Some(0.6),
            )
            .unwrap();
        assert!((one.worst_attack_error_ms - 20.0).abs() < 1.0, "{one:?}");
        assert_eq!(one.alpha, None);
        let second = *sut.script();
        assert!((second.speeds_rad_s[0] - 0.6 * first.speeds_rad_s[0]).abs() < 1e-9);
        // The lead model: travel 0.6 - 0.087 rad at the new speed plus the lag the first probe
        // showed, ending at the aimed attack.
        let travel = 0.6 - first.rest_rad;
        let lag = (0.32 - first.starts_s[0]) - travel / first.speeds_rad_s[0];
        let aimed = 0.3 + sut.frame_offsets_s[0];
        let expected = aimed - (travel / second.speeds_rad_s[0] + lag);
        assert!((second.starts_s[0] - expected).abs() < 0.002, "{second:?}");
        // At 0.6 of the speed the tap is 6 dB quieter: alpha = 6 / (20 log10(1 / 0.6)) = 1.35.
        let two = sut
            .observe(
                &tap_clip(aimed, louder(-3.0)),
                &summary(-3.0, false),
                Some(0.6),
            )
            .unwrap();
        let alpha = two.alpha.unwrap();
        let expected_alpha = 6.0 / (20.0 * (1.0 / 0.6f64).log10());
        assert!((alpha - expected_alpha).abs() < 0.05, "{alpha}");
        // The speed that the fit puts at the reference's level: 3 dB below full speed.
        let third = sut.script();
        let expected_speed = first.speeds_rad_s[0] * 10f64.powf(-3.0 / (20.0 * expected_alpha));
        assert!(
            (third.speeds_rad_s[0] - expected_speed).abs() < 0.1,
            "{third:?}"
        );
    }

    #[test]
    fn matching_probes_finish_only_after_the_slope_probes() {
        let mut sut = calibrator(0.3);
        // A full-speed probe that matches still leads to the slope probe at a lower speed.
        sut.observe(&tap_clip(0.301, 0.5), &summary(0.5, true), Some(0.6))
            .unwrap();
        assert!(!sut.is_done());
        let slope_probe = *sut.script();
        assert!(slope_probe.speeds_rad_s[0] < 8.0);
        // From the second probe on, matching probes leave the script alone; two in a row end it.
        sut.observe(&tap_clip(0.301, 0.5), &summary(0.5, true), Some(0.6))
            .unwrap();
        assert!(!sut.is_done());
        assert_eq!(*sut.script(), slope_probe);
        sut.observe(&tap_clip(0.301, 0.5), &summary(0.5, true), Some(0.6))
            .unwrap();
        assert!(sut.is_done());
    }

    #[test]
    fn a_finished_calibration_gives_the_rig_fit_it_measured() {
        let mut sut = calibrator(0.3);
        assert_eq!(sut.rig_fit(), None);
        // Full speed 3 dB loud, then 0.6 of it 3 dB quiet: alpha 1.35, as above.
        sut.observe(
            &tap_clip(0.32, louder(3.0)),
            &summary(3.0, false),
            Some(0.6),
        )
        .unwrap();
        let aimed = 0.3 + sut.frame_offsets_s[0];
        sut.observe(
            &tap_clip(aimed, louder(-3.0)),
            &summary(-3.0, false),
            Some(0.6),
        )
        .unwrap();
        let last = *sut.script();
        for _ in 0..2 {
            sut.observe(&tap_clip(aimed, 0.5), &summary(0.0, true), Some(0.6))
                .unwrap();
        }
        assert!(sut.is_done());
        let fit = sut.rig_fit().unwrap();
        let expected_slope = 20.0 * 6.0 / (20.0 * (1.0 / 0.6f64).log10());
        assert!(
            (fit.level_slope_db_per_decade - expected_slope).abs() < 1.0,
            "{fit:?}"
        );
        assert!((fit.travel_rad - (0.6 - sut.script().rest_rad)).abs() < 1e-9);
        // The lag the last probe showed: its attack, less its start and travel time.
        let lag_s = aimed - last.starts_s[0] - fit.travel_rad / last.speeds_rad_s[0];
        assert!((fit.lag_s - lag_s).abs() < 0.002, "{fit:?} against {lag_s}");
    }

    /// A rig fit for the tests: 24 dB per decade of speed, -30 dBFS at 1 rad/s.
    const TEST_FIT: RigFit = RigFit {
        level_slope_db_per_decade: 24.0,
        level_at_1_rad_s_dbfs: -30.0,
        travel_rad: 0.5,
        lag_s: 0.01,
    };

    #[test]
    fn a_calibration_from_a_rig_fit_sets_each_stroke_from_it_and_skips_the_slope_probes() {
        let fit = TEST_FIT;
        let mut sut = calibrator(0.3).starting_from(&fit);
        let reference_peak = sut.reference[0].peak_dbfs;
        let speed = sut.script().speeds_rad_s[0];
        assert!((speed - fit.speed_for(reference_peak).clamp(0.5, 8.0)).abs() < 1e-9);
        let aimed = sut.aimed_attacks_s()[0];
        let lead_s = fit.travel_rad / speed + fit.lag_s;
        assert!((sut.script().starts_s[0] - (aimed - lead_s)).abs() < 1e-9);
        // Two matching probes finish it, and leave the script as the fit set it.
        let first = *sut.script();
        for _ in 0..2 {
            sut.observe(&tap_clip(aimed, 0.5), &summary(0.0, true), Some(0.6))
                .unwrap();
        }
        assert!(sut.is_done());
        assert_eq!(*sut.script(), first);
    }

    #[test]
    fn a_following_calibration_moves_a_matched_stroke_by_its_share_of_the_lag_error() {
        let mut sut = calibrator(0.3).starting_from(&TEST_FIT).following(0.5);
        let aimed = sut.aimed_attacks_s()[0];
        let heard_lag_s = |sut: &Calibrator, late_s: f64| {
            let script = sut.script();
            aimed + late_s - script.starts_s[0] - TEST_FIT.travel_rad / script.speeds_rad_s[0]
        };
        let check_lead = |sut: &Calibrator| {
            let script = sut.script();
            let lead_s = TEST_FIT.travel_rad / script.speeds_rad_s[0] + sut.lag_s[0];
            assert!(
                (script.starts_s[0] - (aimed - lead_s)).abs() < 1e-9,
                "{script:?}"
            );
        };
        // The first match, 4 ms late, sets the lag it shows, and the stroke is led by it.
        let first_lag_s = heard_lag_s(&sut, 0.004);
        sut.observe(&tap_clip(aimed + 0.004, 0.5), &summary(0.0, true), None)
            .unwrap();
        assert!(
            (sut.lag_s[0] - first_lag_s).abs() < 0.001,
            "{:?}",
            sut.lag_s
        );
        check_lead(&sut);
        // The next two, 4 ms late again: the lag moves by half of each error.
        for _ in 0..2 {
            let before_s = sut.lag_s[0];
            let heard_s = heard_lag_s(&sut, 0.004);
            sut.observe(&tap_clip(aimed + 0.004, 0.5), &summary(0.0, true), None)
                .unwrap();
            let expected_s = before_s + 0.5 * (heard_s - before_s);
            assert!((sut.lag_s[0] - expected_s).abs() < 0.001, "{:?}", sut.lag_s);
            check_lead(&sut);
        }
        // The same episode leaves a calibration that is not following alone.
        let mut probing = calibrator(0.3).starting_from(&TEST_FIT);
        let planned = *probing.script();
        probing
            .observe(&tap_clip(aimed + 0.004, 0.5), &summary(0.0, true), None)
            .unwrap();
        assert_eq!(*probing.script(), planned);
    }

    #[test]
    fn a_calibration_resumes_what_another_learned_of_the_same_stroke_count_only() {
        let mut fine_tune = calibrator(0.3).starting_from(&TEST_FIT);
        // A probe heard 10 ms late moves its lag, its aim and its stroke.
        let late_s = fine_tune.aimed_attacks_s()[0] + 0.01;
        fine_tune
            .observe(&tap_clip(late_s, 0.5), &summary(0.0, false), None)
            .unwrap();
        let learned = fine_tune.state();
        let mut sut = calibrator(0.3).starting_from(&TEST_FIT).following(0.5);
        assert_ne!(sut.state(), learned);
        sut.resume(learned);
        assert_eq!(sut.state(), learned);
        // Its lag counts as heard once: a match heard 4 ms after where that lag aims it moves
        // the lag by half of that, the mean of the two.
        let aimed_s = sut.aimed_attacks_s()[0];
        sut.observe(&tap_clip(aimed_s + 0.004, 0.5), &summary(0.0, true), None)
            .unwrap();
        let moved_s = sut.lag_s[0] - learned.lag_s[0];
        assert!((moved_s - 0.002).abs() < 0.001, "{moved_s}");
        // A calibration of a double tap does not take a single's.
        let double = generated_reference(&generated_beats([0.2, 0.6], -6.0));
        let mut other = calibrator_for(&double).unwrap();
        let own = other.state();
        other.resume(learned);
        assert_eq!(other.state(), own);
    }

    #[test]
    fn a_slow_stroke_too_long_for_its_beat_ramps_from_nearer_the_pad_after_the_last_attack() {
        // Quiet beats: a fit's slow ramp from rest (0.5 rad at 2 rad/s, 0.26 s of lead) starts
        // too late for the first, 0.15 s in, and the second comes 0.2 s after it.
        let beats = generated_beats([0.15, 0.35, 0.8], -12.0);
        let reference = generated_reference(&beats);
        let unfitted = calibrator_for(&reference).unwrap();
        // A fit by which the first beat's level takes 2 rad/s.
        let fit = RigFit {
            level_at_1_rad_s_dbfs: unfitted.reference[0].peak_dbfs
                - TEST_FIT.level_slope_db_per_decade * 2f64.log10(),
            ..TEST_FIT
        };
        let mut sut = unfitted.starting_from(&fit);
        let speeds = sut.script().speeds_rad_s;
        assert!(
            speeds[..3].iter().all(|&v| (1.5..2.5).contains(&v)),
            "{speeds:?}"
        );
        let aimed = sut.aimed_attacks_s();
        let rest = sut.script().rest_rad;
        let pad = rest + fit.travel_rad;
        let check = |sut: &Calibrator, lags_s: [f64; 3]| {
            let script = sut.script();
            let aimed = sut.aimed_attacks_s();
            // Each stroke's ramp from where it starts to the pad, plus the lag, leads it to
            // its attack.
            for k in 0..3 {
                let ramp_s = (pad - script.ramp_from_rad[k]) / script.speeds_rad_s[k];
                let heard_s = script.starts_s[k] + ramp_s + lags_s[k];
                assert!((heard_s - aimed[k]).abs() < 1e-9, "stroke {k}: {script:?}");
            }
            script.ramp_from_rad
        };
        let from = check(&sut, [fit.lag_s; 3]);
        assert!(sut.script().starts_s[0].abs() < 1e-9);
        assert!(from[0] > rest && from[1] > rest, "{from:?}");
        assert!((sut.script().starts_s[1] - aimed[0]).abs() < 1e-9);
        // The third has time to ramp from rest.
        assert_eq!(from[2], rest);
        // A probe measures each stroke's lag over the ramp it played: one heard 10 ms later
        // than aimed is led 10 ms earlier.
        let late = synthesize_beats(
            &beats.map(|b| GeneratedBeat {
                onset_s: b.onset_s + 0.01,
                ..b
            }),
            3,
        );
        let summary = EpisodeSummary {
            reference_beat_count: 3,
            beat_count: 3,
            ..summary(0.0, false)
        };
        sut.observe(&to_float(&late), &summary, None).unwrap();
        let lags = sut.lag_s;
        assert!(
            lags[..3]
                .iter()
                .all(|&lag| (lag - fit.lag_s - 0.01).abs() < 0.003),
            "{lags:?}"
        );
        check(&sut, [lags[0], lags[1], lags[2]]);
    }

    #[test]
    fn a_calibration_plays_a_script_fitted_before_with_its_stroke_count_only() {
        let fitted = *calibrator(0.25).starting_from(&TEST_FIT).script();
        let mut sut = calibrator(0.3).starting_from(&TEST_FIT);
        let planned = *sut.script();
        sut.play_next(ScriptedTap {
            strokes: 2,
            ..fitted
        });
        assert_eq!(*sut.script(), planned);
        sut.play_next(fitted);
        assert_eq!(*sut.script(), fitted);
    }

    #[test]
    fn probes_move_a_fits_level_and_keep_its_slope() {
        let fit = TEST_FIT;
        let mut sut = calibrator(0.3).starting_from(&fit);
        let speed = sut.script().speeds_rad_s[0];
        let aimed = 0.3 + sut.frame_offsets_s[0];
        // The stroke sounds 6 dB louder than the fit said: the next one is slower by 6 dB of
        // the fit's slope.
        sut.observe(
            &tap_clip(aimed, louder(6.0)),
            &summary(6.0, false),
            Some(0.6),
        )
        .unwrap();
        let expected = speed * 10f64.powf(-6.0 / 24.0);
        let got = sut.script().speeds_rad_s[0];
        assert!(
            (got - expected).abs() < 0.05 * expected,
            "{got} vs {expected}"
        );
        // A second probe at that slower speed, as loud as the reference: the slope stays the
        // fit's, where two speeds this close would fit one from noise.
        sut.observe(&tap_clip(aimed, 0.5), &summary(0.0, false), Some(0.6))
            .unwrap();
        let (slope, _) = sut.levels[0].fit().unwrap();
        assert_eq!(slope, 24.0);
    }

    #[test]
    fn a_full_speed_probe_far_below_the_reference_says_its_level_is_out_of_reach() {
        // The first probe strikes at the velocity limit, `db` from the reference.
        let shortfall = |db: f64| {
            calibrator(0.3)
                .observe(
                    &tap_clip(0.301, louder(db)),
                    &summary(db as f32, false),
                    Some(0.6),
                )
                .unwrap()
                .short_at_full_speed_db
        };
        let short = shortfall(-9.0).unwrap();
        assert!((short + 9.0).abs() < 1.0, "{short}");
        // Within the bound it is not.
        assert_eq!(shortfall(-1.0), None);
    }

    #[test]
    fn a_rig_fit_that_cannot_reach_the_reference_says_so_before_any_probe() {
        let sut = calibrator(0.3);
        let peak = sut.reference[0].peak_dbfs;
        let max = ControlSettings::default().velocity_limit_rad_s;
        // The fit's full-speed tap: 6 dB under the reference, then 1 dB under.
        let fit = |under_db: f64| RigFit {
            level_at_1_rad_s_dbfs: peak - under_db - 24.0 * max.log10(),
            ..TEST_FIT
        };
        let short = sut.short_by_fit_db(&fit(6.0)).unwrap();
        assert!((short + 6.0).abs() < 1e-9, "{short}");
        assert_eq!(sut.short_by_fit_db(&fit(1.0)), None);
    }

    #[test]
    fn an_unheard_stroke_is_sped_up_and_aimed_again() {
        let mut sut = calibrator(0.3);
        sut.observe(&tap_clip(0.301, 0.5), &summary(0.0, false), Some(0.6))
            .unwrap();
        let before = sut.script().speeds_rad_s[0];
        let silence = vec![0.0f32; 44_100];
        let quiet = EpisodeSummary {
            beat_count: 0,
            ..summary(-60.0, false)
        };
        sut.observe(&silence, &quiet, None).unwrap();
        let script = sut.script();
        assert!((script.speeds_rad_s[0] - (before * 1.4).min(8.0)).abs() < 1e-9);
        // And aimed again: the faster stroke starts later, by the lead at its new speed.
        let lead_s = sut.travel_rad / script.speeds_rad_s[0] + sut.lag_s[0];
        let aimed = sut.aimed_attacks_s()[0];
        assert!(
            (script.starts_s[0] - (aimed - lead_s).max(0.0)).abs() < 1e-9,
            "{script:?}"
        );
    }

    #[test]
    fn a_reference_without_a_beat_cannot_be_fitted() {
        let silence = vec![0.0f32; 44_100];
        let reference = ReferenceTap::from_samples(&silence, 50, 1.0).unwrap();
        assert_eq!(
            calibrator_for(&reference).unwrap_err(),
            CalibrationError::NoBeat
        );
    }

    fn stroke(attack_s: f64) -> StrokeSound {
        StrokeSound {
            beat_s: attack_s,
            attack_s,
            peak_dbfs: -6.0,
        }
    }

    #[test]
    fn equal_counts_pair_in_order() {
        let got = pair(&[stroke(0.2), stroke(0.5)], &[stroke(0.3), stroke(0.9)]);
        assert_eq!(got, vec![Some(0), Some(1)]);
    }

    #[test]
    fn a_missing_stroke_pairs_the_nearest_and_leaves_the_other_unheard() {
        let got = pair(&[stroke(0.2), stroke(0.55)], &[stroke(0.56)]);
        assert_eq!(got, vec![None, Some(0)]);
        let extra = pair(&[stroke(0.3)], &[stroke(0.1), stroke(0.31)]);
        assert_eq!(extra, vec![Some(1)]);
    }
}
