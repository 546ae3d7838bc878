# App. D baseline: object_centric (scales/limits: dsr.sim.config.ActionConfig)
action:
  representation: object_centric
