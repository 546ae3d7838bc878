# `cpu_dr_prior_bowl` (800 iterations, Table 9 randomization, rsl-rl's KL-adaptive rate) with the randomization
# ramped in: nominal physics for the first 150 iterations, the ranges widening linearly to Table 9's over
# iterations 150-500, the full ranges for the last 300. The teacher first learns the task as `cpu_nodr_prior`
# does in 200 iterations, then its grasp is widened to the randomized physics (docs/experiments.md,
# "Randomization and sensitivity (Table 9)").
#   dsr rl train --task T --profile cpu_dr_ramp --bank BANK --threads 1
#   dsr rl eval RUN --bank HELDOUT --randomization on   (and --randomization off for the nominal SR)
base: cpu_dr_prior_bowl
profile: cpu_dr_ramp
randomization_ramp_start: 150
randomization_ramp_iterations: 350
