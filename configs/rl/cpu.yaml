# Teacher PPO on this 2-core CPU (dsr.rl.config.RlConfig). Changes against `paper` (Tables 5 and 7 otherwise):
#   num_envs 8192 -> 128, actor/critic [1024, 512, 256, 128] -> [256, 128, 64] (the update of the paper-size MLPs
#   costs more than the physics here), iterations 5000 -> 600 (1.84 M env steps, ~17 min on one core).
# Additions to the paper (docs/rl.md, "Tracking-failure termination"): an episode ends when the object is more than
#   10 cm from the reference (sim.physics.object_deviation_limit; training only, evaluation scores whole
#   episodes), and prior references are re-anchored on the real object (references.anchor).
profile: cpu
num_envs: 128
iterations: 600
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
references: {source: bank, bank_size: 1024, anchor: true}
sim: {physics: {object_deviation_limit: 0.10}}
