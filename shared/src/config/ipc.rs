//! The `[ipc]` section: the iceoryx2 transport between the controller and the learner.
//!
//! - [`IpcSettings`]: service prefix, transitions buffer, heartbeat period and peer timeout.
//!   The service names and QoS built from them live in `shared::msg`.

use serde::{Deserialize, Serialize};

use super::{ConfigError, ControlSettings, check_range};

/// Longest allowed service prefix (bytes); iceoryx2 service names may be 255 bytes, and the
/// prefix leaves room for the service's own name.
const SERVICE_PREFIX_MAX_LEN: usize = 128;

/// iceoryx2 reserves service names that begin with this.
const RESERVED_SERVICE_PREFIX: &str = "iox2://";

/// `[ipc]`: service names, buffer sizes and liveness.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IpcSettings {
    /// Prefix of every service name (`<prefix>/transitions`, ...): printable ASCII, 1 to 128
    /// bytes. Parallel runs (and tests) on one machine need distinct prefixes.
    pub service_prefix: String,
    /// Transitions the learner's subscriber buffers (transitions); at least one episode, and
    /// meant to hold at least one PPO rollout so a slow learner loses nothing.
    pub transitions_buffer_len: u32,
    /// Each process publishes its heartbeat this often (ms).
    pub heartbeat_period_ms: u32,
    /// A process whose heartbeat has not arrived for this long counts as gone (ms).
    pub peer_timeout_ms: u32,
}

impl Default for IpcSettings {
    fn default() -> Self {
        Self {
            service_prefix: "soundtap".to_owned(),
            transitions_buffer_len: 4096,
            heartbeat_period_ms: 200,
            peer_timeout_ms: 2000,
        }
    }
}

impl IpcSettings {
    /// Checks every field's range and the prefix's form.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.validate_service_prefix()?;
        check_range(
            "ipc.transitions_buffer_len",
            self.transitions_buffer_len,
            1,
            1 << 20,
        )?;
        check_range(
            "ipc.heartbeat_period_ms",
            self.heartbeat_period_ms,
            10,
            10_000,
        )?;
        check_range("ipc.peer_timeout_ms", self.peer_timeout_ms, 20, 600_000)?;
        if u64::from(self.peer_timeout_ms) < 2 * u64::from(self.heartbeat_period_ms) {
            return Err(ConfigError::Inconsistent(format!(
                "`ipc.peer_timeout_ms` = {} must be at least twice `ipc.heartbeat_period_ms` = {} \
                 so that one late heartbeat does not count as a dead peer",
                self.peer_timeout_ms, self.heartbeat_period_ms
            )));
        }
        Ok(())
    }

    /// Checks the rules that tie this section to `[control]`.
    pub fn validate_against(&self, control: &ControlSettings) -> Result<(), ConfigError> {
        let steps = control.steps_per_episode();
        if self.transitions_buffer_len < steps {
            return Err(ConfigError::Inconsistent(format!(
                "`ipc.transitions_buffer_len` = {} cannot hold one episode of {steps} steps \
                 (`control.episode_duration_s` = {} at `control.control_hz` = {})",
                self.transitions_buffer_len, control.episode_duration_s, control.control_hz
            )));
        }
        Ok(())
    }

    fn validate_service_prefix(&self) -> Result<(), ConfigError> {
        let prefix = &self.service_prefix;
        let printable = prefix.bytes().all(|b| (b' '..=b'~').contains(&b));
        if prefix.is_empty()
            || prefix.len() > SERVICE_PREFIX_MAX_LEN
            || !printable
            || prefix.starts_with(RESERVED_SERVICE_PREFIX)
        {
            return Err(ConfigError::Invalid {
                key: "ipc.service_prefix".to_owned(),
                value: prefix.clone(),
                expected: format!(
                    "1 to {SERVICE_PREFIX_MAX_LEN} bytes of printable ASCII, \
                     not starting with `{RESERVED_SERVICE_PREFIX}`"
                ),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_prefix(prefix: &str) -> IpcSettings {
        IpcSettings {
            service_prefix: prefix.to_owned(),
            ..IpcSettings::default()
        }
    }

    #[test]
    fn prefix_with_slashes_and_digits_is_accepted() {
        assert_eq!(with_prefix("test/4242/run-1").validate(), Ok(()));
    }

    #[test]
    fn empty_prefix_is_invalid() {
        assert_eq!(
            with_prefix("").validate().unwrap_err().to_string(),
            "`ipc.service_prefix` = \"\" is invalid: expected 1 to 128 bytes of printable ASCII, \
             not starting with `iox2://`"
        );
    }

    #[test]
    fn non_ascii_reserved_and_overlong_prefixes_are_invalid() {
        for prefix in ["sünd", "iox2://soundtap", "tab\there", &"x".repeat(129)] {
            assert!(
                matches!(
                    with_prefix(prefix).validate(),
                    Err(ConfigError::Invalid { .. })
                ),
                "{prefix}"
            );
        }
    }

    #[test]
    fn peer_timeout_under_two_heartbeats_is_inconsistent() {
        let sut = IpcSettings {
            heartbeat_period_ms: 500,
            peer_timeout_ms: 900,
            ..IpcSettings::default()
        };
        assert!(matches!(sut.validate(), Err(ConfigError::Inconsistent(_))));
    }

    #[test]
    fn buffer_of_exactly_one_episode_is_enough() {
        let sut = IpcSettings {
            transitions_buffer_len: 50,
            ..IpcSettings::default()
        };
        assert_eq!(sut.validate_against(&ControlSettings::default()), Ok(()));
    }
}
