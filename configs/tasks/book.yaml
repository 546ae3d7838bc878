# Pick and place the book inside the target region beside the partition (docs/tasks.md).
task: book
text: pick and place the book
benchmark_index: 3  # its place in the benchmark (TASK_NAMES, --task all)
episode_s: 8.0
object: {name: book, shape: book, mass: 0.4, friction: 0.6, scale: 1.0, symmetry_axis: null}
demo: {script: book}
init: {x: [0.50, 0.60], y: [-0.05, 0.05], yaw_deg: [20.0, 80.0]}  # the scripted grasp's heading +/-30 (dsr.data.demos.BOOK_GRASP)
target: {region_center: [0.50, 0.23, 0.0], region_half: [0.18, 0.09, 0.0]}
partition: {enabled: true, center: [0.50, 0.42, 0.10], half: [0.25, 0.01, 0.10]}
success:
  pos_tol: 0.06
  angle_tol_deg: 20.0
  upright_tol_deg: 15.0    # lying flat
  max_speed: 0.2
