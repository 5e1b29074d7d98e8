//! The `[generator]` section: the spans human-like reference taps are drawn from.
//!
//! `rt-controller synthesize-reference --beats N` draws one reference from these spans: when its
//! first beat sounds, the gaps between beats and each beat's level. Every span is a closed
//! `[min, max]` range, drawn uniformly. The simulator's controller adds the rule no span can
//! hold: a gap never shorter than the hand's own stroke (`rt-controller`'s `sim::generated`).

use serde::{Deserialize, Serialize};

use super::{ConfigError, check_range};

/// Most beats a generated reference holds.
pub const GENERATED_BEATS_MAX: usize = 4;

/// `[generator]`: the spans of a generated reference's beat times, gaps and levels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GeneratorSettings {
    /// When the first beat's attack sounds (s): `[min, max]`.
    pub first_onset_s: [f64; 2],
    /// Time from one beat's attack to the next (s): `[min, max]`; the hand's stroke time raises
    /// the lower end where it is longer.
    pub gap_s: [f64; 2],
    /// Level of the first beat against a firm human tap, the bundled single tap (dB):
    /// `[min, max]`.
    pub first_level_db: [f64; 2],
    /// Level of each later beat against the one before (dB): `[min, max]`; the sum stays inside
    /// `first_level_db`.
    pub later_level_db: [f64; 2],
    /// Time the last beat leaves to ring out before the episode ends (s).
    pub ring_out_s: f64,
}

impl Default for GeneratorSettings {
    fn default() -> Self {
        Self {
            first_onset_s: [0.15, 0.4],
            gap_s: [0.15, 0.5],
            first_level_db: [-12.0, 0.0],
            later_level_db: [-6.0, 1.0],
            ring_out_s: 0.15,
        }
    }
}

impl GeneratorSettings {
    /// Checks every span's bounds and order.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_span("generator.first_onset_s", self.first_onset_s, 0.0, 10.0)?;
        check_span("generator.gap_s", self.gap_s, 0.01, 10.0)?;
        check_span("generator.first_level_db", self.first_level_db, -40.0, 6.0)?;
        check_span("generator.later_level_db", self.later_level_db, -20.0, 6.0)?;
        check_range("generator.ring_out_s", self.ring_out_s, 0.0, 10.0)
    }
}

/// Checks that both ends of `span` lie in `[min, max]` and that its lower end is not above its
/// upper one.
fn check_span(key: &str, span: [f64; 2], min: f64, max: f64) -> Result<(), ConfigError> {
    check_range(&format!("{key}[0]"), span[0], min, max)?;
    check_range(&format!("{key}[1]"), span[1], span[0], max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_spans_validate() {
        assert_eq!(GeneratorSettings::default().validate(), Ok(()));
    }

    #[test]
    fn a_span_whose_ends_are_swapped_is_refused_by_key() {
        let sut = GeneratorSettings {
            gap_s: [0.5, 0.2],
            ..GeneratorSettings::default()
        };
        let err = sut.validate().unwrap_err().to_string();
        assert!(err.contains("generator.gap_s[1]"), "{err}");
    }

    #[test]
    fn a_span_outside_its_range_is_refused() {
        let sut = GeneratorSettings {
            first_level_db: [-50.0, 0.0],
            ..GeneratorSettings::default()
        };
        assert!(sut.validate().is_err());
    }
}
