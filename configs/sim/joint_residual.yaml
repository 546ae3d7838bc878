# App. D baseline: joint_residual (scales/limits: dsr.sim.config.ActionConfig)
action:
  representation: joint_residual
