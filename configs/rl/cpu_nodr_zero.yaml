# `cpu_nodr_demos` with the actor's output layer zeroed, so that a residual teacher starts as kinematic retargeting
# of its references: for tasks where retargeting gets part of the way (bottle, hammer, watering can; docs/rl.md).
#   dsr rl train --task hammer --profile cpu_nodr_zero --data HAMMER_SET/augmented --iterations 400
base: cpu_nodr_demos
profile: cpu_nodr_zero
network: {zero_init_actor_output: true}
