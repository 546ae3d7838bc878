# Stage 1 of the held-out bowl recipe (docs/rl.md): `cpu_nodr` with the initial action noise std
# 0.5 (1.0 in Table 5; 0.5 learned on more seeds, docs/rl.md), on the 7 scripted demonstrations:
#   dsr rl train --task bowl --profile cpu_nodr_demos
profile: cpu_nodr_demos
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
  init_noise_std: 0.5
references: {source: data, anchor: true}
sim: {physics: {object_deviation_limit: 0.10}, randomization: {enabled: false}}
