# App. D baseline: kinematic_retargeting (scales/limits: dsr.sim.config.ActionConfig)
action:
  representation: kinematic_retargeting
