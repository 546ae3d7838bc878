# The watering can's teacher: `cpu_nodr_prior_std01` (exploration std 0.1) trained for 800 iterations instead of
# 200. The can's teacher starts at kinematic retargeting and moves slowly at the actor's fixed 1e-5: on the
# held-out bank of the shipped prior the seed-0 run scores 39.5 % at iteration 200, 62.0 % at 400 and 62.5 % at
# 550 (docs/experiments.md, "The watering can over 800 iterations"). 800 iterations (2,457,600 env steps) take
# about 15 min on one core, within the 30-minute teacher budget.
#   dsr rl train --task watering_can --profile cpu_nodr_prior_can --bank BANK --threads 1
base: cpu_nodr_prior_std01
profile: cpu_nodr_prior_can
iterations: 800
