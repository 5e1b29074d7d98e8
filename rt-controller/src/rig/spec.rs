//! The `--hand` and `--audio` arguments: [`HandSpec`] (`sim` | `serial:PORT`) and
//! [`AudioSpec`] (`sim` | `cpal` | `cpal:DEVICE`), parsed with [`DeviceSpecError`] on bad input.
//!
//! Both implement `FromStr` and `Display` (which round-trip), so clap can take them directly:
//! `#[arg(long, default_value = "sim")] hand: HandSpec`.

use std::fmt;
use std::str::FromStr;

use thiserror::Error;

/// Which hand the controller drives.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum HandSpec {
    /// The simulated finger.
    Sim,
    /// The Ability Hand on a serial port.
    Serial {
        /// Device path, e.g. `/dev/ttyUSB0`.
        port_path: String,
    },
}

/// Which microphone the controller listens to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum AudioSpec {
    /// The simulated pad and room.
    Sim,
    /// A cpal input.
    Cpal {
        /// Substring of the device's name or id; `None` = the default input.
        device: Option<String>,
    },
}

/// A `--hand` or `--audio` value that does not parse.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum DeviceSpecError {
    /// Nothing was given.
    #[error("empty {what} spec: expected {expected}")]
    Empty {
        /// `hand` or `audio`.
        what: &'static str,
        /// The accepted forms.
        expected: &'static str,
    },
    /// The part before `:` names no known backend.
    #[error("unknown {what} `{kind}`: expected {expected}")]
    UnknownKind {
        /// `hand` or `audio`.
        what: &'static str,
        /// What was given.
        kind: String,
        /// The accepted forms.
        expected: &'static str,
    },
    /// `serial:` without a port.
    #[error("`serial:` needs a port, e.g. serial:/dev/ttyUSB0")]
    MissingPort,
    /// `cpal:` with nothing after the colon.
    #[error("`cpal:` needs a device name, or use plain `cpal` for the default input")]
    MissingDevice,
    /// `sim` takes no argument.
    #[error("`sim` takes no argument, got `sim:{0}`")]
    SimTakesNoArgument(String),
}

const HAND_FORMS: &str = "`sim` or `serial:PORT`";
const AUDIO_FORMS: &str = "`sim`, `cpal` or `cpal:DEVICE`";

/// Splits `kind[:argument]` after trimming whitespace; `None` if there is no colon.
fn split_spec(text: &str) -> (&str, Option<&str>) {
    match text.trim().split_once(':') {
        Some((kind, argument)) => (kind, Some(argument)),
        None => (text.trim(), None),
    }
}

fn check_sim(argument: Option<&str>) -> Result<(), DeviceSpecError> {
    match argument {
        None => Ok(()),
        Some(a) => Err(DeviceSpecError::SimTakesNoArgument(a.to_owned())),
    }
}

impl HandSpec {
    /// Parses `sim` or `serial:PORT` (case-sensitive kinds).
    pub fn parse(text: &str) -> Result<Self, DeviceSpecError> {
        let (kind, argument) = split_spec(text);
        match kind {
            "" => Err(DeviceSpecError::Empty {
                what: "hand",
                expected: HAND_FORMS,
            }),
            "sim" => check_sim(argument).map(|()| Self::Sim),
            "serial" => match argument.map(str::trim) {
                Some(port) if !port.is_empty() => Ok(Self::Serial {
                    port_path: port.to_owned(),
                }),
                _ => Err(DeviceSpecError::MissingPort),
            },
            other => Err(DeviceSpecError::UnknownKind {
                what: "hand",
                kind: other.to_owned(),
                expected: HAND_FORMS,
            }),
        }
    }
}

impl AudioSpec {
    /// Parses `sim`, `cpal` or `cpal:DEVICE`.
    pub fn parse(text: &str) -> Result<Self, DeviceSpecError> {
        let (kind, argument) = split_spec(text);
        match kind {
            "" => Err(DeviceSpecError::Empty {
                what: "audio",
                expected: AUDIO_FORMS,
            }),
            "sim" => check_sim(argument).map(|()| Self::Sim),
            "cpal" => match argument.map(str::trim) {
                None => Ok(Self::Cpal { device: None }),
                Some("") => Err(DeviceSpecError::MissingDevice),
                Some(name) => Ok(Self::Cpal {
                    device: Some(name.to_owned()),
                }),
            },
            other => Err(DeviceSpecError::UnknownKind {
                what: "audio",
                kind: other.to_owned(),
                expected: AUDIO_FORMS,
            }),
        }
    }
}

impl FromStr for HandSpec {
    type Err = DeviceSpecError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        Self::parse(text)
    }
}

impl FromStr for AudioSpec {
    type Err = DeviceSpecError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        Self::parse(text)
    }
}

impl fmt::Display for HandSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Sim => f.write_str("sim"),
            Self::Serial { port_path } => write!(f, "serial:{port_path}"),
        }
    }
}

impl fmt::Display for AudioSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Sim => f.write_str("sim"),
            Self::Cpal { device: None } => f.write_str("cpal"),
            Self::Cpal { device: Some(name) } => write!(f, "cpal:{name}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_specs_parse_sim_and_serial_ports() {
        assert_eq!(HandSpec::parse("sim"), Ok(HandSpec::Sim));
        assert_eq!(
            HandSpec::parse(" serial:/dev/ttyUSB0 "),
            Ok(HandSpec::Serial {
                port_path: "/dev/ttyUSB0".to_owned()
            })
        );
    }

    #[test]
    fn a_serial_port_path_may_contain_colons() {
        assert_eq!(
            HandSpec::parse("serial:/dev/serial/by-path/pci-0000:00:14.0-usb-0:2:1.0"),
            Ok(HandSpec::Serial {
                port_path: "/dev/serial/by-path/pci-0000:00:14.0-usb-0:2:1.0".to_owned()
            })
        );
    }

    #[test]
    fn bad_hand_specs_are_rejected_with_their_reason() {
        assert_eq!(
            HandSpec::parse(""),
            Err(DeviceSpecError::Empty {
                what: "hand",
                expected: HAND_FORMS
            })
        );
        assert_eq!(
            HandSpec::parse("serial:"),
            Err(DeviceSpecError::MissingPort)
        );
        assert_eq!(HandSpec::parse("serial"), Err(DeviceSpecError::MissingPort));
        assert_eq!(
            HandSpec::parse("sim:fast"),
            Err(DeviceSpecError::SimTakesNoArgument("fast".to_owned()))
        );
        let err = HandSpec::parse("usb:/dev/ttyACM0").unwrap_err();
        assert_eq!(
            err.to_string(),
            "unknown hand `usb`: expected `sim` or `serial:PORT`"
        );
    }

    #[test]
    fn audio_specs_parse_sim_default_and_named_devices() {
        assert_eq!(AudioSpec::parse("sim"), Ok(AudioSpec::Sim));
        assert_eq!(
            AudioSpec::parse("cpal"),
            Ok(AudioSpec::Cpal { device: None })
        );
        assert_eq!(
            AudioSpec::parse("cpal:alsa:hw:CARD=H6"),
            Ok(AudioSpec::Cpal {
                device: Some("alsa:hw:CARD=H6".to_owned())
            })
        );
    }

    #[test]
    fn bad_audio_specs_are_rejected_with_their_reason() {
        assert!(matches!(
            AudioSpec::parse("  "),
            Err(DeviceSpecError::Empty { .. })
        ));
        assert_eq!(
            AudioSpec::parse("cpal:"),
            Err(DeviceSpecError::MissingDevice)
        );
        assert_eq!(
            AudioSpec::parse("sim:x"),
            Err(DeviceSpecError::SimTakesNoArgument("x".to_owned()))
        );
        assert!(matches!(
            AudioSpec::parse("jack"),
            Err(DeviceSpecError::UnknownKind { what: "audio", .. })
        ));
    }

    #[test]
    fn specs_display_as_they_parse() {
        for text in ["sim", "serial:/dev/ttyUSB0"] {
            assert_eq!(HandSpec::parse(text).unwrap().to_string(), text);
        }
        for text in ["sim", "cpal", "cpal:USB Audio"] {
            assert_eq!(AudioSpec::parse(text).unwrap().to_string(), text);
        }
    }
}
