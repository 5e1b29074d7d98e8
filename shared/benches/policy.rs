//! The controller's forward pass over the flat weights (`policy_forward`: the paper's obs 6,
//! ReLU), with the Tanh and the extended-observation variants beside it.
//!
//! Run with `cargo bench -p shared --bench policy`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use shared::policy::{Activation, PolicyLayout, PolicyScratch, PolicyWeights};

fn forward(c: &mut Criterion, id: &str, layout: PolicyLayout) {
    let weights = PolicyWeights::initial(layout, 111).expect("a valid layout");
    let mut scratch = PolicyScratch::new(&layout);
    let obs: Vec<f32> = (0..layout.obs_dim).map(|i| 0.1 * i as f32 - 0.3).collect();
    c.bench_function(id, |b| {
        b.iter(|| weights.mean_action(black_box(&obs), &mut scratch))
    });
}

fn policy_forward(c: &mut Criterion) {
    forward(c, "policy_forward", PolicyLayout::new(6, Activation::Relu));
    forward(
        c,
        "policy_forward_tanh",
        PolicyLayout::new(6, Activation::Tanh),
    );
    forward(
        c,
        "policy_forward_obs31_relu",
        PolicyLayout::new(31, Activation::Relu),
    );
}

criterion_group!(benches, policy_forward);
criterion_main!(benches);
