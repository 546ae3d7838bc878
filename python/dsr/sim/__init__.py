"""Simulation: MuJoCo task scenes (dsr.sim.scene)."""
