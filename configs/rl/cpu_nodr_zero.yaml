# `cpu_nodr_demos` with the actor's output layer zeroed at the start (network.zero_init_actor_output), so that a
# residual teacher starts as kinematic retargeting of its references instead of a random residual. Made for the
# tasks whose planned grasps kinematic retargeting already carries some of the way (bottle, hammer, watering can;
# docs/rl.md):
#   dsr rl train --task hammer --profile cpu_nodr_zero --data HAMMER_SET/augmented --iterations 400
profile: cpu_nodr_zero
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
  zero_init_actor_output: true
references: {source: data, anchor: true}
sim: {physics: {object_deviation_limit: 0.10}, randomization: {enabled: false}}
