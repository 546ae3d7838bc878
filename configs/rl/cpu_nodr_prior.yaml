# `cpu_nodr_zero_warm` on the prior's references (a bank, the paper's protocol), without the entropy bonus: a
# state-independent std under Adam grows at about the learning rate with any bonus (docs/experiments.md, "What
# moves with the fall"). The plain value loss and no bootstrap at the reference's end keep PPO from losing what it
# learned (docs/rl.md, "The falling return"). The actor learns at a fixed 1e-5 and the critic at 5e-4: rsl-rl's
# one KL-adaptive rate takes a step of KL 0.015-0.02 per update whatever its floor, which costs a teacher that
# starts at kinematic retargeting part of its grasps (docs/experiments.md, "The actor at a rate of its own").
#   dsr rl bank --prior PRIOR --task hammer --num 1024 --seed 0 --out BANK
#   dsr rl train --task hammer --profile cpu_nodr_prior --bank BANK --threads 1
# 200 iterations (614,400 env steps), every task.
base: cpu_nodr_zero_warm
profile: cpu_nodr_prior
iterations: 200
references: {source: bank, anchor: true}
bootstrap_time_outs: false
ppo: {entropy_coef: 0.0, use_clipped_value_loss: false, schedule: fixed, actor_learning_rate: 1.0e-5}
