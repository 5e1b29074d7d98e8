//! The run's configuration in the report: [`SettingsSummary::read`] keeps the text of every
//! settings file and looks up the [`KeySetting`]s in them (the first file holding a key wins).
//!
//! The preset is the top-level `preset` key when a file has one; otherwise it is inferred by
//! comparing the `[ppo]` table with `PpoSettings::default()` and `PpoSettings::paper()`.

use std::path::{Path, PathBuf};

use shared::config::ppo::PpoSettings;

use super::{ReportError, io_error};

/// The settings the report's table lists: label and dotted key.
const KEYS: [(&str, &str); 7] = [
    ("reward mode", "reward.mode"),
    ("observation mode", "observation.mode"),
    ("transitions per update", "ppo.n_steps"),
    ("minibatch size", "ppo.minibatch_size"),
    ("epochs per update", "ppo.update_epochs"),
    ("learning rate", "ppo.learning_rate"),
    ("seed", "ppo.seed"),
];

/// One settings file as found.
#[derive(Debug, Clone, PartialEq)]
pub struct SettingsFile {
    /// The file.
    pub path: PathBuf,
    /// Its text, verbatim.
    pub text: String,
    /// Its parsed content.
    table: toml::Table,
}

/// One row of the key-settings table.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KeySetting {
    /// What the setting is, in words.
    pub label: &'static str,
    /// Its dotted key (`ppo.n_steps`), or `preset`.
    pub key: &'static str,
    /// Its value, `None` when no file records it.
    pub value: Option<String>,
}

/// The settings files of a run and the key settings found in them.
#[derive(Debug, Clone, PartialEq)]
pub struct SettingsSummary {
    /// The files, in the order given.
    pub files: Vec<SettingsFile>,
}

impl SettingsSummary {
    /// Reads and parses every file of `paths`.
    pub fn read(paths: &[PathBuf]) -> Result<Self, ReportError> {
        let files = paths
            .iter()
            .map(|path| {
                let text = std::fs::read_to_string(path).map_err(io_error(path))?;
                let table = parse(path, &text)?;
                Ok(SettingsFile {
                    path: path.clone(),
                    text,
                    table,
                })
            })
            .collect::<Result<_, ReportError>>()?;
        Ok(Self { files })
    }

    /// The preset first, then the settings of `KEYS`.
    pub fn key_settings(&self) -> Vec<KeySetting> {
        let preset = KeySetting {
            label: "preset",
            key: "preset",
            value: self.lookup("preset").or_else(|| self.inferred_preset()),
        };
        std::iter::once(preset)
            .chain(KEYS.iter().map(|&(label, key)| KeySetting {
                label,
                key,
                value: self.lookup(key),
            }))
            .collect()
    }

    /// The value at the dotted `key` in the first file holding it, strings unquoted.
    fn lookup(&self, key: &str) -> Option<String> {
        self.files.iter().find_map(|file| {
            let mut parts = key.split('.');
            let first = file.table.get(parts.next()?)?;
            let value = parts.try_fold(first, |value, part| value.get(part))?;
            Some(match value {
                toml::Value::String(s) => s.clone(),
                other => other.to_string(),
            })
        })
    }

    /// Which PPO preset the first `[ppo]` table equals, if any file has one.
    fn inferred_preset(&self) -> Option<String> {
        let ppo = self
            .files
            .iter()
            .find_map(|file| file.table.get("ppo"))?
            .clone();
        let preset = match ppo.try_into::<PpoSettings>() {
            Ok(s) if s == PpoSettings::paper() => "paper",
            Ok(s) if s == PpoSettings::default() => "default",
            _ => return Some("custom (`[ppo]` equals neither preset)".to_owned()),
        };
        Some(format!("{preset} (`[ppo]` equals this preset)"))
    }
}

fn parse(path: &Path, text: &str) -> Result<toml::Table, ReportError> {
    toml::from_str(text).map_err(|e: toml::de::Error| ReportError::Parse {
        path: path.to_path_buf(),
        reason: e.message().to_owned(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::checkpoint::settings_toml;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    fn value_of<'a>(rows: &'a [KeySetting], key: &str) -> Option<&'a str> {
        rows.iter().find(|r| r.key == key).unwrap().value.as_deref()
    }

    #[test]
    fn the_learners_settings_file_gives_the_ppo_keys_and_the_preset() {
        let dir = tempfile::tempdir().unwrap();
        let text = settings_toml(&PpoSettings::paper()).unwrap();
        let sut = SettingsSummary::read(&[write(dir.path(), "settings.toml", &text)]).unwrap();
        let rows = sut.key_settings();
        assert_eq!(
            value_of(&rows, "preset"),
            Some("paper (`[ppo]` equals this preset)")
        );
        assert_eq!(value_of(&rows, "ppo.n_steps"), Some("2000"));
        assert_eq!(value_of(&rows, "ppo.minibatch_size"), Some("40"));
        assert_eq!(value_of(&rows, "ppo.seed"), Some("111"));
        assert_eq!(value_of(&rows, "reward.mode"), None);
        assert_eq!(sut.files[0].text, text);
    }

    #[test]
    fn an_explicit_preset_and_controller_keys_come_from_any_file() {
        let dir = tempfile::tempdir().unwrap();
        let controller = write(
            dir.path(),
            "controller.toml",
            "preset = \"paper\"\n[reward]\nmode = \"paper\"\n[observation]\nmode = \"extended\"\n",
        );
        let ppo = PpoSettings {
            learning_rate: 1e-3,
            ..PpoSettings::default()
        };
        let learner = write(dir.path(), "settings.toml", &settings_toml(&ppo).unwrap());
        let sut = SettingsSummary::read(&[controller, learner.clone()]).unwrap();
        let rows = sut.key_settings();
        assert_eq!(value_of(&rows, "preset"), Some("paper"));
        assert_eq!(value_of(&rows, "reward.mode"), Some("paper"));
        assert_eq!(value_of(&rows, "observation.mode"), Some("extended"));
        assert_eq!(value_of(&rows, "ppo.learning_rate"), Some("0.001"));
        let inferred = SettingsSummary::read(&[learner]).unwrap().key_settings();
        assert_eq!(
            value_of(&inferred, "preset"),
            Some("custom (`[ppo]` equals neither preset)")
        );
    }

    #[test]
    fn no_file_records_nothing() {
        let sut = SettingsSummary::read(&[]).unwrap();
        assert!(sut.key_settings().iter().all(|r| r.value.is_none()));
        assert_eq!(sut.key_settings().len(), 8);
    }

    #[test]
    fn a_settings_file_that_does_not_parse_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = write(dir.path(), "settings.toml", "[ppo\nseed = 1\n");
        let err = SettingsSummary::read(&[path]).unwrap_err();
        assert!(matches!(err, ReportError::Parse { .. }), "{err}");
        assert!(err.to_string().contains("settings.toml"), "{err}");
    }
}
