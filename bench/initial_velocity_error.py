"""How far off a capture's initial velocities are, frame by frame over the gait cycle: the canonical walk through
synthetic Kinect (with and without 1.5 cm noise, 3 seeds) and the capture pipeline (6 Hz joint filter), then the
central-difference state of ``warpgait.convert.initial_state`` at each frame against the simulation's joint
velocities (RMS over the non-root DOFs, rad/s). The errors peak at foot contacts, which is why a capture's
target starts ``start_settle`` after one.

    python bench/initial_velocity_error.py
"""

import tempfile
from pathlib import Path

import numpy as np


def main():
    from warpgait import standard_human
    from warpgait.capture.readers import write_warpgait_csv
    from warpgait.capture.synthetic import synthetic_kinect
    from warpgait.convert import initial_state
    from warpgait.engine import Engine, SimOptions
    from warpgait.identify import prepare_capture
    from warpgait.walks import canonical_walk, walk_initial_state

    m, c, o = standard_human(1.75, 70), canonical_walk(), SimOptions(dt=1 / 1200)
    q0, v0 = walk_initial_state(m, c, options=o)
    e = Engine(m, o, controller=c)
    e.reset(q0, v0)
    hi = e.simulate(3.0, 1 / 120)
    frames = range(6, 60)
    for noise in (0.0, 0.015):
        errs = []
        for seed in range(3):
            cap = synthetic_kinect(m, hi.time[0], hi.body_pos[0], hi.body_quat[0], noise=noise, seed=seed)
            with tempfile.TemporaryDirectory() as d:
                pc = prepare_capture(write_warpgait_csv(cap, Path(d) / "x.csv"), 1.75, 70, model=m, cutoff=6.0,
                                     dt=1 / 24)
            errs.append([np.sqrt(np.mean((initial_state(m, pc.calibrated.time, pc.qpos, f)[1][6:]
                                          - hi.qvel[0, f * 5][6:]) ** 2)) for f in frames])
        print(f"noise {100 * noise:.1f} cm:", " ".join(f"{x:.2f}" for x in np.mean(errs, 0)))
    print("stance (0 left, 1 right):", "".join(str(s) for s in hi.stance[0][::5][6:60]))


if __name__ == "__main__":
    main()
