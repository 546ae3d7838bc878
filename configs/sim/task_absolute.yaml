# App. D baseline: task_absolute (scales/limits: dsr.sim.config.ActionConfig)
action:
  representation: task_absolute
