# The bowl's teacher: `cpu_dr_prior` (Table 9 randomization on from the first iteration) trained for 800
# iterations instead of 400. It is the shipped randomization-trained teacher: at 400 iterations three seeds keep
# 0.76-1.00 of their nominal SR under randomization, at 800 they keep 0.90-0.91 and their nominal SR comes back
# near the unrandomized recipe's (docs/experiments.md, "Randomization and sensitivity (Table 9)"). 800 iterations
# (2,457,600 env steps) take about 30 min on one core beside a second job.
#   dsr rl train --task bowl --profile cpu_dr_prior_bowl --bank BANK --threads 1
#   dsr rl distill --teacher RUN --profile cpu_lb5 --threads 1
base: cpu_dr_prior
profile: cpu_dr_prior_bowl
iterations: 800
