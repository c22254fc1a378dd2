"""Exporters: MJCF (MuJoCo), USD (UsdPhysics + time-sampled motion) and OpenSim (.osim model + .mot motion)."""
