//! The controller's per-step policy work allocates nothing: the forward pass, sampling, the
//! observation builder, the weights-message check and the copy into the spare weights slot.
//!
//! Its own test binary, with a `#[global_allocator]` that counts the allocations of the
//! measuring thread only (other test-harness threads cannot disturb the count).

use std::hint::black_box;

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;
use shared::alloc_count::{CountingAllocator, allocations_in};
use shared::msg::OBS_MAX;
use shared::obs::{ObsInput, ObservationBuilder, ObservationLayout};
use shared::policy::{
    ActionMode, Activation, PolicyLayout, PolicyScratch, PolicyWeights, payload_checksum,
    validate_weights,
};

/// The system allocator, counting this thread's allocations.
#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// Allocations made by `work` on this thread.
fn allocations_during(work: impl FnOnce()) -> usize {
    allocations_in(work).1 as usize
}

/// Measured calls, after the warm-up.
const CALLS: usize = 1000;
/// Steps of the episode the observation builder walks through.
const N_STEPS: u32 = 50;

/// Everything the controller does with the policy in one step, plus the weights swap.
struct StepWork {
    weights: PolicyWeights,
    spare: PolicyWeights,
    incoming: PolicyWeights,
    scratch: PolicyScratch,
    rng: ChaCha8Rng,
    builder: ObservationBuilder,
    obs: [f32; OBS_MAX],
    ref_amp_dbfs: Vec<f32>,
    ref_onset: Vec<f32>,
}

impl StepWork {
    fn new(obs_layout: ObservationLayout, activation: Activation) -> Self {
        let layout = PolicyLayout::new(obs_layout.dim(), activation);
        let weights = PolicyWeights::initial(layout, 1).unwrap();
        Self {
            spare: weights.clone(),
            incoming: PolicyWeights::initial(layout, 2).unwrap(),
            scratch: PolicyScratch::new(&layout),
            rng: ChaCha8Rng::seed_from_u64(3),
            builder: ObservationBuilder::new(obs_layout).unwrap(),
            obs: [0.0; OBS_MAX],
            ref_amp_dbfs: (0..N_STEPS).map(|k| -60.0 + k as f32).collect(),
            ref_onset: (0..N_STEPS).map(|k| (k % 7) as f32).collect(),
            weights,
        }
    }

    fn run(&mut self, call: usize) {
        let step = call as u32 % N_STEPS;
        let input = ObsInput {
            angle_rad: 0.1 + 0.001 * step as f32,
            velocity_rad_s: 0.05,
            dt_s: 0.02,
            step_amp_dbfs: -45.0,
            step,
            n_steps: N_STEPS,
            ref_amp_dbfs: &self.ref_amp_dbfs,
            ref_onset: &self.ref_onset,
            ref_attacks_s: &[0.25, 0.6],
            ref_attack_levels_dbfs: &[-4.0, -8.0],
        };
        let dim = self.builder.build(&input, &mut self.obs).unwrap();
        let obs = &self.obs[..dim];
        let mean = self.weights.mean_action(obs, &mut self.scratch).unwrap();
        black_box(self.weights.sample(mean, &mut self.rng));
        let mode = ActionMode::Stochastic;
        black_box(
            self.weights
                .act(obs, &mut self.scratch, mode, &mut self.rng)
                .unwrap(),
        );

        let header = self.incoming.weights_header(call as u64, 0);
        let payload = self.incoming.params();
        validate_weights(&header, payload, self.spare.layout()).unwrap();
        black_box(payload_checksum(payload));
        self.spare.copy_from_slice(payload).unwrap();
    }
}

fn assert_allocation_free(obs_layout: ObservationLayout, activation: Activation) {
    let mut sut = StepWork::new(obs_layout, activation);
    for call in 0..10 {
        sut.run(call);
    }
    let allocations = allocations_during(|| {
        for call in 0..CALLS {
            sut.run(call);
        }
    });
    assert_eq!(allocations, 0, "{obs_layout:?} {activation:?}");
    assert_eq!(sut.spare, sut.incoming);
}

#[test]
fn the_counter_sees_an_allocation() {
    let allocations = allocations_during(|| {
        black_box(vec![1u8; 64]);
    });
    assert!(allocations >= 1);
}

#[test]
fn policy_step_work_allocates_nothing_in_paper_mode() {
    assert_allocation_free(ObservationLayout::paper(), Activation::Relu);
}

#[test]
fn policy_step_work_allocates_nothing_in_extended_mode() {
    assert_allocation_free(
        ObservationLayout::extended(shared::obs::LOOKAHEAD_MAX),
        Activation::Tanh,
    );
}
