"""Simulation: MuJoCo scenes (scene.py), the physics backend (backend.py), the batched environment (env.py), the
action representations (actions.py) and the rsl-rl adapter (rslrl.py). Import the submodules directly."""
