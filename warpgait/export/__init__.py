"""Exporters: MJCF (MuJoCo) and USD (UsdPhysics + time-sampled motion)."""
