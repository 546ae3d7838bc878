# Pick up the watering can, pour (spout down) and put it back (docs/tasks.md).
task: watering_can
text: pick up the watering can and pour
benchmark_index: 2  # its place in the benchmark (TASK_NAMES, --task all)
episode_s: 10.0
object: {name: watering_can, shape: watering_can, mass: 0.4, friction: 0.6, scale: 1.0, symmetry_axis: null}
demo: {script: watering_can}
init: {x: [0.50, 0.60], y: [-0.05, 0.05], yaw_deg: [-30.0, 30.0]}
success:
  pos_tol: 0.06
  angle_tol_deg: 25.0
  upright_tol_deg: 15.0
  max_speed: 0.25
  lift_height: 0.05
  pour_tilt_deg: 25.0      # spout-down tilt to reach while lifted
