# Pick up the hammer and strike, then put it back (docs/tasks.md).
task: hammer
text: pick up the hammer and strike
benchmark_index: 1  # its place in the benchmark (TASK_NAMES, --task all)
episode_s: 10.0
object: {name: hammer, shape: hammer, mass: 0.45, friction: 0.6, scale: 1.0, symmetry_axis: null}
demo: {script: hammer}
init: {x: [0.50, 0.60], y: [-0.05, 0.05], yaw_deg: [-30.0, 30.0]}
success:
  pos_tol: 0.08
  angle_tol_deg: 30.0
  max_speed: 0.25
  lift_height: 0.05
  strike_speed: 0.4        # the head point must move down at least this fast while lifted
