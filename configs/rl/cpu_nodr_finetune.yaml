# Stage 2 of the held-out bowl recipe (docs/rl.md): fine-tune a stage-1 teacher on 300 augmented
# references. The entropy bonus is scaled with reward_scale (0.005 x 0.05), which keeps the action std at 0.65
# (unscaled, it grew to 0.83 and SR fell):
#   dsr rl train --task bowl --profile cpu_nodr_finetune --data DATA/augmented --init-from STAGE1/model_999.pt
profile: cpu_nodr_finetune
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
  init_noise_std: 0.5
references: {source: data}
sim: {physics: {object_deviation_limit: 0.10}, randomization: {enabled: false}}
ppo: {entropy_coef: 0.00025}
