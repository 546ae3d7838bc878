# Pick and place the mug inside the target region: the example of a task whose object is a mesh (docs/tasks.md,
# "A task from a mesh"). Not a benchmark task (no benchmark_index): `--task mug` runs it, `--task all` does not.
task: mug
text: pick and place the mug
episode_s: 8.0
object:
  name: mug
  mesh: meshes/mug.obj      # scripts/make_example_mesh.py; MuJoCo collides with its convex hull
  mass: 0.3
  friction: 0.7
  scale: 1.0
  symmetry_axis: null       # the handle breaks the symmetry about z
demo:
  script: pick_place
  grasp_center: [0.0, 0.0, 0.05]   # on the cup's axis, half way up (the handle points to +y)
  grasp_width: 0.08                # the cup's diameter
  lift_height: 0.12
init: {x: [0.50, 0.60], y: [-0.05, 0.05], yaw_deg: [-30.0, 30.0]}
target: {region_center: [0.50, 0.23, 0.0], region_half: [0.18, 0.09, 0.0]}
success:
  pos_tol: 0.06
  angle_tol_deg: 20.0
  upright_tol_deg: 15.0
  max_speed: 0.2
