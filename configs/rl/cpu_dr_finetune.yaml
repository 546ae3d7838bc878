# A teacher trained without randomization, fine-tuned under Table 9 (cpu_dr_prior's randomization and
# references). Start it with --init-from a teacher checkpoint (the shipped ones: python/dsr/assets/teacher_T.pt).
# - The actor's encoder and the critic start blind to e (init_blind_intrinsics): a Full run starts acting as its
#   w/o Dynamics counterpart (--ablation no_dynamics folds the same teacher at the same e), so any gain of Full
#   over w/o Dynamics is what it learned from e.
# - The critic is fresh (a shipped teacher has none): 50 warm-up iterations, then it keeps learning at 5e-4
#   while the actor moves at 1e-5. With one adaptive rate (KL ~0.01 per update) every hammer fine-tune lost its
#   grasp within 20 iterations of the warm-up's end; docs/experiments.md, "Randomized fine-tunes". A run
#   folder's critic, trained without randomization, is not taken either (init_critic), so that a teacher's run
#   folder starts the fine-tune as its shipped copy does.
#   dsr rl train --task hammer --profile cpu_dr_finetune --init-from python/dsr/assets/teacher_hammer.pt --bank BANK
base: cpu_dr_prior
profile: cpu_dr_finetune
iterations: 200
init_blind_intrinsics: true
init_critic: false
ppo: {schedule: fixed, actor_learning_rate: 1.0e-5}
