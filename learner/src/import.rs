//! A deployable policy back into a [`Trainer`]: [`import`] is the reverse of
//! [`crate::export::export`], so that `learner serve --policy FILE` continues PPO from the policy
//! the controller plays (`rt-controller train --policy FILE`) instead of from random weights.
//!
//! The actor's layers and the log standard deviation are copied from the file; the critic keeps
//! its initial weights (a policy file carries none) and Adam starts afresh. The file's observation
//! statistics become the normaliser's, weighing as much as one rollout (`ppo.n_steps`
//! transitions), so the next rollouts move them as they would have moved the trained run's.
//! Without observation normalisation the file carries mean 0, variance
//! [`UNNORMALISED_SCALE`]² and a first layer times [`UNNORMALISED_SCALE`]; the import divides it
//! back, exactly (a power of two).

use shared::policy::{ParamBlock, PolicyLayout, PolicyWeights};
use thiserror::Error;

use crate::export::{UNNORMALISED_SCALE, policy_layout};
use crate::normalizer::ObsNormalizer;
use crate::trainer::Trainer;

/// A policy that cannot be trained on with the trainer's settings.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ImportError {
    /// The policy's actor is not the one the settings train.
    #[error(
        "the policy's layout is {policy} but the settings train {settings}: give the learner the \
         settings the policy was trained with (its run directory's controller.toml)"
    )]
    LayoutMismatch {
        /// The policy's layout.
        policy: PolicyLayout,
        /// The layout of the trainer's actor (`ppo.hidden`, `ppo.activation`, the observation).
        settings: PolicyLayout,
    },
    /// The settings train without observation normalisation, but the policy was trained with it.
    #[error(
        "the policy normalises its observations (input {index}: mean {mean}, variance {var}) but \
         `ppo.normalize_obs` = false: give the learner the settings the policy was trained with"
    )]
    Normalised {
        /// The first input whose statistics are not the fixed ones of an unnormalised policy.
        index: usize,
        /// Its mean.
        mean: f32,
        /// Its variance.
        var: f32,
    },
}

/// What [`import`] puts into a trainer: the actor's layers, log-std and normaliser.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ImportedActor {
    /// Per layer, input to output: the weight (`[d_input, d_output]`, row-major) and the bias.
    pub layers: Vec<(Vec<f32>, Vec<f32>)>,
    /// The log standard deviation of the action.
    pub log_std: f32,
    /// The observation statistics the actor was trained with.
    pub normalizer: ObsNormalizer,
}

/// Puts `weights` into `trainer` as its policy `version`: the actor, the log-std and the
/// observation statistics; Adam starts afresh at `learning_rate`.
pub fn import(
    trainer: &mut Trainer,
    weights: &PolicyWeights,
    version: u64,
    learning_rate: f64,
) -> Result<(), ImportError> {
    let settings_layout = policy_layout(trainer);
    if *weights.layout() != settings_layout {
        return Err(ImportError::LayoutMismatch {
            policy: *weights.layout(),
            settings: settings_layout,
        });
    }
    let (normalizer, first_layer_scale) = normalizer_of(trainer, weights)?;
    let first_weight: Vec<f32> = weights
        .block(ParamBlock::L1Weight)
        .iter()
        .map(|w| w / first_layer_scale)
        .collect();
    let block = |b: ParamBlock| weights.block(b).to_vec();
    let actor = ImportedActor {
        layers: vec![
            (first_weight, block(ParamBlock::L1Bias)),
            (block(ParamBlock::L2Weight), block(ParamBlock::L2Bias)),
            (block(ParamBlock::L3Weight), block(ParamBlock::L3Bias)),
        ],
        log_std: weights.log_std(),
        normalizer,
    };
    trainer.replace_actor(actor, version, learning_rate);
    Ok(())
}

/// The normaliser `weights` were trained with and the factor their first layer carries: the
/// file's statistics at the weight of one rollout, or, without normalisation, the fixed ones and
/// [`UNNORMALISED_SCALE`].
fn normalizer_of(
    trainer: &Trainer,
    weights: &PolicyWeights,
) -> Result<(ObsNormalizer, f32), ImportError> {
    let (mean, var) = (weights.obs_mean(), weights.obs_var());
    if trainer.normalizer().is_enabled() {
        let count = trainer.settings().n_steps as f64;
        return Ok((ObsNormalizer::with_statistics(mean, var, count), 1.0));
    }
    let fixed_var = UNNORMALISED_SCALE * UNNORMALISED_SCALE;
    match mean
        .iter()
        .zip(var)
        .position(|(m, v)| *m != 0.0 || *v != fixed_var)
    {
        Some(index) => Err(ImportError::Normalised {
            index,
            mean: mean[index],
            var: var[index],
        }),
        None => Ok((
            ObsNormalizer::new(trainer.obs_dim(), false),
            UNNORMALISED_SCALE,
        )),
    }
}

#[cfg(test)]
mod tests {
    use shared::config::ppo::PpoSettings;
    use shared::policy::Activation;

    use super::*;
    use crate::export::export;
    use crate::rollout::Rollout;
    use crate::synthetic::zero_policy_rollout;

    fn small(normalize_obs: bool) -> PpoSettings {
        PpoSettings {
            n_steps: 100,
            minibatch_size: 50,
            update_epochs: 2,
            hidden: [16, 16],
            normalize_obs,
            ..PpoSettings::default()
        }
    }

    fn rollout(seed: u64) -> Rollout {
        zero_policy_rollout(0.6, seed)
    }

    /// A trainer after one update, so its actor and statistics are no longer initial.
    fn trained(settings: &PpoSettings) -> Trainer {
        let mut trainer = Trainer::new(settings, 6);
        trainer.update(&rollout(3));
        trainer
    }

    #[test]
    fn an_imported_policy_exports_bit_for_bit_as_it_came_in() {
        for normalize_obs in [true, false] {
            let settings = small(normalize_obs);
            let policy = export(&trained(&settings)).unwrap();
            let mut sut = Trainer::new(
                &PpoSettings {
                    seed: 99,
                    ..settings
                },
                6,
            );
            import(&mut sut, &policy, 9, 3e-5).unwrap();
            assert_eq!(
                export(&sut).unwrap(),
                policy,
                "normalize_obs = {normalize_obs}"
            );
            assert_eq!(sut.counters().policy_version, 9);
            assert_eq!(sut.counters().updates, 0);
            assert_eq!(sut.learning_rate(), 3e-5);
        }
    }

    #[test]
    fn ppo_continues_from_an_imported_policy_to_the_next_version() {
        let settings = small(true);
        let policy = export(&trained(&settings)).unwrap();
        let mut sut = Trainer::new(&settings, 6);
        import(&mut sut, &policy, 9, settings.learning_rate).unwrap();
        let stats = sut.update(&rollout(4));
        assert!(stats.policy_loss.is_finite());
        assert_eq!(sut.counters().policy_version, 10);
        assert_ne!(export(&sut).unwrap(), policy);
    }

    #[test]
    fn an_imported_policy_keeps_its_statistics_through_ppo_unless_told_otherwise() {
        for freeze in [true, false] {
            let settings = PpoSettings {
                freeze_obs_stats_after_clone: freeze,
                ..small(true)
            };
            let policy = export(&trained(&settings)).unwrap();
            let mut sut = Trainer::new(&settings, 6);
            import(&mut sut, &policy, 9, settings.learning_rate).unwrap();
            sut.update(&rollout(4));
            let after = export(&sut).unwrap();
            let kept = after.obs_mean() == policy.obs_mean() && after.obs_var() == policy.obs_var();
            assert_eq!(kept, freeze, "freeze_obs_stats_after_clone = {freeze}");
        }
    }

    #[test]
    fn a_clone_onto_an_imported_policy_fits_under_statistics_updated_from_its_demonstrations() {
        let settings = small(true);
        let policy = export(&trained(&settings)).unwrap();
        let mut sut = Trainer::new(&settings, 6);
        import(&mut sut, &policy, 9, settings.learning_rate).unwrap();
        let demos = zero_policy_rollout(0.2, 5).episodes().to_vec();
        sut.clone_demonstrations(&demos, &shared::config::WarmStartSettings::default());
        let cloned = export(&sut).unwrap();
        assert_ne!(cloned.obs_mean(), policy.obs_mean());
        sut.update(&rollout(4));
        assert_eq!(
            export(&sut).unwrap().obs_mean(),
            cloned.obs_mean(),
            "then kept"
        );
    }

    #[test]
    fn a_policy_of_another_hidden_size_or_activation_is_refused_naming_both_layouts() {
        let policy = export(&trained(&small(true))).unwrap();
        for other in [
            PpoSettings {
                hidden: [32, 16],
                ..small(true)
            },
            PpoSettings {
                activation: Activation::Relu,
                ..small(true)
            },
        ] {
            let mut sut = Trainer::new(&other, 6);
            let err = import(&mut sut, &policy, 9, 3e-4).unwrap_err();
            let message = err.to_string();
            assert!(message.contains(&policy.layout().to_string()), "{message}");
            assert!(
                message.contains(&policy_layout(&sut).to_string()),
                "{message}"
            );
        }
    }

    #[test]
    fn a_normalised_policy_is_refused_by_settings_without_normalisation() {
        let policy = export(&trained(&small(true))).unwrap();
        let mut sut = Trainer::new(&small(false), 6);
        let err = import(&mut sut, &policy, 9, 3e-4).unwrap_err();
        assert!(matches!(err, ImportError::Normalised { .. }), "{err}");
        assert!(err.to_string().contains("ppo.normalize_obs"), "{err}");
    }
}
