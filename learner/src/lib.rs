//! soundtap's PPO learner: a burn actor-critic trained on the controller's transitions.
