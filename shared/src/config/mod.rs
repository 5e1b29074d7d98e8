//! The settings tree shared by the controller and the learner.
//!
//! One [`Settings`] value is read from TOML (unknown keys rejected), then validated once by
//! [`Settings::validate`]; every error names the key, the bad value and the allowed range.

pub mod sim;

use thiserror::Error;

/// An invalid or unreadable settings file.
#[derive(Debug, Error, PartialEq)]
pub enum ConfigError {
    /// The TOML text did not parse or did not match the settings tree (unknown key, wrong type).
    #[error("settings do not parse: {0}")]
    Parse(String),
    /// A value lies outside its allowed range.
    #[error("`{key}` = {value} is out of range: allowed {allowed}")]
    OutOfRange {
        /// Dotted path of the key, e.g. `control.control_hz`.
        key: String,
        /// The value that was given, as written.
        value: String,
        /// The allowed range or set, in words.
        allowed: String,
    },
}

/// Checks that `value` lies in the closed range `[min, max]`, naming `key` in the error.
pub fn check_range<T>(key: &str, value: T, min: T, max: T) -> Result<(), ConfigError>
where
    T: PartialOrd + std::fmt::Display + Copy,
{
    // A NaN compares false both ways and is rejected here too.
    if value >= min && value <= max {
        Ok(())
    } else {
        Err(ConfigError::OutOfRange {
            key: key.to_owned(),
            value: value.to_string(),
            allowed: format!("[{min}, {max}]"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_range_names_key_value_and_range() {
        let err = check_range("control.control_hz", 0.5, 1.0, 1000.0).unwrap_err();
        assert_eq!(
            err.to_string(),
            "`control.control_hz` = 0.5 is out of range: allowed [1, 1000]"
        );
    }

    #[test]
    fn check_range_rejects_nan() {
        assert!(check_range("x", f64::NAN, 0.0, 1.0).is_err());
    }
}
