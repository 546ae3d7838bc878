# Stage 2 of the held-out bowl recipe from the shipped bowl teacher (docs/rl.md), which has no critic: the critic
# learns alone for 50 iterations (actor frozen) and the action std restarts at 0.65 (the shipped teacher's: ~1.1).
#   dsr data demos --out data --task bowl
#   dsr data augment --out data --task bowl --num-per-task 300 --config configs/data/augment_5cm.yaml
#   dsr rl train --task bowl --profile cpu_nodr_finetune_shipped --data data/augmented \
#       --init-from python/dsr/assets/teacher_bowl.pt
base: cpu_nodr_finetune
profile: cpu_nodr_finetune_shipped
init_action_std: 0.65
critic_warmup_iterations: 50
