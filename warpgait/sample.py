"""The bundled sample pair of ``warpgait optimize`` (``warpgait/data/sample_*.csv``), and how it was made.

The standard model (1.75 m, 70 kg) walks with the canonical controller from its mid-stride state, once as is
(healthy) and once with a 2.3 kg ankle weight strapped at the right ankle (on the shank, at its far end: 19 cm
below its COM, so it also moves the shank's COM and adds inertia about it); each walk is simulated with the
identification's time step (1/1200 s), recorded at 120 Hz and turned into a synthetic Kinect v2 capture (30 Hz,
1.5 cm noise, 3 cm at ankles and feet, dropouts) written in the warpgait Kinect CSV format. Regenerate with
``python -m warpgait.sample [OUT_DIR]``.
"""

from __future__ import annotations

import sys
from pathlib import Path

#: the sample's hidden truth: body, kg (at the ankle, see SAMPLE_AT)
SAMPLE_WEIGHT = ("shank_r", 2.3)
SAMPLE_AT = "foot_r"  # the weight sits at this child's joint: the right ankle
SAMPLE_DT = 1.0 / 1200.0
SAMPLE_SECONDS = 7.0


def make_sample(out_dir, seconds: float = SAMPLE_SECONDS, seed: int = 11) -> tuple:
    from .capture.readers import write_warpgait_csv
    from .capture.synthetic import synthetic_kinect
    from .engine import Engine, SimOptions
    from .standard import standard_human
    from .walks import canonical_walk, walk_initial_state

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model = standard_human(1.75, 70.0)
    controller = canonical_walk()
    options = SimOptions(dt=SAMPLE_DT)
    q0, v0 = walk_initial_state(model, controller, options=options)
    ankle = model.body(SAMPLE_AT).joint.pos_parent
    paths = []
    for name, m, s in (("sample_healthy.csv", model, seed),
                       ("sample_weighted.csv", model.with_added_mass(*SAMPLE_WEIGHT, ankle), seed + 1)):
        eng = Engine(m, options, controller=controller)
        eng.reset(q0, v0)
        rec = eng.simulate(seconds, record_dt=1 / 120)
        cap = synthetic_kinect(m, rec.time[0], rec.body_pos[0], rec.body_quat[0], noise=0.015, seed=s)
        paths.append(write_warpgait_csv(cap, out / name))
    return tuple(paths)


if __name__ == "__main__":
    print(make_sample(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent / "data"))
