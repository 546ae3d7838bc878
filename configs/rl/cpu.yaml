# Teacher PPO on this 2-core CPU (dsr.rl.config.RlConfig). Changes against `paper` (Tables 5 and 7 otherwise):
#   num_envs 8192 -> 128, actor/critic [1024, 512, 256, 128] -> [256, 128, 64] (the update of the paper-size MLPs
#   costs more than the physics here), iterations 5000 -> 300 (the shipped teachers: 921,600 env steps).
profile: cpu
num_envs: 128
iterations: 300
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
  init_noise_std: 1.0
references: {source: bank, bank_size: 1024}
