# Stage 2 of the held-out bowl recipe started from the shipped bowl teacher instead of a stage-1 run (docs/rl.md).
# The shipped teacher carries no critic, so the critic starts fresh and learns alone for 50
# iterations (the actor frozen); the action std restarts at 0.65 (the shipped teacher ended at ~1.1):
#   dsr data demos --out data --task bowl
#   dsr data augment --out data --task bowl --num-per-task 300 --config configs/data/augment_5cm.yaml
#   dsr rl train --task bowl --profile cpu_nodr_finetune_shipped --data data/augmented \
#       --init-from python/dsr/assets/teacher_bowl.pt
profile: cpu_nodr_finetune_shipped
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
init_action_std: 0.65
critic_warmup_iterations: 50
