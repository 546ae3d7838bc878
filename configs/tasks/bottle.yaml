# Reorient the Pringles bottle upright (docs/tasks.md). Lengths in m, angles in degrees.
task: bottle
text: reorient the Pringles bottle upright
benchmark_index: 0  # its place in the benchmark (TASK_NAMES, --task all)
episode_s: 8.0
object: {name: pringles_bottle, shape: bottle, mass: 0.2, friction: 0.6, scale: 1.0, symmetry_axis: [0.0, 0.0, 1.0]}
demo: {script: bottle}
init: {x: [0.50, 0.60], y: [-0.05, 0.05], yaw_deg: [-30.0, 30.0]}
target: {region_center: [0.0, 0.0, 0.0], region_half: [0.0, 0.0, 0.0]}
success:
  pos_tol: 0.06
  angle_tol_deg: 20.0      # axis angle (the can is symmetric about its axis)
  upright_tol_deg: 20.0    # object z within this of world z (either end up)
  upright_either_end: true
  max_speed: 0.25
