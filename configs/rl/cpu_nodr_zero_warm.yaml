# `cpu_nodr_zero` with a critic warm-up and a smaller exploration std (docs/rl.md). A zeroed actor
# is kinematic retargeting, but the first PPO updates, from a random critic, pull it off: the bottle teacher's
# checkpoint after one update scored 64 % on test_s0, where kinematic retargeting scores 95.5 %. Here the actor
# (and its std) stays frozen for 50 iterations while the critic learns, and explores at std 0.25 instead of 0.5:
#   dsr rl train --task bottle --profile cpu_nodr_zero_warm --data BOTTLE_SET/augmented --iterations 300
profile: cpu_nodr_zero_warm
num_envs: 128
iterations: 1000
num_steps_per_env: 24
save_interval: 50
seed: 0
threads: 2
network:
  actor_hidden_dims: [256, 128, 64]
  critic_hidden_dims: [256, 128, 64]
  encoder_hidden_dims: [128, 64]
  latent_dim: 16
  activation: elu
  init_noise_std: 0.25
  zero_init_actor_output: true
references: {source: data, anchor: true}
sim: {physics: {object_deviation_limit: 0.10}, randomization: {enabled: false}}
critic_warmup_iterations: 50
