//! Checkpoints of a [`Trainer`]: [`save`], [`load`] and [`latest`], with [`CheckpointError`].
//!
//! A checkpoint is a directory `update-NNNNNN/` holding
//!
//! | file | content | format |
//! | --- | --- | --- |
//! | `model.bpk` | actor, critic and log-std, each tensor with its module path and `ParamId` | burn `ModuleRecord` (burnpack) |
//! | `optimizer.bin` | Adam's per-parameter step counts and moments, in the model's parameter order | postcard |
//! | `state.bin` | format version, observation length, counters, normaliser (f64), shuffling RNG (seed, stream, word position), the step size the next update starts with | postcard |
//! | `settings.toml` | the resolved PPO settings of the run | TOML (`[ppo]` keys) |
//! | `manifest.json` | format version, update, policy version, and the length and CRC-32 of every file above | JSON |
//!
//! Every value is stored with its exact bits (burnpack for tensors, postcard for `f32`/`f64`), so
//! a resumed run continues bit-exactly. The model record also keeps each parameter's `ParamId`
//! (burn's `OptimizerRecord` is keyed by those ids, which is what would let burn's own optimiser
//! state reattach); the learner's [`crate::adam::FusedAdam`] keeps its state in the parameters'
//! visiting order instead, which [`load`] checks against the model. The directory is written under a
//! temporary name and renamed into place once complete, and the manifest's checksums catch a file
//! changed or truncated afterwards.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use shared::config::ppo::PpoSettings;
use thiserror::Error;

use crate::adam::FusedAdam;
use crate::model::{ActorCritic, ActorCriticConfig};
use crate::normalizer::ObsNormalizer;
use crate::trainer::{Counters, Trainer, TrainerParts};

/// Version of the checkpoint layout; bumped on any incompatible change.
pub const FORMAT_VERSION: u32 = 2;

const MODEL_FILE: &str = "model.bpk";
const OPTIMIZER_FILE: &str = "optimizer.bin";
const STATE_FILE: &str = "state.bin";
const SETTINGS_FILE: &str = "settings.toml";
const MANIFEST_FILE: &str = "manifest.json";

/// A checkpoint that could not be written or read back.
#[derive(Debug, Error)]
pub enum CheckpointError {
    /// Reading or writing a file failed.
    #[error("checkpoint file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The directory has no manifest, so it is not a checkpoint (or was never finished).
    #[error("{0} is not a checkpoint (no {MANIFEST_FILE})")]
    NotACheckpoint(PathBuf),
    /// A file does not match its manifest entry or does not decode.
    #[error("checkpoint {dir} is corrupt: {file}: {reason}")]
    Corrupt {
        /// The checkpoint directory.
        dir: PathBuf,
        /// The file at fault.
        file: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The checkpoint is valid but does not fit the run it should resume.
    #[error(
        "checkpoint {dir} does not match: {key} is {checkpoint} in the checkpoint but {current} now"
    )]
    Mismatch {
        /// The checkpoint directory.
        dir: PathBuf,
        /// What differs (a settings key such as `ppo.hidden`, or `format_version`, `obs_dim`).
        key: String,
        /// Its value in the checkpoint.
        checkpoint: String,
        /// Its value in the current run.
        current: String,
    },
    /// Encoding a part failed (should not happen for valid state).
    #[error("cannot encode {file}: {reason}")]
    Encode {
        /// The file being encoded.
        file: String,
        /// Why.
        reason: String,
    },
}

/// One file's entry in the manifest.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
struct FileEntry {
    name: String,
    len: u64,
    crc32: u32,
}

/// `manifest.json`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
struct Manifest {
    format_version: u32,
    update: u64,
    policy_version: u64,
    files: Vec<FileEntry>,
}

/// The shuffling RNG's exact position.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
struct RngState {
    seed: [u8; 32],
    stream: u64,
    word_pos_hi: u64,
    word_pos_lo: u64,
}

impl RngState {
    /// The generator at the saved position.
    fn restore(&self) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::from_seed(self.seed);
        rng.set_stream(self.stream);
        rng.set_word_pos((u128::from(self.word_pos_hi) << 64) | u128::from(self.word_pos_lo));
        rng
    }
}

/// `state.bin`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct SavedState {
    format_version: u32,
    obs_dim: u32,
    counters: Counters,
    normalizer: ObsNormalizer,
    rng: RngState,
    learning_rate: f64,
}

/// Name of the checkpoint directory for `update`.
pub fn dir_name(update: u64) -> String {
    format!("update-{update:06}")
}

/// Writes `trainer` to `parent/update-NNNNNN/` and returns that directory.
pub fn save(trainer: &Trainer, parent: &Path) -> Result<PathBuf, CheckpointError> {
    let counters = trainer.counters();
    let dir = parent.join(dir_name(counters.updates));
    let tmp = parent.join(format!(".{}.tmp", dir_name(counters.updates)));
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| CheckpointError::Io { path, source }
    };
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
    }
    std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;

    let encode = |file: &str| {
        let file = file.to_owned();
        move |e: &dyn std::fmt::Display| CheckpointError::Encode {
            file,
            reason: e.to_string(),
        }
    };
    let model = trainer
        .model()
        .clone()
        .into_record()
        .into_bytes()
        .map_err(|e| encode(MODEL_FILE)(&e))?;
    let optimizer =
        postcard::to_stdvec(trainer.optimizer()).map_err(|e| encode(OPTIMIZER_FILE)(&e))?;
    let rng = trainer.rng();
    let word_pos = rng.get_word_pos();
    let state = SavedState {
        format_version: FORMAT_VERSION,
        obs_dim: trainer.obs_dim() as u32,
        counters,
        normalizer: trainer.normalizer().clone(),
        rng: RngState {
            seed: rng.get_seed(),
            stream: rng.get_stream(),
            word_pos_hi: (word_pos >> 64) as u64,
            word_pos_lo: word_pos as u64,
        },
        learning_rate: trainer.learning_rate(),
    };
    let state = postcard::to_stdvec(&state).map_err(|e| encode(STATE_FILE)(&e))?;
    let settings = settings_toml(trainer.settings()).map_err(|e| encode(SETTINGS_FILE)(&e))?;

    let parts: [(&str, &[u8]); 4] = [
        (MODEL_FILE, &model),
        (OPTIMIZER_FILE, &optimizer),
        (STATE_FILE, &state),
        (SETTINGS_FILE, settings.as_bytes()),
    ];
    let mut files = Vec::new();
    for (name, bytes) in parts {
        let path = tmp.join(name);
        std::fs::write(&path, bytes).map_err(io(&path))?;
        files.push(FileEntry {
            name: name.to_owned(),
            len: bytes.len() as u64,
            crc32: crc32fast::hash(bytes),
        });
    }
    let manifest = Manifest {
        format_version: FORMAT_VERSION,
        update: counters.updates,
        policy_version: counters.policy_version,
        files,
    };
    let manifest =
        serde_json::to_string_pretty(&manifest).map_err(|e| encode(MANIFEST_FILE)(&e))?;
    let path = tmp.join(MANIFEST_FILE);
    std::fs::write(&path, manifest).map_err(io(&path))?;
    if dir.exists() {
        std::fs::remove_dir_all(&dir).map_err(io(&dir))?;
    }
    std::fs::rename(&tmp, &dir).map_err(io(&dir))?;
    Ok(dir)
}

/// The settings as a TOML document with one `[ppo]` table (`settings.toml`).
pub fn settings_toml(settings: &PpoSettings) -> Result<String, toml::ser::Error> {
    #[derive(Serialize)]
    struct Wrapper<'a> {
        ppo: &'a PpoSettings,
    }
    toml::to_string(&Wrapper { ppo: settings })
}

/// The newest checkpoint under `parent` (the highest `update-NNNNNN` with a manifest), if any.
pub fn latest(parent: &Path) -> Option<PathBuf> {
    let entries = std::fs::read_dir(parent).ok()?;
    entries
        .filter_map(Result::ok)
        .filter_map(|e| {
            let name = e.file_name().into_string().ok()?;
            let update: u64 = name.strip_prefix("update-")?.parse().ok()?;
            e.path()
                .join(MANIFEST_FILE)
                .is_file()
                .then(|| (update, e.path()))
        })
        .max_by_key(|(update, _)| *update)
        .map(|(_, path)| path)
}

/// Reads a checkpoint directory back into a trainer.
///
/// With `expected`, the checkpoint's settings must equal it (the first differing key is reported);
/// without, the checkpoint's own settings are used.
pub fn load(dir: &Path, expected: Option<&PpoSettings>) -> Result<Trainer, CheckpointError> {
    let checkpoint = Checkpoint::open(dir)?;
    let settings = checkpoint.settings(expected)?;
    let state = checkpoint.state()?;
    let obs_dim = state.obs_dim as usize;
    let device = burn::tensor::Device::flex().autodiff();
    let model = checkpoint.model(&settings, obs_dim, &device)?;
    let optimizer = checkpoint.optimizer(&model)?;
    let rng = state.rng.restore();
    Ok(Trainer::from_parts(TrainerParts {
        settings,
        device,
        model,
        optimizer,
        normalizer: state.normalizer,
        rng,
        counters: state.counters,
        learning_rate: state.learning_rate,
    }))
}

/// A checkpoint directory whose manifest was read: its files are read through it, each checked
/// against its manifest entry.
struct Checkpoint<'a> {
    dir: &'a Path,
    manifest: Manifest,
}

impl<'a> Checkpoint<'a> {
    /// Reads the manifest of `dir` and checks its format version.
    fn open(dir: &'a Path) -> Result<Self, CheckpointError> {
        let path = dir.join(MANIFEST_FILE);
        if !path.is_file() {
            return Err(CheckpointError::NotACheckpoint(dir.to_path_buf()));
        }
        let bytes = std::fs::read(&path).map_err(|source| CheckpointError::Io { path, source })?;
        let manifest: Manifest = serde_json::from_slice(&bytes)
            .map_err(|e| corrupt(dir, MANIFEST_FILE, e.to_string()))?;
        let checkpoint = Self { dir, manifest };
        checkpoint.check_format_version(checkpoint.manifest.format_version)?;
        Ok(checkpoint)
    }

    /// The file `name`, once its length and CRC-32 match the manifest's.
    fn read(&self, name: &str) -> Result<Vec<u8>, CheckpointError> {
        let entry = self
            .manifest
            .files
            .iter()
            .find(|f| f.name == name)
            .ok_or_else(|| self.corrupt(name, "missing from the manifest".into()))?;
        let path = self.dir.join(name);
        let bytes = std::fs::read(&path).map_err(|source| CheckpointError::Io { path, source })?;
        if bytes.len() as u64 != entry.len {
            return Err(self.corrupt(
                name,
                format!("{} bytes, the manifest says {}", bytes.len(), entry.len),
            ));
        }
        let crc = crc32fast::hash(&bytes);
        if crc != entry.crc32 {
            return Err(self.corrupt(
                name,
                format!("CRC-32 {crc:08x}, the manifest says {:08x}", entry.crc32),
            ));
        }
        Ok(bytes)
    }

    /// The saved PPO settings, which must equal `expected` when it is given.
    fn settings(&self, expected: Option<&PpoSettings>) -> Result<PpoSettings, CheckpointError> {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Wrapper {
            ppo: PpoSettings,
        }
        let text = String::from_utf8(self.read(SETTINGS_FILE)?)
            .map_err(|e| self.corrupt(SETTINGS_FILE, e.to_string()))?;
        let settings = toml::from_str::<Wrapper>(&text)
            .map_err(|e| self.corrupt(SETTINGS_FILE, e.to_string()))?
            .ppo;
        if let Some(expected) = expected
            && let Some((key, saved, current)) = first_difference(&settings, expected)
        {
            return Err(self.mismatch(&key, saved, current));
        }
        Ok(settings)
    }

    /// The saved counters, normaliser, RNG position and step size, checked for their format
    /// version and a normaliser of the saved observation length.
    fn state(&self) -> Result<SavedState, CheckpointError> {
        let state: SavedState = postcard::from_bytes(&self.read(STATE_FILE)?)
            .map_err(|e| self.corrupt(STATE_FILE, e.to_string()))?;
        self.check_format_version(state.format_version)?;
        let obs_dim = state.obs_dim as usize;
        if state.normalizer.obs_dim() != obs_dim {
            return Err(self.corrupt(
                STATE_FILE,
                format!(
                    "normaliser of length {} for observations of length {obs_dim}",
                    state.normalizer.obs_dim()
                ),
            ));
        }
        Ok(state)
    }

    /// The saved model, loaded into a model of the settings' shape for `obs_dim` inputs.
    fn model(
        &self,
        settings: &PpoSettings,
        obs_dim: usize,
        device: &burn::tensor::Device,
    ) -> Result<ActorCritic, CheckpointError> {
        let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(self.read(MODEL_FILE)?))
            .map_err(|e| self.corrupt(MODEL_FILE, e.to_string()))?;
        ActorCriticConfig::from_settings(settings, obs_dim)
            .init(device)
            .try_load_record(record)
            .map_err(|e| {
                self.mismatch(
                    "model",
                    format!("a record that does not fit ({e})"),
                    format!("{obs_dim} inputs with the settings' layers"),
                )
            })
    }

    /// The saved Adam state, which must fit `model`.
    fn optimizer(&self, model: &ActorCritic) -> Result<FusedAdam, CheckpointError> {
        let optimizer: FusedAdam = postcard::from_bytes(&self.read(OPTIMIZER_FILE)?)
            .map_err(|e| self.corrupt(OPTIMIZER_FILE, e.to_string()))?;
        if !optimizer.fits(model) {
            return Err(self.corrupt(
                OPTIMIZER_FILE,
                "optimiser state of another model shape".into(),
            ));
        }
        Ok(optimizer)
    }

    /// A mismatch unless `found` is this build's [`FORMAT_VERSION`].
    fn check_format_version(&self, found: u32) -> Result<(), CheckpointError> {
        if found == FORMAT_VERSION {
            Ok(())
        } else {
            Err(self.mismatch(
                "format_version",
                found.to_string(),
                FORMAT_VERSION.to_string(),
            ))
        }
    }

    fn corrupt(&self, file: &str, reason: String) -> CheckpointError {
        corrupt(self.dir, file, reason)
    }

    fn mismatch(&self, key: &str, checkpoint: String, current: String) -> CheckpointError {
        CheckpointError::Mismatch {
            dir: self.dir.to_path_buf(),
            key: key.to_owned(),
            checkpoint,
            current,
        }
    }
}

/// `file` of the checkpoint `dir` is corrupt: `reason`.
fn corrupt(dir: &Path, file: &str, reason: String) -> CheckpointError {
    CheckpointError::Corrupt {
        dir: dir.to_path_buf(),
        file: file.to_owned(),
        reason,
    }
}

/// The first key (in sorted order) whose value differs between two settings, as
/// (`ppo.key`, value in `saved`, value in `current`).
fn first_difference(
    saved: &PpoSettings,
    current: &PpoSettings,
) -> Option<(String, String, String)> {
    let table = |s: &PpoSettings| toml::Table::try_from(s).unwrap_or_default();
    let (a, b) = (table(saved), table(current));
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    let show = |v: Option<&toml::Value>| v.map_or_else(|| "unset".to_owned(), ToString::to_string);
    keys.into_iter().find_map(|k| {
        let (x, y) = (a.get(k), b.get(k));
        (x != y).then(|| (format!("ppo.{k}"), show(x), show(y)))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rollout::Rollout;
    use crate::synthetic::TargetTask;
    use burn::module::{ModuleVisitor, Param};
    use burn::tensor::Tensor;

    fn settings() -> PpoSettings {
        PpoSettings {
            n_steps: 100,
            minibatch_size: 25,
            update_epochs: 2,
            hidden: [32, 32],
            ..PpoSettings::default()
        }
    }

    /// Three rollouts of two 50-step episodes each, played by fixed policies.
    fn rollouts() -> Vec<Rollout> {
        let task = TargetTask {
            target: 0.4,
            n_steps: 50,
            obs_dim: 6,
        };
        let mut rng = <ChaCha8Rng as SeedableRng>::seed_from_u64(21);
        (0..3)
            .map(|r| {
                let episodes: Vec<_> = (0..2)
                    .map(|e| task.play(2 * r + e, 1, &mut |o| 0.3 * o[0], -0.2, &mut rng))
                    .collect();
                Rollout::from_episodes(6, episodes).unwrap()
            })
            .collect()
    }

    /// The bit patterns of every parameter of the trainer's model, in visiting order.
    fn parameter_bits(trainer: &Trainer) -> Vec<Vec<u32>> {
        struct Bits(Vec<Vec<u32>>);
        impl ModuleVisitor for Bits {
            fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
                let v = p.val().into_data().try_to_vec::<f32>().unwrap();
                self.0.push(v.iter().map(|x| x.to_bits()).collect());
            }
        }
        let mut bits = Bits(Vec::new());
        trainer.model().visit(&mut bits);
        bits.0
    }

    #[test]
    fn resume_after_two_updates_continues_bit_exactly() {
        let data = rollouts();
        let mut straight = Trainer::new(&settings(), 6);
        data.iter().for_each(|r| {
            straight.update(r);
        });

        let dir = tempfile::tempdir().unwrap();
        let mut first = Trainer::new(&settings(), 6);
        first.update(&data[0]);
        first.update(&data[1]);
        let saved = save(&first, dir.path()).unwrap();
        drop(first);
        let mut resumed = load(&saved, Some(&settings())).unwrap();
        resumed.update(&data[2]);

        let expected = parameter_bits(&straight);
        assert_eq!(
            expected.len(),
            13,
            "weights and biases of 2 × 3 layers, and log_std"
        );
        assert_eq!(parameter_bits(&resumed), expected);
        assert_eq!(resumed.normalizer(), straight.normalizer());
        assert_eq!(resumed.counters(), straight.counters());
        assert_eq!(resumed.rng(), straight.rng());
    }

    #[test]
    fn resume_without_the_optimiser_state_would_differ() {
        // Guards the test above: a trainer that restarts Adam (same weights, fresh moments)
        // diverges, so equal parameters really mean the optimiser state was restored.
        let data = rollouts();
        let mut straight = Trainer::new(&settings(), 6);
        data.iter().for_each(|r| {
            straight.update(r);
        });
        let dir = tempfile::tempdir().unwrap();
        let mut first = Trainer::new(&settings(), 6);
        first.update(&data[0]);
        first.update(&data[1]);
        let saved = save(&first, dir.path()).unwrap();
        let mut restarted = load(&saved, None).unwrap();
        restarted.restart_optimizer();
        restarted.update(&data[2]);
        assert_ne!(parameter_bits(&restarted), parameter_bits(&straight));
    }

    fn saved_checkpoint() -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let mut trainer = Trainer::new(&settings(), 6);
        trainer.update(&rollouts()[0]);
        let path = save(&trainer, dir.path()).unwrap();
        (dir, path)
    }

    #[test]
    fn a_changed_byte_is_reported_as_corruption_of_that_file() {
        let (_dir, path) = saved_checkpoint();
        let model = path.join(MODEL_FILE);
        let mut bytes = std::fs::read(&model).unwrap();
        let mid = bytes.len() / 2;
        bytes[mid] ^= 0x40;
        std::fs::write(&model, bytes).unwrap();
        let err = load(&path, None).err().unwrap();
        assert!(
            matches!(&err, CheckpointError::Corrupt { file, .. } if file == MODEL_FILE),
            "{err}"
        );
        assert!(err.to_string().contains("CRC-32"), "{err}");
    }

    #[test]
    fn a_truncated_file_is_reported_as_corrupt() {
        let (_dir, path) = saved_checkpoint();
        let state = path.join(STATE_FILE);
        let bytes = std::fs::read(&state).unwrap();
        std::fs::write(&state, &bytes[..bytes.len() - 3]).unwrap();
        let err = load(&path, None).err().unwrap();
        assert!(
            matches!(&err, CheckpointError::Corrupt { file, .. } if file == STATE_FILE),
            "{err}"
        );
    }

    #[test]
    fn different_settings_are_reported_with_the_first_differing_key() {
        let (_dir, path) = saved_checkpoint();
        let other = PpoSettings {
            hidden: [64, 64],
            ..settings()
        };
        let err = load(&path, Some(&other)).err().unwrap();
        match &err {
            CheckpointError::Mismatch {
                key,
                checkpoint,
                current,
                ..
            } => {
                assert_eq!(key, "ppo.hidden");
                assert_eq!(
                    (checkpoint.as_str(), current.as_str()),
                    ("[32, 32]", "[64, 64]")
                );
            }
            other => panic!("expected a mismatch, got {other}"),
        }
    }

    #[test]
    fn another_format_version_is_a_mismatch() {
        let (_dir, path) = saved_checkpoint();
        let manifest = path.join(MANIFEST_FILE);
        let text = std::fs::read_to_string(&manifest).unwrap();
        let text = text.replace(
            &format!("\"format_version\": {FORMAT_VERSION}"),
            "\"format_version\": 99",
        );
        std::fs::write(&manifest, text).unwrap();
        let err = load(&path, None).err().unwrap();
        assert!(
            matches!(&err, CheckpointError::Mismatch { key, .. } if key == "format_version"),
            "{err}"
        );
    }

    #[test]
    fn a_directory_without_manifest_is_not_a_checkpoint() {
        let dir = tempfile::tempdir().unwrap();
        let err = load(dir.path(), None).err().unwrap();
        assert!(matches!(err, CheckpointError::NotACheckpoint(_)), "{err}");
    }

    #[test]
    fn latest_picks_the_highest_finished_update() {
        let dir = tempfile::tempdir().unwrap();
        let mut trainer = Trainer::new(&settings(), 6);
        let data = rollouts();
        trainer.update(&data[0]);
        save(&trainer, dir.path()).unwrap();
        trainer.update(&data[1]);
        let second = save(&trainer, dir.path()).unwrap();
        std::fs::create_dir(dir.path().join(dir_name(7))).unwrap();
        assert_eq!(latest(dir.path()), Some(second));
    }
}
