//! [`RigFit`]: what a finished calibration measured of the rig itself, apart from the
//! reference it was fitted to, so later warm starts on the same rig start from it
//! (`rt-controller train --rig-fit FILE`) instead of measuring the loudness slope again.
//!
//! A calibration writes its fit to the run directory ([`RIG_FIT_FILE`], TOML). A warm start
//! given one sets every stroke from it before its first probe: the speed the loudness model
//! puts at the beat's level and the start the lead model puts at its attack. Its probes then
//! only confirm or correct it. So a rig's scripts for many references are one function of
//! each reference's beats wherever the fit holds, which is what cloning them into one policy
//! needs.
//!
//! Every value is measured on the rig by the probes of [`super::Calibrator`]; none comes from
//! the simulator's settings.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Name of the fit in a run directory.
pub const RIG_FIT_FILE: &str = "rig-fit.toml";

/// A rig's loudness and lead models, from the first stroke of a finished calibration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RigFit {
    /// Rise of a stroke's peak per decade of ramp speed (dB): `20 α` of
    /// `peak = c + 20 α log10(v)`.
    pub level_slope_db_per_decade: f64,
    /// The peak of a stroke at 1 rad/s, as the rig's microphone hears it (dBFS): `c`.
    pub level_at_1_rad_s_dbfs: f64,
    /// Travel from rest to the pad (rad), where the finger stopped against it.
    pub travel_rad: f64,
    /// A stroke's lead less its travel time (s): the motor's lag and the sound's rise.
    pub lag_s: f64,
}

/// A rig fit that could not be read or written.
#[derive(Debug, Error)]
pub enum RigFitError {
    /// The file system refused.
    #[error("cannot {action} the rig fit {}: {source}", path.display())]
    Io {
        /// `read` or `write`.
        action: &'static str,
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not a rig fit.
    #[error("the rig fit {} does not parse: {source}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// What the parser said.
        #[source]
        source: toml::de::Error,
    },
    /// A value is outside what a rig can have.
    #[error(
        "the rig fit {} is not a rig's: {what} (a finished calibration writes it as {RIG_FIT_FILE})",
        path.display()
    )]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Which value, and why.
        what: String,
    },
}

impl RigFit {
    /// The speed (rad/s) whose fitted peak is `peak_dbfs`.
    pub fn speed_for(&self, peak_dbfs: f64) -> f64 {
        10f64.powf((peak_dbfs - self.level_at_1_rad_s_dbfs) / self.level_slope_db_per_decade)
    }

    /// Reads a fit written by [`RigFit::save`], checking its values.
    pub fn load(path: &Path) -> Result<Self, RigFitError> {
        let text = std::fs::read_to_string(path).map_err(|source| RigFitError::Io {
            action: "read",
            path: path.to_owned(),
            source,
        })?;
        let fit: Self = toml::from_str(&text).map_err(|source| RigFitError::Parse {
            path: path.to_owned(),
            source,
        })?;
        fit.check().map_err(|what| RigFitError::Invalid {
            path: path.to_owned(),
            what,
        })?;
        Ok(fit)
    }

    /// Writes the fit as TOML.
    pub fn save(&self, path: &Path) -> Result<(), RigFitError> {
        let text = toml::to_string(self).map_err(|e| RigFitError::Invalid {
            path: path.to_owned(),
            what: e.to_string(),
        })?;
        std::fs::write(path, text).map_err(|source| RigFitError::Io {
            action: "write",
            path: path.to_owned(),
            source,
        })
    }

    /// Why the values cannot be a rig's, if they cannot.
    fn check(&self) -> Result<(), String> {
        let Self {
            level_slope_db_per_decade: slope,
            level_at_1_rad_s_dbfs: level,
            travel_rad,
            lag_s,
        } = *self;
        if !(slope.is_finite() && slope > 0.0) {
            return Err(format!(
                "level_slope_db_per_decade = {slope}: a stroke's peak must rise with its speed"
            ));
        }
        if !level.is_finite() {
            return Err(format!("level_at_1_rad_s_dbfs = {level} is not finite"));
        }
        if !(travel_rad.is_finite() && travel_rad > 0.0) {
            return Err(format!("travel_rad = {travel_rad} is not a positive angle"));
        }
        if !lag_s.is_finite() {
            return Err(format!("lag_s = {lag_s} is not finite"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fit() -> RigFit {
        RigFit {
            level_slope_db_per_decade: 24.0,
            level_at_1_rad_s_dbfs: -40.0,
            travel_rad: 0.5,
            lag_s: 0.012,
        }
    }

    #[test]
    fn a_saved_fit_loads_as_it_was() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(RIG_FIT_FILE);
        fit().save(&path).unwrap();
        assert_eq!(RigFit::load(&path).unwrap(), fit());
    }

    #[test]
    fn the_speed_for_a_level_inverts_the_loudness_model() {
        let sut = fit();
        assert!((sut.speed_for(-40.0) - 1.0).abs() < 1e-12);
        assert!((sut.speed_for(-16.0) - 10.0).abs() < 1e-9);
    }

    #[test]
    fn a_fit_whose_peak_falls_with_speed_is_refused_naming_the_key() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(RIG_FIT_FILE);
        RigFit {
            level_slope_db_per_decade: -3.0,
            ..fit()
        }
        .save(&path)
        .unwrap();
        let message = RigFit::load(&path).unwrap_err().to_string();
        assert!(
            message.contains("level_slope_db_per_decade = -3"),
            "{message}"
        );
    }

    #[test]
    fn a_file_that_is_not_a_fit_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(RIG_FIT_FILE);
        std::fs::write(&path, "lag_s = 0.1\n").unwrap();
        assert!(matches!(
            RigFit::load(&path),
            Err(RigFitError::Parse { .. })
        ));
    }
}
