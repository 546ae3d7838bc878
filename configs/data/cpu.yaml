# The data the project trains on (dsr.data.config.DataConfig): the seven scripted demonstrations per task and
# App. A's augmentation (300 trajectories per task, T = 220, d in +/-20 cm, theta in +/-30 deg), with placements
# kept 2 cm inside the target region of the pick-and-place tasks (augment.goal_in_region, docs/data.md). These
# are the dataclass defaults: `dsr data demos` and `dsr data augment` without --profile use them, and the shipped
# prior was trained on their output (seed 0).
demos:
  num_per_task: 7
  seed: 0
  yaw_range_deg: 30.0
augment:
  num_per_task: 300
  seed: 0
  delta_c: 0.22
  d_range_m: 0.20
  theta_range_deg: 30.0
  num_frames: 220
  reach_frames: null
  shard_size: 100
  symmetric_rotation: true
  goal_in_region: true
  goal_margin_m: 0.02
