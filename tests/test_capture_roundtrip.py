"""Round trip: canonical walk simulated → synthetic Kinect (CSV) → read → clean → calibrate → personal model."""

import numpy as np
import pytest

from warpgait import Engine, SimOptions, standard_human
from warpgait.capture.calibrate import calibrate
from warpgait.capture.clean import clean
from warpgait.capture.personal import personal_model
from warpgait.capture.readers import read_capture, write_warpgait_csv
from warpgait.capture.synthetic import synthetic_kinect
from warpgait.walks import canonical_walk, walk_initial_state


@pytest.fixture(scope="module")
def simulated():
    model = standard_human(1.75, 70.0)
    controller = canonical_walk()
    eng = Engine(model, SimOptions(), controller=controller)
    eng.reset(*walk_initial_state(model, controller))
    return model, eng.simulate(8.0, record_dt=1 / 120)


@pytest.mark.parametrize("noise,tol_m", [(0.0, 0.002), (0.015, 0.01)])
def test_personal_model_recovers_the_generating_model(tmp_path, simulated, noise, tol_m):
    model, rec = simulated
    cap = synthetic_kinect(model, rec.time[0], rec.body_pos[0], rec.body_quat[0], noise=noise, seed=3)
    path = write_warpgait_csv(cap, tmp_path / "walk.csv")
    calibrated, cal = calibrate(clean(read_capture(path)), height=1.75)
    assert cal.up_axis == "+y" and cal.forward_axis == "-z"
    personal, seg = personal_model(calibrated, 1.75, 70.0)
    assert personal.body_names == model.body_names
    for a, b in zip(model.bodies, personal.bodies):
        assert abs(a.mass - b.mass) <= 0.01 * a.mass, a.name
        assert np.abs(a.joint.pos_parent - b.joint.pos_parent).max() <= tol_m, a.name
    for key in ("thigh", "shank"):
        true = abs(model.body({"thigh": "shank_l", "shank": "foot_l"}[key]).joint.pos_parent[1])
        assert abs(seg[key]["length"] - true) <= tol_m, key
