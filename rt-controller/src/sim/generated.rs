//! The beats of a generated reference: drawn from `[generator]`'s spans, or given by a user and
//! checked against what the hand can play.
//!
//! - [`GeneratedBeat`]: one beat, its attack time and its level against a firm human tap.
//! - [`BeatRules`]: what the simulated hand can play: the first attack no earlier than the
//!   finger can reach the pad, consecutive attacks no closer than its stroke (out to the pad and
//!   back at the velocity limit, plus the motor lag), the last one leaving time to ring out.
//!   [`BeatRules::check`] says which beat breaks which rule; [`BeatRules::draw`] draws beats
//!   that keep them all.
//!
//! The pad's angle is the rig's nominal one, or its farthest drawn one when the settings draw
//! rigs, so that every drawn hand can play what is generated.

use rand_chacha::ChaCha8Rng;
use shared::config::{GENERATED_BEATS_MAX, GeneratorSettings, Settings};
use thiserror::Error;

use super::stream::{Stream, stream_rng, uniform};

/// Lowest and highest level a beat may have against a firm human tap (dB): softer taps vanish
/// into the room, louder ones clip the recorder.
pub const LEVEL_RANGE_DB: [f64; 2] = [-40.0, 6.0];

/// How much closer to each rule's limit a drawn beat stays (s): the attack of a rendered beat,
/// timed to the sample at half its peak, follows its impact by up to about a millisecond (the
/// force pulse's rise, slower on a softer beat), and `train` holds that attack to the rules.
const DRAW_MARGIN_S: f64 = 0.002;

/// One beat of a generated reference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeneratedBeat {
    /// When its attack sounds (s from the clip's start).
    pub onset_s: f64,
    /// Its level against a firm human tap, the bundled single tap (dB).
    pub level_db: f64,
}

impl GeneratedBeat {
    /// A beat at `onset_s` as loud as a firm human tap (0 dB).
    pub fn firm(onset_s: f64) -> Self {
        Self {
            onset_s,
            level_db: 0.0,
        }
    }
}

/// Beats the simulated hand cannot play, or cannot be drawn.
#[derive(Debug, Error, PartialEq)]
pub enum GenerateError {
    /// No beats, or more than a reference holds.
    #[error("{beats} beats: a generated reference holds 1 to {GENERATED_BEATS_MAX}")]
    BeatCount {
        /// The beats asked for.
        beats: usize,
    },
    /// A beat's time or level is not a number.
    #[error("beat {index}'s time or level is not a finite number")]
    NotFinite {
        /// The beat (1-based).
        index: usize,
    },
    /// A beat's level is outside [`LEVEL_RANGE_DB`].
    #[error(
        "beat {index}'s level {level_db} dB is outside [{}, {}] dB against a firm human tap",
        LEVEL_RANGE_DB[0],
        LEVEL_RANGE_DB[1]
    )]
    Level {
        /// The beat (1-based).
        index: usize,
        /// Its level (dB).
        level_db: f64,
    },
    /// The first attack comes before the finger can reach the pad from rest.
    #[error(
        "beat 1 at {onset_s} s comes before the finger can reach the pad from rest ({lead_s:.3} s \
         at the velocity limit, plus the motor lag)"
    )]
    TooEarly {
        /// Its attack (s).
        onset_s: f64,
        /// The earliest attack the hand can play (s).
        lead_s: f64,
    },
    /// Two attacks are closer than the hand's stroke.
    #[error(
        "beat {index} at {onset_s} s follows the one before by {gap_s:.3} s, less than the hand's \
         stroke ({stroke_s:.3} s: out to the pad and back at the velocity limit, plus the motor lag)"
    )]
    GapTooShort {
        /// The later beat (1-based).
        index: usize,
        /// Its attack (s).
        onset_s: f64,
        /// The time since the attack before (s).
        gap_s: f64,
        /// The shortest gap the hand can play (s).
        stroke_s: f64,
    },
    /// An attack leaves too little of the episode to ring out.
    #[error(
        "beat {index} at {onset_s} s is after {last_onset_max_s:.3} s, the latest attack that \
         leaves generator.ring_out_s of the episode to ring out"
    )]
    TooLate {
        /// The beat (1-based).
        index: usize,
        /// Its attack (s).
        onset_s: f64,
        /// The latest attack allowed (s).
        last_onset_max_s: f64,
    },
    /// The spans leave no room for the beats asked for.
    #[error(
        "{beats} beats at least {gap_s:.3} s apart, the first no earlier than {first_s:.3} s, do not \
         fit before {last_onset_max_s:.3} s"
    )]
    NoRoom {
        /// The beats asked for.
        beats: usize,
        /// The shortest gap (s).
        gap_s: f64,
        /// The earliest first attack (s).
        first_s: f64,
        /// The latest attack allowed (s).
        last_onset_max_s: f64,
    },
}

/// What the simulated hand can play under one settings tree.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeatRules {
    /// Earliest first attack: rest to the pad at the velocity limit, plus the motor lag (s).
    pub lead_s: f64,
    /// Shortest gap between attacks: out to the pad and back at the velocity limit, plus the
    /// motor lag (s).
    pub stroke_s: f64,
    /// Latest attack: the episode's end less `generator.ring_out_s` (s).
    pub last_onset_max_s: f64,
}

impl BeatRules {
    /// The rules a reference is held to before `train` or `tap` plays it: on the simulated hand
    /// ([`Self::new`]) all of them; on a real one, whose pad and motor are unknown before its
    /// probes, only the episode's end ([`Self::episode_only`]).
    pub fn for_hand(settings: &Settings, simulated: bool) -> Self {
        if simulated {
            Self::new(settings)
        } else {
            Self::episode_only(settings)
        }
    }

    /// The rule any hand keeps: the last attack leaves `generator.ring_out_s` of the episode.
    pub fn episode_only(settings: &Settings) -> Self {
        Self {
            lead_s: 0.0,
            stroke_s: 0.0,
            last_onset_max_s: settings.control.episode_duration_s - settings.generator.ring_out_s,
        }
    }

    /// Checks a recording's attacks (s, in order) against the rules' times, as
    /// [`Self::check`] does; their levels are not judged here.
    pub fn check_attacks(&self, attacks_s: &[f64]) -> Result<(), GenerateError> {
        let beats: Vec<GeneratedBeat> =
            attacks_s.iter().copied().map(GeneratedBeat::firm).collect();
        self.check(&beats)
    }

    /// The rules of `settings`' simulated hand, its control limits and its episode.
    pub fn new(settings: &Settings) -> Self {
        let finger = &settings.sim.finger;
        let (pad_angle_rad, tau_m_ms) = if settings.sim.draws_rig() {
            (finger.pad_angle_rad.max, finger.tau_m_ms.max)
        } else {
            (finger.pad_angle_rad.nominal, finger.tau_m_ms.nominal)
        };
        let control = &settings.control;
        let travel_s =
            (pad_angle_rad - control.rest_angle_rad).max(0.0) / control.velocity_limit_rad_s;
        let lag_s = tau_m_ms * 1e-3;
        Self {
            lead_s: travel_s + lag_s,
            stroke_s: 2.0 * travel_s + lag_s,
            last_onset_max_s: control.episode_duration_s - settings.generator.ring_out_s,
        }
    }

    /// Checks `beats` (attacks in order) against every rule; the error names the first beat
    /// that breaks one.
    pub fn check(&self, beats: &[GeneratedBeat]) -> Result<(), GenerateError> {
        if beats.is_empty() || beats.len() > GENERATED_BEATS_MAX {
            return Err(GenerateError::BeatCount { beats: beats.len() });
        }
        let mut before_s: Option<f64> = None;
        for (i, beat) in beats.iter().enumerate() {
            let index = i + 1;
            if !(beat.onset_s.is_finite() && beat.level_db.is_finite()) {
                return Err(GenerateError::NotFinite { index });
            }
            if !(LEVEL_RANGE_DB[0]..=LEVEL_RANGE_DB[1]).contains(&beat.level_db) {
                return Err(GenerateError::Level {
                    index,
                    level_db: beat.level_db,
                });
            }
            match before_s {
                None if beat.onset_s < self.lead_s => {
                    return Err(GenerateError::TooEarly {
                        onset_s: beat.onset_s,
                        lead_s: self.lead_s,
                    });
                }
                Some(before_s) if beat.onset_s - before_s < self.stroke_s => {
                    return Err(GenerateError::GapTooShort {
                        index,
                        onset_s: beat.onset_s,
                        gap_s: beat.onset_s - before_s,
                        stroke_s: self.stroke_s,
                    });
                }
                _ => {}
            }
            if beat.onset_s > self.last_onset_max_s {
                return Err(GenerateError::TooLate {
                    index,
                    onset_s: beat.onset_s,
                    last_onset_max_s: self.last_onset_max_s,
                });
            }
            before_s = Some(beat.onset_s);
        }
        Ok(())
    }

    /// Draws `beats` beats from `spans` for `seed`: each time uniform within its span, narrowed
    /// so that the beats still to come fit at the shortest gap; each level uniform within its
    /// span and kept inside `spans.first_level_db`. The beats keep every rule of [`Self::check`].
    pub fn draw(
        &self,
        spans: &GeneratorSettings,
        beats: usize,
        seed: u64,
    ) -> Result<Vec<GeneratedBeat>, GenerateError> {
        if beats == 0 || beats > GENERATED_BEATS_MAX {
            return Err(GenerateError::BeatCount { beats });
        }
        let gap_min_s = spans.gap_s[0].max(self.stroke_s + DRAW_MARGIN_S);
        let first_min_s = spans.first_onset_s[0].max(self.lead_s + DRAW_MARGIN_S);
        let last_max_s = self.last_onset_max_s - DRAW_MARGIN_S;
        let room_s = (beats - 1) as f64 * gap_min_s;
        if first_min_s + room_s > last_max_s {
            return Err(GenerateError::NoRoom {
                beats,
                gap_s: gap_min_s,
                first_s: first_min_s,
                last_onset_max_s: last_max_s,
            });
        }
        let mut rng = stream_rng(seed, Stream::GeneratedBeats, beats as u64);
        let mut drawn = Vec::with_capacity(beats);
        let first_max_s = spans.first_onset_s[1].min(last_max_s - room_s);
        let mut onset_s = draw_within(&mut rng, first_min_s, first_max_s);
        let mut level_db = uniform(&mut rng, spans.first_level_db[0], spans.first_level_db[1]);
        drawn.push(GeneratedBeat { onset_s, level_db });
        for k in 1..beats {
            let still_to_come = (beats - 1 - k) as f64 * gap_min_s;
            let gap_max_s = spans.gap_s[1].min(last_max_s - still_to_come - onset_s);
            onset_s += draw_within(&mut rng, gap_min_s, gap_max_s);
            level_db = (level_db
                + uniform(&mut rng, spans.later_level_db[0], spans.later_level_db[1]))
            .clamp(spans.first_level_db[0], spans.first_level_db[1]);
            drawn.push(GeneratedBeat { onset_s, level_db });
        }
        self.check(&drawn)?;
        Ok(drawn)
    }
}

/// A uniform number in `[lo, hi]`, `lo` when the span is empty.
fn draw_within(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    if hi > lo { uniform(rng, lo, hi) } else { lo }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    fn beat(onset_s: f64, level_db: f64) -> GeneratedBeat {
        GeneratedBeat { onset_s, level_db }
    }

    #[test]
    fn the_stroke_is_the_travel_out_and_back_at_the_velocity_limit_plus_the_lag() {
        let settings = Settings::default();
        let sut = BeatRules::new(&settings);
        let travel_s = (0.675 - 0.087) / 8.0;
        assert!(
            (sut.stroke_s - (2.0 * travel_s + 0.008)).abs() < 1e-12,
            "{sut:?}"
        );
        assert!((sut.lead_s - (travel_s + 0.008)).abs() < 1e-12, "{sut:?}");
        assert!((sut.last_onset_max_s - 0.85).abs() < 1e-12, "{sut:?}");
    }

    #[test]
    fn drawn_rigs_are_held_to_the_farthest_pad_and_the_slowest_motor() {
        let mut settings = Settings::default();
        settings.sim.draw_rig = true;
        let sut = BeatRules::new(&settings);
        assert!(sut.stroke_s > BeatRules::new(&Settings::default()).stroke_s);
        assert!((sut.stroke_s - (2.0 * (0.95 - 0.087) / 8.0 + 0.015)).abs() < 1e-12);
    }

    #[test]
    fn a_gap_shorter_than_the_stroke_is_refused_naming_the_beat_and_the_stroke() {
        let sut = BeatRules::new(&Settings::default());
        let err = sut.check(&[beat(0.25, 0.0), beat(0.35, -1.0)]).unwrap_err();
        assert!(
            matches!(err, GenerateError::GapTooShort { index: 2, .. }),
            "{err:?}"
        );
        let text = err.to_string();
        assert!(
            text.contains("beat 2") && text.contains("0.155 s"),
            "{text}"
        );
    }

    #[test]
    fn each_rule_names_the_beat_that_breaks_it() {
        let sut = BeatRules::new(&Settings::default());
        assert!(matches!(
            sut.check(&[beat(0.05, 0.0)]),
            Err(GenerateError::TooEarly { .. })
        ));
        assert!(matches!(
            sut.check(&[beat(0.3, 0.0), beat(0.9, 0.0)]),
            Err(GenerateError::TooLate { index: 2, .. })
        ));
        assert!(matches!(
            sut.check(&[beat(0.3, -50.0)]),
            Err(GenerateError::Level { index: 1, .. })
        ));
        assert!(matches!(
            sut.check(&[beat(0.3, 0.0), beat(f64::NAN, 0.0)]),
            Err(GenerateError::NotFinite { index: 2 })
        ));
        assert!(matches!(
            sut.check(&[]),
            Err(GenerateError::BeatCount { beats: 0 })
        ));
        assert_eq!(sut.check(&[beat(0.25, 0.0), beat(0.6, -1.0)]), Ok(()));
    }

    #[test]
    fn a_real_hand_is_held_to_the_episode_only() {
        let settings = Settings::default();
        let sut = BeatRules::for_hand(&settings, false);
        assert_eq!(sut.check_attacks(&[0.02, 0.1]), Ok(()));
        assert!(matches!(
            sut.check_attacks(&[0.3, 0.9]),
            Err(GenerateError::TooLate { index: 2, .. })
        ));
        assert!(matches!(
            BeatRules::for_hand(&settings, true).check_attacks(&[0.25, 0.3]),
            Err(GenerateError::GapTooShort { index: 2, .. })
        ));
    }

    #[test]
    fn a_draw_is_the_same_for_a_seed_and_differs_across_seeds() {
        let settings = Settings::default();
        let sut = BeatRules::new(&settings);
        let draw = |seed| sut.draw(&settings.generator, 3, seed).unwrap();
        assert_eq!(draw(4), draw(4));
        assert_ne!(draw(4), draw(5));
    }

    #[test]
    fn beats_that_cannot_fit_are_refused_before_drawing() {
        let mut settings = Settings::default();
        settings.generator.gap_s = [0.4, 0.5];
        let sut = BeatRules::new(&settings);
        let err = sut.draw(&settings.generator, 4, 1).unwrap_err();
        assert!(
            matches!(err, GenerateError::NoRoom { beats: 4, .. }),
            "{err:?}"
        );
    }

    proptest! {
        #[test]
        fn drawn_beats_keep_the_spans_and_every_rule(seed in any::<u64>(), beats in 1usize..=4) {
            let settings = Settings::default();
            let spans = &settings.generator;
            let sut = BeatRules::new(&settings);
            let drawn = sut.draw(spans, beats, seed).unwrap();
            prop_assert_eq!(drawn.len(), beats);
            prop_assert_eq!(sut.check(&drawn), Ok(()));
            prop_assert!(drawn[0].onset_s <= spans.first_onset_s[1]);
            for pair in drawn.windows(2) {
                let gap_s = pair[1].onset_s - pair[0].onset_s;
                prop_assert!(gap_s <= spans.gap_s[1] + 1e-12, "{}", gap_s);
            }
            for b in &drawn {
                prop_assert!((spans.first_level_db[0]..=spans.first_level_db[1]).contains(&b.level_db));
            }
        }
    }
}
