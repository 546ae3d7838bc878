# The paper's data (Sec. 3.2, App. A): seven demonstrations per task over varied initial yaws, about 300 augmented
# trajectories per task resampled to T = 220, a random rotation about the symmetry axis of symmetric objects.
# The paper gives neither delta_c nor the ranges of d and theta: d_x, d_y in +/-20 cm and theta in +/-30 deg are
# its prior evaluation sweep (Sec. 4.1), delta_c and the demonstrations' yaw spread the `cpu` profile's. No
# redraw of transforms that carry the placement out of the target region (augment.goal_in_region false).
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
  goal_in_region: false
