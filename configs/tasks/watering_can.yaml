# Pick up the watering can, pour (spout down) and put it back (docs/tasks.md).
task: watering_can
text: pick up the watering can and pour
benchmark_index: 2  # its place in the benchmark (TASK_NAMES, --task all)
episode_s: 10.0
# the arm's start branch: next to this configuration [rad] every joint starts >= 0.29 rad inside its limits;
# on the branch solved from q_home joint 5 starts 0.004 rad from its own, and the arm does not reach the handles
# of the far cans (docs/sim_model.md, "Start configuration"; python scripts/start_branches.py --widest)
arm_start_near: [0.52, -1.05, -1.34, -2.78, 2.31, 2.71, 0.48]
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
