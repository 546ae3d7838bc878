"""Evaluation of the trained policies and of the prior, above the teacher (dsr.rl) and the student (dsr.student):

- :mod:`~dsr.evaluation.harness`: the harness (SR / OTE / OOE over environments x trials x seeds) for teachers,
  students and kinematic retargeting, checkpoint selection, the Table 2 and Table 3 writers (``dsr rl eval``,
  ``select``, ``table``);
- :mod:`~dsr.evaluation.adaptation`: a student's adaptation metrics (contact F1, dynamics latent error);
- :mod:`~dsr.evaluation.sensitivity`: SR with one group of randomization terms at a time (``dsr rl sensitivity``);
- :mod:`~dsr.evaluation.joint_limits`: the arm's joints against the Franka Panda limits (``dsr rl joint-limits``);
- :mod:`~dsr.evaluation.play`: rollout videos (``dsr rl play``);
- :mod:`~dsr.evaluation.prior_fidelity`: the fidelity report of a prior, teachers on its references included
  (``dsr prior fidelity``);
- :mod:`~dsr.evaluation.commands`: the command-line wiring of the above.
"""
