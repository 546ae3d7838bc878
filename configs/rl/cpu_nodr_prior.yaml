# `cpu_nodr_zero_warm` on the prior's references (a bank, the paper's protocol), without the entropy bonus: a
# state-independent std under Adam grows at about the learning rate with any bonus (docs/experiments.md, "What
# moves with the fall"). The plain value loss and no bootstrap at the reference's end keep PPO from losing what it
# learned (docs/rl.md, "The falling return").
#   dsr rl bank --prior PRIOR --task hammer --num 1024 --seed 0 --out BANK
#   dsr rl train --task hammer --profile cpu_nodr_prior --bank BANK --threads 1
# 200 iterations (614,400 env steps), every task.
base: cpu_nodr_zero_warm
profile: cpu_nodr_prior
iterations: 200
references: {source: bank, anchor: true}
bootstrap_time_outs: false
ppo: {entropy_coef: 0.0, use_clipped_value_loss: false}
