//! The built-in settings trees ([`Preset`]) and how a settings file is layered over one.
//!
//! A file's keys win; every key it leaves out, at any depth, takes the value of its base preset.
//! The base is named by a top-level `base = "default" | "from-scratch" | "paper" | "plan-offset"` key in the file
//! (each preset file names itself, so a copy of one keeps its base), or by the caller (the
//! command line's `--preset` beside `--config`), or is the default preset when neither names one.
//! A file and a caller that name different presets are refused ([`ConfigError::BaseConflict`]).
//!
//! Errors point into the file's own text: the preset's values are filled into the parsed file
//! before it is read into [`Settings`], so an unknown key or a wrong type is reported at its line.

use std::fmt;

use serde::Deserialize;
use toml::de::{DeTable, DeValue, Deserializer};

use super::{ConfigError, Settings};

/// The top-level key of a settings file that names its base preset.
pub const BASE_KEY: &str = "base";

/// A built-in settings tree, and the base a settings file is layered over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Preset {
    /// soundtap's defaults (`shared/config/default.toml`, [`Settings::default`]).
    Default,
    /// PPO from random weights (`shared/config/from-scratch.toml`, [`Settings::from_scratch`]).
    FromScratch,
    /// The paper's setup (`shared/config/paper.toml`, [`Settings::paper`]).
    Paper,
    /// A policy of offsets from the plan a rig fit gives each reference
    /// (`shared/config/plan-offset.toml`, [`Settings::plan_offset`]).
    PlanOffset,
}

impl Preset {
    /// Every preset, in the order the documentation lists them.
    pub const ALL: [Self; 4] = [
        Self::Default,
        Self::FromScratch,
        Self::Paper,
        Self::PlanOffset,
    ];

    /// The name a file's `base` key and the command line's `--preset` give it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Default => "default",
            Self::FromScratch => "from-scratch",
            Self::Paper => "paper",
            Self::PlanOffset => "plan-offset",
        }
    }

    /// The preset called `name`, if there is one.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }

    /// The preset's settings.
    pub fn settings(self) -> Settings {
        match self {
            Self::Default => Settings::default(),
            Self::FromScratch => Settings::from_scratch(),
            Self::Paper => Settings::paper(),
            Self::PlanOffset => Settings::plan_offset(),
        }
    }
}

impl fmt::Display for Preset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Reads the TOML `text` over its base preset: the one its `base` key names, else `preset`, else
/// the default preset. Not validated.
pub(super) fn layered(text: &str, preset: Option<Preset>) -> Result<Settings, ConfigError> {
    let parse_error = |e: toml::de::Error| ConfigError::Parse(e.to_string());
    let file = DeTable::parse(text).map_err(parse_error)?;
    let span = file.span();
    let mut table = file.into_inner();
    let base = match (take_base(&mut table)?, preset) {
        (Some(file), Some(preset)) if file != preset => {
            return Err(ConfigError::BaseConflict { file, preset });
        }
        (Some(named), _) | (None, Some(named)) => named,
        (None, None) => Preset::Default,
    };
    let base_text = base.settings().to_toml_string()?;
    let base_table = DeTable::parse(&base_text).map_err(parse_error)?;
    let merged = fill_missing(table, base_table.into_inner());
    Settings::deserialize(Deserializer::from(toml::Spanned::new(span, merged))).map_err(|mut e| {
        e.set_input(Some(text));
        parse_error(e)
    })
}

/// Removes the `base` key from a file's top-level table and returns the preset it names.
fn take_base(table: &mut DeTable<'_>) -> Result<Option<Preset>, ConfigError> {
    let Some(value) = table.remove(BASE_KEY) else {
        return Ok(None);
    };
    let value = value.into_inner();
    match value.as_str() {
        Some(name) => Preset::from_name(name)
            .map(Some)
            .ok_or_else(|| invalid_base(name.to_owned())),
        None => Err(invalid_base(format!("a {}", value.type_str()))),
    }
}

fn invalid_base(value: String) -> ConfigError {
    let names: Vec<String> = Preset::ALL
        .iter()
        .map(|p| format!("\"{}\"", p.name()))
        .collect();
    ConfigError::Invalid {
        key: BASE_KEY.to_owned(),
        value,
        expected: format!("the name of a preset: {}", names.join(", ")),
    }
}

/// `file` with every key it lacks, at any depth, taken from `base`.
fn fill_missing<'i>(mut file: DeTable<'i>, base: DeTable<'i>) -> DeTable<'i> {
    for (key, base_value) in base {
        match file.get_mut(key.get_ref().as_ref()) {
            None => {
                file.insert(key, base_value);
            }
            Some(value) => {
                if let (DeValue::Table(inner), DeValue::Table(base_inner)) =
                    (value.get_mut(), base_value.into_inner())
                {
                    *inner = fill_missing(std::mem::take(inner), base_inner);
                }
            }
        }
    }
    file
}
