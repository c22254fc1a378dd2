"""Kinect's Foot landmark located on the feet from a capture's flat-foot frames (capture.personal.
calibrate_foot_landmark): a sensor whose Foot joint sits elsewhere than the tables' ball of the foot no longer
reads every flat foot as tilted, and a capture that agrees with the tables keeps them."""

import copy

import numpy as np
import pytest

from warpgait.capture.personal import FOOT_SITE, kinect_landmarks
from warpgait.capture.readers import write_warpgait_csv
from warpgait.capture.synthetic import synthetic_kinect
from warpgait.errors import ModelError, OptionError
from warpgait.model import Model
from warpgait.prepare import prepare_capture

#: a Foot landmark where Kinect v2 puts it on the dataset's walker: 6.6 cm below the ankle, 8.5 cm ahead
KINECT_LIKE = np.array([0.0, -0.066, 0.085])


def _capture(tmp_path, model, rec, name, noise, site=None):
    gen = copy.deepcopy(model)
    if site is not None:
        for s in "lr":
            gen.body(f"foot_{s}").sites[FOOT_SITE] = np.asarray(site, float)
    cap = synthetic_kinect(gen, rec.time[0], rec.body_pos[0], rec.body_quat[0], noise=noise, seed=3)
    return write_warpgait_csv(cap, tmp_path / f"{name}.csv")


def _ankle_flexion_bias(prepared, rec) -> float:
    """Mean (captured − true) flexion of the left ankle [rad] over the capture."""
    m = prepared.model
    k = m.q_starts()[m.joint_index("ankle_l")]
    offset = float(prepared.calibrated.report.get("kept", [0.0])[0])
    idx = np.clip(np.searchsorted(rec.time[0], prepared.calibrated.time + offset - 1e-9), 0, len(rec.time[0]) - 1)
    return float(np.mean(prepared.qpos[:, k] - rec.qpos[0][idx, k]))


def test_a_kinect_like_foot_landmark_is_located_and_the_ankle_bias_removed(simulated, tmp_path):
    model, rec = simulated
    path = _capture(tmp_path, model, rec, "kinect_like", 0.015, KINECT_LIKE)
    tables = prepare_capture(path, 1.75, 70.0, foot_landmark="tables")
    measured = prepare_capture(path, 1.75, 70.0)
    r = measured.report["foot_landmark"]
    assert r["used"] and r["frames"] > 50
    np.testing.assert_allclose(r["offset_m"], KINECT_LIKE[1:], atol=0.012)
    for s in "lr":
        site = measured.model.body(f"foot_{s}").sites[FOOT_SITE]
        np.testing.assert_allclose(site, [0.0, *r["offset_m"]])
        np.testing.assert_allclose(kinect_landmarks(measured.model)["FootLeft" if s == "l" else "FootRight"][1], site)
    assert "foot_landmark" not in tables.report and not tables.model.body("foot_l").sites
    bias_tables, bias_measured = _ankle_flexion_bias(tables, rec), _ankle_flexion_bias(measured, rec)
    assert abs(bias_tables) > 0.25  # every flat foot read ~20° tilted
    assert abs(bias_measured) < 0.07


@pytest.mark.parametrize("noise", [0.0, 0.015])
def test_a_capture_that_agrees_with_the_tables_keeps_them(simulated, tmp_path, noise):
    model, rec = simulated
    prepared = prepare_capture(_capture(tmp_path, model, rec, f"tables_{noise}", noise), 1.75, 70.0)
    r = prepared.report["foot_landmark"]
    assert not r["used"], r
    assert not prepared.model.body("foot_l").sites and not prepared.model.body("foot_r").sites
    np.testing.assert_allclose(r["offset_m"], r["default_m"], atol=0.015)


def test_sites_survive_the_model_file_and_bad_ones_are_named(simulated):
    model, _ = simulated
    m = copy.deepcopy(model)
    m.body("foot_l").sites[FOOT_SITE] = KINECT_LIKE
    back = Model.from_dict(m.to_dict())
    np.testing.assert_allclose(back.body("foot_l").sites[FOOT_SITE], KINECT_LIKE)
    assert "sites" not in model.to_dict()["bodies"][0]
    d = m.to_dict()
    foot = next(b for b in d["bodies"] if b["name"] == "foot_l")
    foot["sites"][FOOT_SITE] = [0.0, "up", 0.1]
    with pytest.raises(ModelError, match=r"foot_l\)\.sites\.kinect_Foot"):
        Model.from_dict(d)


def test_an_unknown_foot_landmark_option_is_named(simulated, tmp_path):
    model, rec = simulated
    with pytest.raises(OptionError, match="--foot-landmark"):
        prepare_capture(_capture(tmp_path, model, rec, "x", 0.0), 1.75, 70.0, foot_landmark="toes")
