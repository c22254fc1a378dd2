"""Warp kernels and device functions of warpgait (no host orchestration here)."""
