# Stage 2 of the held-out bowl recipe (docs/rl.md): a stage-1 teacher fine-tuned on 300 augmented references, the
# entropy bonus scaled with reward_scale (0.005 x 0.05) to hold the action std at 0.65 (unscaled: 0.83, lower SR).
#   dsr rl train --task bowl --profile cpu_nodr_finetune --data DATA/augmented --init-from STAGE1/model_999.pt
base: cpu_nodr_demos
profile: cpu_nodr_finetune
iterations: 600
references: {anchor: false}  # as trained; re-anchoring acts on prior references only
ppo: {entropy_coef: 0.00025}
