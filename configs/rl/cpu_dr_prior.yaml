# `cpu_nodr_prior` with Table 9 randomization on from the first iteration (restitution on the object-desk
# contacts only, sim.randomization.restitution_contacts' default). Starting from kinematic retargeting (the
# zero-initialized actor) it learns under randomization where a start from a random actor did not. 400
# iterations (1.23 M env steps, ~16 min on one core): at 200 the bowl's randomized SR is 11 points lower.
#   dsr rl train --task bowl --profile cpu_dr_prior --bank BANK --threads 1
#   dsr rl eval RUN --bank HELDOUT --randomization on   (and --randomization off for the nominal SR)
# Measured figures: docs/experiments.md, "Randomization and sensitivity (Table 9)". It keeps rsl-rl's one
# KL-adaptive rate, the setting those figures were measured with (cpu_dr_finetune gives the actor its own).
base: cpu_nodr_prior
profile: cpu_dr_prior
iterations: 400
sim: {randomization: {enabled: true}}
ppo: {schedule: adaptive, actor_learning_rate: 0.0}
