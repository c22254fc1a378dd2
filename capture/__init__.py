"""Motion capture: readers, cleaning, calibration, personal model, joint rotations, stance (numpy/scipy only).

The boundary: ``capture/`` turns recordings into calibrated captures and into models of the Warp-free model layer
it produces (``warpgait.model``, ``warpgait.kinematics``, ``warpgait.standard``, ``warpgait.anthropometry``), and
uses ``warpgait.errors`` and ``warpgait.textfiles``; it imports nothing else of warpgait (no Warp, no engine, no
run folders) — ``tests/test_reliability.py::test_capture_imports_only_the_model_layer`` holds it to that."""
