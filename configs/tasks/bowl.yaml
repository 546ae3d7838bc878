# Pick and place the bowl inside the target region (docs/tasks.md).
task: bowl
text: pick and place the bowl
benchmark_index: 4  # its place in the benchmark (TASK_NAMES, --task all)
episode_s: 8.0
object: {name: bowl, shape: bowl, mass: 0.25, friction: 0.6, scale: 1.0, symmetry_axis: [0.0, 0.0, 1.0]}
demo: {script: bowl}
init: {x: [0.50, 0.60], y: [-0.05, 0.05], yaw_deg: [-30.0, 30.0]}
target: {region_center: [0.50, 0.23, 0.0], region_half: [0.18, 0.09, 0.0]}
success:
  pos_tol: 0.06
  angle_tol_deg: 20.0      # axis angle (symmetric about z)
  upright_tol_deg: 15.0
  max_speed: 0.2
