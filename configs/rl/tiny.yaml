# A few seconds of PPO for tests and smoke runs: 8 environments, small networks, references from the scripted
# demonstrations (no prior checkpoint needed).
profile: tiny
num_envs: 8
iterations: 2
num_steps_per_env: 8
save_interval: 1
seed: 0
threads: 1
network:
  actor_hidden_dims: [32, 32]
  critic_hidden_dims: [32, 32]
  encoder_hidden_dims: [16]
  latent_dim: 4
  activation: elu
  init_noise_std: 1.0
references: {source: data}
