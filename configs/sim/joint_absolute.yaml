# App. D baseline: joint_absolute (scales/limits: dsr.sim.config.ActionConfig)
action:
  representation: joint_absolute
