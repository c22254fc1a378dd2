"""Capture readers, cleaning and calibration: own small data, fuzzed bad inputs, and the real Kinect files."""

import glob
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import SHARED_DATA
from warpgait.capture.calibrate import calibrate
from warpgait.capture.clean import clean
from warpgait.capture.kinect import INDEX
from warpgait.capture.readers import (read_capture, read_ntu_skeleton, read_pathological_tsv, read_warpgait_csv,
                                      write_warpgait_csv)
from warpgait.capture.recording import Capture, CaptureError

PATHOLOGICAL = os.path.join(SHARED_DATA, "kinect2-pathological")
needs_data = pytest.mark.skipif(not os.path.isdir(PATHOLOGICAL), reason="shared/data/kinect2-pathological absent")


def synthetic_walk(frames=90, fps=30.0, speed=1.0, camera=True, seed=0):
    """A stick figure walking toward a Kinect (camera space: subject facing −Z) or along +Y in a Z-up frame."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / fps
    base = {"SpineBase": (0, 0.95, 0), "SpineMid": (0, 1.2, 0), "SpineShoulder": (0, 1.42, 0), "Neck": (0, 1.5, 0),
            "Head": (0, 1.6, 0), "ShoulderLeft": (0.18, 1.4, 0), "ElbowLeft": (0.2, 1.12, 0),
            "WristLeft": (0.21, 0.88, 0), "HandLeft": (0.21, 0.8, 0), "HandTipLeft": (0.21, 0.72, 0),
            "ThumbLeft": (0.19, 0.8, 0.03), "HipLeft": (0.09, 0.92, 0), "KneeLeft": (0.1, 0.5, 0),
            "AnkleLeft": (0.1, 0.09, 0), "FootLeft": (0.1, 0.04, 0.1)}
    for k, v in list(base.items()):
        if k.endswith("Left"):
            base[k.replace("Left", "Right")] = (-v[0], v[1], v[2])
    P = np.zeros((frames, 25, 3))
    for name, p in base.items():
        P[:, INDEX[name]] = p
    P[:, :, 2] += speed * t[:, None]  # character frame: X left, Y up, Z forward
    P += rng.normal(0, 0.005, P.shape)
    if camera:  # subject walks toward the sensor at z = 4 m: 180° about Y
        P = np.stack([-P[..., 0], P[..., 1], 4.0 - P[..., 2]], axis=-1)
        frame = "kinect_camera"
    else:  # Z up, Y forward, X the subject's right
        P = np.stack([-P[..., 0], P[..., 2], P[..., 1]], axis=-1)
        frame = "z_up_floor"
    return Capture(t, P, np.full((frames, 25), 2, np.int8), frame, source="synthetic")


def write_tsv(path, cap, corrupt_lines=()):
    with open(path, "w") as f:
        for i in range(cap.num_frames):
            cells = [f"{cap.time[i]:.4f}"]
            for j in range(25):
                x, y, z = cap.positions[i, j]
                cells += [f"{j}.0", f"{x:.6f}", f"{y:.6f}", f"{z:.6f}"]
            if i in corrupt_lines:
                cells[3] = "nan" if i % 2 else "1e-310"
            f.write("\t".join(cells) + "\n")


def test_warpgait_csv_roundtrip(tmp_path):
    cap = synthetic_walk()
    cap.tracking[5, INDEX["HandLeft"]] = 0
    cap.tracking[6, INDEX["FootRight"]] = 1
    p = write_warpgait_csv(cap, tmp_path / "walk.csv")
    back = read_capture(p)
    assert back.frame == "kinect_camera" and back.num_frames == cap.num_frames
    assert np.isnan(back.positions[5, INDEX["HandLeft"]]).all() and back.tracking[6, INDEX["FootRight"]] == 1
    ok = back.tracking > 0
    np.testing.assert_allclose(back.positions[ok], cap.positions[ok], atol=1e-5)


def test_pathological_tsv_drops_corrupt_rows(tmp_path):
    p = tmp_path / "walk.csv"
    write_tsv(p, synthetic_walk(camera=False), corrupt_lines={10, 11, 40})
    cap = read_capture(p)
    assert cap.report["rows_dropped"] == 3 and [d["line"] for d in cap.report["dropped"]] == [11, 12, 41]
    assert cap.num_frames == 87 and cap.frame == "z_up_floor"


def test_timestamps_beyond_20_s_and_the_minute_clock(tmp_path):
    """A capture's clock is not a coordinate: a warpgait CSV recorded from t = 25 s keeps every row (the 20 m
    coordinate limit once dropped them), and the pathological dataset's seconds-within-the-minute clock is continued
    across its wrap (59.98 → 0.01 s), not sorted into a walk whose end comes first."""
    cap = synthetic_walk()
    cap.time = cap.time + 25.0
    back = read_warpgait_csv(write_warpgait_csv(cap, tmp_path / "late.csv"))
    assert back.num_frames == cap.num_frames and back.report["rows_dropped"] == 0
    np.testing.assert_allclose(back.time, cap.time, atol=1e-6)
    tsv = synthetic_walk(camera=False)
    y0 = tsv.positions[:, INDEX["SpineBase"], 1].copy()
    tsv.time = np.mod(tsv.time + 59.0, 60.0)  # 59.0 … 59.97, then 0.0 … 1.97
    p = tmp_path / "wrap.csv"
    write_tsv(p, tsv)
    back = read_pathological_tsv(p)
    assert back.report["clock_wraps"] == 1 and np.all(np.diff(back.time) > 0)
    np.testing.assert_allclose(back.time - back.time[0], np.arange(tsv.num_frames) / 30.0, atol=1e-3)
    np.testing.assert_allclose(back.positions[:, INDEX["SpineBase"], 1], y0, atol=1e-5)  # still in walk order


def test_ntu_skeleton(tmp_path):
    cap = synthetic_walk(frames=5)
    lines = ["5"]
    for f in range(5):
        lines += ["1", "72057594037931101 0 1 1 1 1 0 0.1 0.2 2", "25"]
        for j in range(25):
            x, y, z = cap.positions[f, j]
            lines.append(f"{x} {y} {z} 250 200 900 500 1 0 0 0 2")
    p = tmp_path / "S001C001P001R001A001.skeleton"
    p.write_text("\n".join(lines) + "\n")
    back = read_ntu_skeleton(p)
    np.testing.assert_allclose(back.positions, cap.positions)
    np.testing.assert_allclose(back.time, np.arange(5) / 30.0)
    p.write_text("\n".join(lines[:-3]) + "\n")
    with pytest.raises(CaptureError, match="truncated"):
        read_ntu_skeleton(p)


@pytest.mark.parametrize("mutate,needle", [
    (lambda rows: rows[:3] + [rows[3][: len(rows[3]) // 2]] + rows[4:], "line 4: expected 101"),
    (lambda rows: rows[:5] + [rows[5] + "\t1.0"] + rows[6:], "line 6: expected 101"),
    (lambda rows: rows[:2] + [rows[2].replace("\t0.5", "\tabc", 1) if "\t0.5" in rows[2] else
                               rows[2].split("\t", 3)[0] + "\tabc\t" + rows[2].split("\t", 3)[2] + "\t" +
                               rows[2].split("\t", 3)[3]] + rows[3:], "line 3: 'abc' is not a number"),
    (lambda rows: ["\t".join(["nan"] * 101)] * 5, "line 1: no valid frames"),
    (lambda rows: ["\t".join([r.split("\t")[0]] + [str(float(x) * 1000) if i % 4 else x
                                                     for i, x in enumerate(r.split("\t")[1:])]) for r in rows],
     "millimetres"),
])
def test_bad_pathological_inputs(tmp_path, mutate, needle):
    p = tmp_path / "bad.csv"
    write_tsv(p, synthetic_walk(camera=False, frames=10))
    rows = p.read_text().splitlines()
    p.write_text("\n".join(mutate(rows)) + "\n")
    with pytest.raises(CaptureError) as e:
        read_pathological_tsv(p)
    assert str(p) in str(e.value) and needle in str(e.value)


def test_bad_warpgait_csv(tmp_path):
    p = tmp_path / "w.csv"
    write_warpgait_csv(synthetic_walk(frames=4), p)
    rows = p.read_text().splitlines()
    p.write_text("\n".join(rows[:3] + [rows[3].replace(",2,", ",7,", 1)] + rows[4:]))
    with pytest.raises(CaptureError, match="line 4: tracking states"):
        read_warpgait_csv(p)
    p.write_text("\n".join([rows[0], rows[2].replace("SpineMid_x", "spine_x")] + rows[3:]))
    with pytest.raises(CaptureError, match="line 2: bad header"):
        read_warpgait_csv(p)
    with pytest.raises(CaptureError, match="no such file"):
        read_capture(tmp_path / "missing.csv")
    (tmp_path / "one.csv").write_text(rows[0] + "\n" + rows[2] + "\n" + rows[3] + "\n")
    with pytest.raises(CaptureError, match="only 1 valid frame"):
        clean(read_capture(tmp_path / "one.csv"))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.text(alphabet="0123456789.-\tenaNx ,", max_size=60), min_size=1, max_size=8))
def test_reader_never_crashes_on_garbage(tmp_path_factory, rows):
    """Any text gives either a capture or a CaptureError naming the file — never another exception."""
    p = tmp_path_factory.mktemp("fuzz") / "garbage.csv"
    p.write_text("\n".join(rows))
    try:
        cap = read_capture(p)
        assert cap.num_frames >= 1
    except CaptureError as e:
        assert str(p) in str(e)


@settings(max_examples=25, deadline=None)
@given(st.integers(min_value=2, max_value=40), st.floats(min_value=-3, max_value=3, allow_nan=False))
def test_warpgait_csv_roundtrip_property(tmp_path_factory, frames, shift):
    cap = synthetic_walk(frames=frames)
    cap.positions += shift
    p = write_warpgait_csv(cap, tmp_path_factory.mktemp("rt") / "c.csv")
    np.testing.assert_allclose(read_warpgait_csv(p).positions, cap.positions, atol=1e-5)


def test_clean_fills_short_gaps_and_cuts_long_ones():
    cap = synthetic_walk(frames=120)
    cap.positions[20:23, INDEX["KneeLeft"]] = np.nan  # 0.1 s: filled
    cap.positions[60:100, INDEX["Head"]] = np.nan  # 1.3 s: cut
    out = clean(cap, dt=1 / 24)
    assert out.report["filled_joint_samples"] == 3
    assert out.report["kept"] == pytest.approx([0.0, 59 / 30])
    np.testing.assert_allclose(np.diff(out.time), 1 / 24)
    assert np.isfinite(out.positions).all()


@pytest.mark.parametrize("camera", [True, False])
def test_calibration_frames(camera):
    cap = clean(synthetic_walk(camera=camera))
    out, cal = calibrate(cap, height=1.72)
    assert cal.up_axis == ("+y" if camera else "+z")
    assert cal.forward_axis == ("-z" if camera else "+y")
    assert np.linalg.det(cal.rotation) == pytest.approx(1.0)
    assert out.joint("HipLeft")[:, 0].mean() > 0 > out.joint("HipRight")[:, 0].mean()  # X left
    b = out.joint("SpineBase")
    assert b[-1, 2] - b[0, 2] > 2.0 * cal.scale * 0.9  # walks along +Z
    assert abs(cal.scale * cal.measured_height - 1.72) < 1e-9  # scaled to the real height
    assert np.abs(0.5 * (out.joint("FootLeft")[0, [0, 2]] + out.joint("FootRight")[0, [0, 2]])).max() < 1e-9
    if camera:  # 180° about Y: camera +X (sensor's left) is the subject's right
        np.testing.assert_allclose(cal.rotation, np.diag([-1.0, 1.0, -1.0]), atol=0.02)


def test_calibration_removes_tilt():
    cap = clean(synthetic_walk(camera=False))
    a = np.radians(6.0)  # the sensor frame pitched 6° about X
    Rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    cap.positions = cap.positions @ Rx.T
    out, cal = calibrate(cap, 1.72)
    b = out.joint("SpineBase")
    assert abs(np.polyfit(b[:, 2], b[:, 1], 1)[0]) < 0.01  # the pelvis path is level again


@needs_data
def test_real_normal_gait_files():
    files = sorted(glob.glob(os.path.join(PATHOLOGICAL, "human1_normal*", "*.csv")))
    assert len(files) == 12
    for f in files:
        out, cal = calibrate(clean(read_capture(f)), height=1.70)
        assert cal.up_axis == "+z" and cal.forward_axis == "+y" and cal.tilt_deg < 8
        b = out.joint("SpineBase")
        assert 0.7 < (b[-1, 2] - b[0, 2]) / out.time[-1] < 1.3  # walks along +Z at a walking speed
        assert 1.55 < cal.measured_height < 1.85


@needs_data
def test_real_files_rows_dropped():
    total = sum(read_capture(f).report["rows_dropped"] for f in glob.glob(os.path.join(PATHOLOGICAL, "*", "*.csv")))
    assert total == 8  # the dataset README: 8 corrupt rows in 3 files


@needs_data
def test_real_normal_gait_converted_controllers_walk_the_capture():
    """Every normal-gait file: personal model (1.70 m, 65 kg) + converted controller walk the capture's duration."""
    from warpgait import Engine, SimOptions
    from warpgait.capture.personal import personal_model
    from warpgait.capture.stance import detect_stance
    from warpgait.convert import convert
    from warpgait.gait import walk_summary

    files = sorted(glob.glob(os.path.join(PATHOLOGICAL, "human1_normal*", "*.csv")))
    for k, f in enumerate(files):
        calibrated, _ = calibrate(clean(read_capture(f)), height=1.70)
        model, seg = personal_model(calibrated, 1.70, 65.0)
        assert 0.3 < seg["thigh"]["length"] < 0.5 and 0.3 < seg["shank"]["length"] < 0.5
        # the walk calibration (~40 s a file) and 4 tracking iterations on the first file only, 2 on the others:
        # bench/kinect_pathological.py runs the defaults on all
        controller, q0, v0, report = convert(calibrated, model, detect_stance(calibrated), iterations=4 if k == 0 else 2,
                                             calibration_generations=20 if k == 0 else 0)
        eng = Engine(model, SimOptions(), controller=controller)
        eng.reset(q0, v0)
        eng.set_controller_state(stance=report["start_stance"], phase=0.0)
        s = walk_summary(eng.simulate(calibrated.time[-1]))
        assert not s["terminated"], f"{os.path.basename(f)}: {s['termination_reason']} at {s['termination_time_s']}"


DEEPMIMIC = os.path.join(SHARED_DATA, "deepmimic-walk", "humanoid3d_walk.txt")


@pytest.mark.skipif(not os.path.exists(DEEPMIMIC), reason="shared/data/deepmimic-walk absent")
def test_deepmimic_walk():
    from warpgait.capture.readers import read_deepmimic
    from warpgait.capture.stance import detect_stance

    assert read_capture(DEEPMIMIC).num_frames == 39
    out, cal = calibrate(clean(read_deepmimic(DEEPMIMIC, cycles=4)), height=1.70)
    assert cal.up_axis == "+y" and cal.forward_axis == "+x"  # DeepMimic: Y up, walking along +X
    assert out.joint("HipLeft")[:, 0].mean() > 0  # +Z (the character's right) became −X
    stance = detect_stance(out)
    assert 0.4 < stance["left"].mean() < 0.8 and 0.4 < stance["right"].mean() < 0.8
    assert (stance["left"] | stance["right"]).mean() > 0.95  # walking: always a foot on the ground
