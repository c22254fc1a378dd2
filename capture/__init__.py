"""Motion capture: readers, cleaning, calibration (numpy/scipy only; nothing here imports Warp)."""
