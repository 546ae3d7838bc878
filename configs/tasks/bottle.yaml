# Reorient the Pringles bottle upright (docs/tasks.md). Lengths in m, angles in degrees.
task: bottle
episode_s: 8.0
object: {mass: 0.2, friction: 0.6, scale: 1.0}
init: {x: [0.50, 0.60], y: [-0.05, 0.05], yaw_deg: [-30.0, 30.0]}
target: {region_center: [0.0, 0.0, 0.0], region_half: [0.0, 0.0, 0.0]}
success:
  pos_tol: 0.06
  angle_tol_deg: 20.0      # axis angle (the can is symmetric about its axis)
  upright_tol_deg: 20.0    # object z within this of world z (either end up)
  max_speed: 0.25
