"""Several sensors, one walk (warpgait.capture.fusion): registration, fusion, bad input, the real dataset."""

from __future__ import annotations

import contextlib
import io
import json
import os

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from warpgait.capture.fusion import fuse_captures, read_and_fuse
from warpgait.capture.noise import measured_noise
from warpgait.capture.readers import write_warpgait_csv
from warpgait.capture.recording import Capture, CaptureError
from warpgait.capture.synthetic import synthetic_kinect

from conftest import SHARED_DATA

#: the virtual sensors' stretches of the 8 s walk [s]: 0–1 overlap 2.5 s, 1–2 1.5 s, 2–3 2.5 s (1–3 0.5 s)
WINDOWS = ((0.0, 4.0), (1.5, 6.0), (4.5, 8.0), (5.5, 8.0))


def _sensors(simulated, seed: int = 3, windows=WINDOWS, noise: float = 0.015):
    """Virtual Kinects watching stretches of the canonical walk: each its own synthetic Kinect capture
    (independent noise and tracking bursts, same 30 Hz frame times) cut to its window and moved into its own
    frame x_k = R_k·x_cam + t_k (a yaw up to ±86° and tilts of ~9°, the origin within 1 m of the sensor's
    stretch of the walk, as a sensor's own frame is). Returns (captures, [(R, t) camera → sensor k])."""
    model, rec = simulated
    rng = np.random.default_rng(seed)
    caps, truth = [], []
    for k, (a, b) in enumerate(windows):
        c = synthetic_kinect(model, rec.time[0], rec.body_pos[0], rec.body_quat[0], noise=noise, seed=100 * seed + k)
        c = c.subset(np.nonzero((c.time >= a - 1e-9) & (c.time <= b + 1e-9))[0])
        centre = np.nanmean(c.positions.reshape(-1, 3), axis=0)
        R = np.eye(3) if k == 0 else Rotation.from_rotvec(rng.normal(size=3) * 0.15
                                                           + [0.0, rng.uniform(-1.5, 1.5), 0.0]).as_matrix()
        t = np.zeros(3) if k == 0 else -R @ centre + rng.uniform(-1.0, 1.0, 3)
        caps.append(Capture(c.time, c.positions @ R.T + t, c.tracking, c.frame, source=f"sensor{k}.csv",
                            report=dict(c.report)))
        truth.append((R, t))
    return caps, truth


def _window(cap: Capture, a: float, b: float) -> Capture:
    return cap.subset(np.nonzero((cap.time >= a - 1e-9) & (cap.time <= b + 1e-9))[0])


@pytest.mark.parametrize("level", [True, False])
def test_fusion_recovers_the_sensor_frames_and_lowers_the_noise(simulated, level):
    """Rotation error < 1° and translation error < 2 cm for every sensor (chained through up to two pairs), with
    the pair fits turning about the views' common vertical (the default) and with full 6-DOF fits;
    inside the two-view overlap of sensors 0 and 1 the fused noise is the inverse-variance prediction
    1/√(1/σ0² + 1/σ1²) (≈ σ/√2 for these equal views).

    Tolerance of the noise check: the estimator reads each landmark's level from the ~1.2·60 DCT coefficients
    above 6 Hz of the 2 s window; over seeds 0–7 the median over landmarks of fused/predicted was 0.90–1.05
    (SD 0.04) and fused/single view 0.64–0.74 (prediction 0.707), so ±15 % of the prediction (≈ 3.5 SD) and
    "below 0.8 of either view" hold without flaking and still fail a fusion that does not average (ratio 1)."""
    caps, truth = _sensors(simulated)
    fused, rep = fuse_captures(caps, level=level)
    assert rep.leveled == level and all(("vertical" in inp) == level for inp in rep.inputs)
    for k, inp in enumerate(rep.inputs):
        R, t = truth[k]
        R_true, t_true = R.T, -R.T @ t  # sensor k → sensor 0 (= camera) frame
        R_fit = np.array(inp["transform"]["rotation"])
        t_fit = np.array(inp["transform"]["translation_m"])
        angle = np.degrees(Rotation.from_matrix(R_fit @ R_true.T).magnitude())
        print(f"sensor {k} via {inp['registered_via']}: rotation error {angle:.3f}°, translation error "
              f"{np.linalg.norm(t_fit - t_true) * 100:.2f} cm")
        assert angle < 1.0, k
        assert np.linalg.norm(t_fit - t_true) < 0.02, k
    for pr in rep.pairs:
        print(pr["index"], f"overlap {pr['overlap_s']:.2f} s, residual {pr['residual_before_m']:.3f} → "
              f"{pr['residual_after_m']:.4f} m")
        # after: the two views' independent noise only (√2·√3·σ ≈ 3.7 cm RMS 3-D, more at the feet)
        assert pr["residual_after_m"] < 0.06 < pr["residual_before_m"]
    assert abs(rep.duration_s - 8.0) < 0.05 and rep.frames == 241
    assert fused.frame == caps[0].frame and fused.num_frames == 241
    # noise inside the 0–1 overlap (away from the taper), each view in the first sensor's frame
    a, b = 1.5 + 0.25, 4.0 - 0.25
    R1, t1 = np.array(rep.inputs[1]["transform"]["rotation"]), np.array(rep.inputs[1]["transform"]["translation_m"])
    c1 = caps[1]
    s0 = measured_noise(_window(caps[0], a, b))
    s1 = measured_noise(_window(Capture(c1.time, c1.positions @ R1.T + t1, c1.tracking, c1.frame), a, b))
    sf = measured_noise(_window(fused, a, b))
    predicted = 1.0 / np.sqrt(1.0 / s0 ** 2 + 1.0 / s1 ** 2)
    ratio = float(np.median(sf / predicted))
    print(f"overlap noise: view 0 {np.median(s0) * 100:.2f} cm, view 1 {np.median(s1) * 100:.2f} cm, fused "
          f"{np.median(sf) * 100:.2f} cm; fused/predicted {ratio:.3f}, fused/view {np.median(sf / s0):.3f}, "
          f"{np.median(sf / s1):.3f}")
    assert 0.85 < ratio < 1.15
    assert np.median(sf / s0) < 0.8 and np.median(sf / s1) < 0.8
    # the report says the same
    d = rep.to_dict()
    json.dumps(d)
    pair01 = next(p for p in d["pairs"] if p["index"] == [0, 1])
    assert pair01["noise_in_overlap_m"]["fused"] < 0.8 * min(pair01["noise_in_overlap_m"]["first"],
                                                             pair01["noise_in_overlap_m"]["second"])
    assert d["noise_after_median_m"] < min(d["noise_before_median_m"])


def test_a_fit_about_an_axis_turns_about_it_alone():
    """robust_rigid_fit(axis=n): points b turned about n by 40° and shifted, plus 1 cm noise and 10 % gross
    outliers, are mapped back within 0.3° and 5 mm; the rotation found is one about n (n fixed by it), also when the
    true map tilts a little away from n (the fit then takes the best turn about n)."""
    from warpgait.capture.fusion import robust_rigid_fit

    rng = np.random.default_rng(0)
    n = np.array([0.1, 0.98, -0.17])
    n /= np.linalg.norm(n)
    b = rng.normal(size=(400, 3)) * [0.3, 0.8, 1.5]
    R_true = Rotation.from_rotvec(np.radians(40.0) * n).as_matrix()
    t_true = np.array([1.0, -0.2, 3.0])
    a = b @ R_true.T + t_true + rng.normal(scale=0.01, size=b.shape)
    a[:40] += rng.normal(scale=0.5, size=(40, 3))
    R, t, rho = robust_rigid_fit(a, b, np.ones(len(a)), axis=n)
    assert np.degrees(Rotation.from_matrix(R @ R_true.T).magnitude()) < 0.3
    assert np.linalg.norm(t - t_true) < 0.005 and rho[:40].mean() < 0.2
    np.testing.assert_allclose(R @ n, n, atol=1e-12)
    tilted = Rotation.from_rotvec(np.radians(2.0) * np.cross(n, [1.0, 0.0, 0.0])).as_matrix() @ R_true
    R2, _, _ = robust_rigid_fit(b @ tilted.T, b, np.ones(len(b)), axis=n)
    np.testing.assert_allclose(R2 @ n, n, atol=1e-12)


def test_fusion_resists_a_mistracked_leg(simulated):
    """A second view whose left leg is mis-tracked (left/right swapped, a common Kinect failure) for a third of
    the overlap: the robust fit still recovers the frame (the plain weighted fit would be pulled)."""
    caps, truth = _sensors(simulated, windows=WINDOWS[:2])
    c = caps[1]
    P = c.positions.copy()
    idx = [c.joint_names.index(n) for n in ("HipLeft", "KneeLeft", "AnkleLeft", "FootLeft")]
    sw = [c.joint_names.index(n) for n in ("HipRight", "KneeRight", "AnkleRight", "FootRight")]
    f = slice(10, 30)
    P[f, idx], P[f, sw] = c.positions[f, sw], c.positions[f, idx]
    caps[1] = Capture(c.time, P, c.tracking, c.frame, source=c.source)
    _, rep = fuse_captures(caps)
    R, t = truth[1]
    angle = np.degrees(Rotation.from_matrix(np.array(rep.inputs[1]["transform"]["rotation"]) @ R).magnitude())
    assert angle < 1.0
    assert rep.pairs[0]["inlier_fraction"] < 0.99


# ---- bad input: one clear line naming the file ------------------------------------------------------------

def _shifted(cap: Capture, dt: float, source: str) -> Capture:
    return Capture(cap.time + dt, cap.positions, cap.tracking, cap.frame, source=source)


def test_single_capture_passes_through(simulated):
    caps, _ = _sensors(simulated, windows=WINDOWS[:1])
    fused, rep = fuse_captures(caps)
    assert fused is caps[0] and rep.pairs == [] and len(rep.inputs) == 1


def test_no_shared_clock_names_the_file(simulated):
    caps, _ = _sensors(simulated, windows=WINDOWS[:2])
    caps[1] = _shifted(caps[1], 100.0, "later.csv")
    with pytest.raises(CaptureError, match=r"^later\.csv: its times .* neither overlap nor continue"):
        fuse_captures(caps)


def test_a_minute_clock_wrap_inside_one_file_and_before_another(simulated):
    """The pathological-gait files count seconds within the minute: a file that starts at 57 s comes out of its
    reader continued past 60 s (57 … 61 s), one that starts after the wrap reads 1.5 … 5 s. The set is unwrapped
    together (human1_steppage2: sensors 1–2 start at 59.8 s, sensors 3–6 after the wrap) and fuses into one 8 s
    walk; before, it was refused as "not on the same clock"."""
    caps, _ = _sensors(simulated, windows=WINDOWS[:3])
    t0 = 57.0
    times = [caps[0].time + t0, caps[1].time + t0, np.mod(caps[2].time + t0, 60.0)]
    assert times[0][-1] > 60.0 and times[2][0] < 5.0
    caps = [Capture(t, c.positions, c.tracking, c.frame, source=c.source, report={"format": "pathological-tsv"})
            for c, t in zip(caps, times)]
    fused, rep = fuse_captures(caps)
    assert abs(rep.duration_s - 8.0) < 0.05
    assert [i["clock_unwrapped"] for i in rep.inputs] == [False, False, True]
    assert rep.inputs[2]["time_s"][0] > 61.0


def test_a_file_of_another_walk_names_the_file(simulated):
    caps, _ = _sensors(simulated, windows=WINDOWS[:3])
    caps.append(_shifted(caps[1], 30.0, "other_walk.csv"))  # another walk: its own clock, 30 s later
    with pytest.raises(CaptureError, match=r"^other_walk\.csv: its times"):
        fuse_captures(caps)
    # a walk the other way at overlapping times: no rigid map makes the frames agree (median landmark distance
    # ≈ 0.35 m after registration > max_residual 0.25 m; the 12 real walks' pairs: 0.03–0.14 m). A walk merely
    # shifted in time by a fraction of a step is NOT caught: 0.06–0.08 m, the level of real views' disagreement.
    other, _ = _sensors(simulated, seed=5, windows=((0.0, 4.0),))
    back = Capture(other[0].time, other[0].positions[::-1], other[0].tracking[::-1], other[0].frame, source="x.csv")
    with pytest.raises(CaptureError, match=r"^x\.csv: does not match sensor0\.csv where they overlap"):
        fuse_captures([caps[0], back])


def test_a_sensor_with_no_person_names_the_file(simulated):
    caps, _ = _sensors(simulated, windows=WINDOWS[:2])
    c = caps[1]
    caps[1] = Capture(c.time, np.full_like(c.positions, np.nan), np.zeros_like(c.tracking), c.frame,
                      source="empty.csv")
    with pytest.raises(CaptureError, match=r"^empty\.csv: no person in it"):
        fuse_captures(caps)


def test_a_capture_that_overlaps_nothing_cannot_be_registered(simulated):
    caps, _ = _sensors(simulated, windows=((0.0, 3.0), (3.1, 6.0)))  # abut: one clock, no overlap
    with pytest.raises(CaptureError, match=r"^sensor1\.csv: overlaps no other capture .* registered=True"):
        fuse_captures(caps)
    same_frame = [caps[0], Capture(caps[1].time, caps[1].positions, caps[1].tracking, caps[1].frame, source="s1")]
    fused, rep = fuse_captures(same_frame, registered=True)  # the caller says the frames agree
    assert rep.registered and rep.pairs == [] and abs(rep.duration_s - 6.0) < 0.05


def _cli(argv):
    from warpgait.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = main(argv)
        except SystemExit as e:
            rc = e.code
    return rc, [ln for ln in err.getvalue().splitlines() if ln.strip()]


def test_cli_errors_are_one_line_naming_the_file(simulated, tmp_path):
    caps, _ = _sensors(simulated, windows=WINDOWS[:2])
    a = write_warpgait_csv(caps[0], tmp_path / "a.csv")
    # (10 s later: the warpgait CSV reader refuses times above 20 s as out-of-range coordinates)
    b = write_warpgait_csv(_shifted(caps[1], 10.0, "b"), tmp_path / "b.csv")
    empty = Capture(caps[1].time, np.full_like(caps[1].positions, np.nan), np.zeros_like(caps[1].tracking),
                    caps[1].frame)
    e = write_warpgait_csv(empty, tmp_path / "empty.csv")
    cases = [(["capture", str(a), str(b), "--height", "1.75", "--mass", "70"], f"{b}: its times"),
             (["capture", f"{a},{e}", "--height", "1.75", "--mass", "70"], f"{e}: no person in it"),
             (["optimize", f"{a},{b}", str(a), "--height", "1.75", "--mass", "70"], f"{b}: its times"),
             (["optimize", f"{a},{tmp_path / 'nope.csv'}", str(a), "--height", "1.75", "--mass", "70"],
              "capture file not found: " + str(tmp_path / "nope.csv"))]
    for argv, needle in cases:
        rc, lines = _cli(argv + ["--out", str(tmp_path / "run")])
        assert rc == 2 and len(lines) == 1 and needle in lines[0], (argv, lines)


def test_read_and_fuse_one_path_is_the_reader(simulated, tmp_path):
    caps, _ = _sensors(simulated, windows=WINDOWS[:1])
    p = write_warpgait_csv(caps[0], tmp_path / "a.csv")
    cap, rep = read_and_fuse([p])
    assert rep is None and cap.num_frames == caps[0].num_frames


# ---- the real dataset ----------------------------------------------------------------------------------------

DATASET = os.path.join(SHARED_DATA, "kinect2-pathological")


@pytest.mark.skipif(not os.path.isdir(os.path.join(DATASET, "human1_normal1")),
                    reason="shared/data/kinect2-pathological is not here")
def test_the_six_sensors_of_a_real_walk():
    """human1_normal1's six Kinects → one capture of ≈ 6.5 s; every overlapping pair's residual reported and
    smaller after registration than before."""
    paths = [os.path.join(DATASET, "human1_normal1", f"human1_normal1_SkeletonData{k}.csv") for k in range(1, 7)]
    fused, rep = read_and_fuse(paths)
    d = rep.to_dict()
    print(json.dumps({"duration_s": d["duration_s"], "frames": d["frames"],
                      "pairs": [(p["index"], round(p["residual_before_m"], 3), round(p["residual_after_m"], 3))
                                for p in d["pairs"]]}))
    assert 5.5 < d["duration_s"] < 7.5 and fused.num_frames == d["frames"]
    assert len(d["pairs"]) >= 5 and sum(p["in_chain"] for p in d["pairs"]) == 5  # a spanning tree of 6
    for p in d["pairs"]:
        assert p["residual_after_m"] < p["residual_before_m"], p["index"]
        assert p["residual_after_m"] < 0.2
    # frames 1 and 3 differ by ~1.6 m along the walkway; after registration their views agree
    p13 = next(p for p in d["pairs"] if p["index"] == [0, 2])
    assert p13["residual_before_m"] > 1.0
    assert np.isfinite(fused.positions).all(axis=2).mean() > 0.95


# ---- how closely the sensors agree on the joint angles ---------------------------------------------------------

AGREEMENT_WINDOWS = ((0.0, 5.0), (1.0, 6.0), (3.5, 8.0))  # overlaps 4.0, 1.5, 2.5 s


def _agreement_against_truth(simulated, noise: float, seed: int = 4):
    """(view_agreement of the virtual sensors' reference angles, {pair: {joint: √(e_a² + e_b²)}} with e the RMS
    error of each view's angles against the generating walk over the pair's overlap)."""
    from warpgait.capture.agreement import interpolate_qpos, joint_rms, view_agreement
    from warpgait.prepare import sensor_angles

    model, rec = simulated
    caps, _ = _sensors(simulated, seed=seed, windows=AGREEMENT_WINDOWS, noise=noise)
    angles, left_out = sensor_angles(caps, model, 1.75, 1 / 24)
    assert not left_out
    m = model.in_dfs_order()
    agreement = view_agreement(m, angles)
    views = {n: (t, q) for n, t, q in angles}
    predicted = {}
    for p in agreement["pairs"]:
        (ta, qa), (tb, qb) = views[p["views"][0]], views[p["views"][1]]
        sel = (ta >= max(ta[0], tb[0])) & (ta <= min(ta[-1], tb[-1]))
        truth = rec.qpos[0, np.clip(np.round(ta[sel] * 120).astype(int), 0, rec.num_frames - 1)]
        ea, eb = joint_rms(m, qa[sel], truth), joint_rms(m, interpolate_qpos(m, tb, qb, ta[sel]), truth)
        predicted[tuple(p["views"])] = {j: float(np.hypot(ea[j], eb[j])) for j in ea}
    return agreement, predicted


def test_two_sensors_angles_differ_by_their_independent_errors(simulated):
    """Three virtual Kinects of the canonical walk (own frames, independent noise): every overlapping pair is
    compared over its overlap; the RMS difference of two views' angles never exceeds what their errors against the
    true walk allow (√(e_a² + e_b²), +15 %: the difference cancels what both share, so / √2 is a lower bound on a
    view's error) and, for hips and knees, carries most of it (median ratio ≥ 0.6; measured over seeds 3–5 at 1.5
    and 3 cm: 0.7–0.95 per pair; the ankles' error is mostly shared, the filter's attenuation of the pitch, their
    ratio 0.1–0.8); doubling the noise raises the hips' and knees' single-view estimate."""
    low, pred_low = _agreement_against_truth(simulated, 0.015)
    high, pred_high = _agreement_against_truth(simulated, 0.03)
    for agreement, predicted in ((low, pred_low), (high, pred_high)):
        overlaps = sorted(round(p["overlap_s"], 1) for p in agreement["pairs"])
        assert overlaps == [1.5, 2.5, 4.0], overlaps
        ratios = []
        for p in agreement["pairs"]:
            pred = predicted[tuple(p["views"])]
            for j, d in p["rms_difference_rad"].items():
                assert d <= 1.15 * pred[j], (p["views"], j, d, pred[j])
                if not j.startswith("ankle"):
                    ratios.append(d / pred[j])
        assert np.median(ratios) >= 0.6, ratios
        sv = agreement["single_view_error_rad"]
        assert set(sv) == {"hip", "knee", "ankle"}
        assert sv["hip"] == pytest.approx(agreement["median_rms_difference_rad"]["hip"] / np.sqrt(2))
    for j in ("hip", "knee"):
        assert high["single_view_error_rad"][j] > 1.2 * low["single_view_error_rad"][j], j


def test_a_sensor_too_short_to_calibrate_is_left_out_by_name(simulated):
    from warpgait.prepare import sensor_agreement

    model, _ = simulated
    caps, _ = _sensors(simulated, windows=((0.0, 4.0), (1.5, 6.0), (6.0, 6.3)))
    out = sensor_agreement(caps, model, 1.75, 1 / 24)
    assert list(out["views_left_out"]) == ["sensor2.csv"] and "0.5 s" in out["views_left_out"]["sensor2.csv"]
    assert [p["views"] for p in out["pairs"]] == [["sensor0.csv", "sensor1.csv"]]


def test_prepared_fused_capture_reports_the_sensors_agreement(simulated, tmp_path):
    """`warpgait capture A,B` / `optimize` read several files through prepare_capture: its fusion report (summary.json
    → fusion) carries the views' joint-angle agreement, JSON-able."""
    from warpgait.prepare import prepare_capture

    caps, _ = _sensors(simulated, windows=WINDOWS[:2])
    paths = [write_warpgait_csv(c, tmp_path / f"s{k}.csv") for k, c in enumerate(caps)]
    prepared = prepare_capture([str(p) for p in paths], 1.75, 70.0)
    agreement = json.loads(json.dumps(prepared.fusion))["joint_angle_agreement"]
    assert [len(p["views"]) for p in agreement["pairs"]] == [2] and agreement["pairs"][0]["overlap_s"] > 2.0
    assert 0.0 < agreement["single_view_error_rad"]["hip"] < 0.3 and agreement["views_left_out"] == {}


def _view_floor_heights(caps, rep, up=(0.0, 0.0, 1.0)) -> list:
    """Per view of a fusion: the 10th percentile of its foot landmarks' heights along ``up`` of the fused (= the
    first view's) frame where they are nearly still (< 0.3 m/s: the stance foot) [m]. The pathological-gait files'
    frames are floor-aligned, Z up (their README)."""
    up = np.asarray(up)
    feet = [i for i, n in enumerate(caps[0].joint_names) if n.startswith(("Foot", "Ankle"))]
    out = []
    for c, inp in zip(caps, rep.inputs):
        R, t = np.array(inp["transform"]["rotation"]), np.array(inp["transform"]["translation_m"])
        P = c.positions[:, feet]
        speed = np.linalg.norm(np.gradient(P, c.time, axis=0), axis=-1)
        still = (speed < 0.3) & np.isfinite(P[..., 0])
        out.append(float(np.percentile((P[still] @ R.T + t) @ up, 10)))
    return out


@pytest.mark.skipif(not os.path.isdir(os.path.join(DATASET, "human1_antalgic2")),
                    reason="shared/data/kinect2-pathological is not here")
def test_the_fused_walkway_floor_is_level():
    """human1_antalgic2's six Kinects: full 6-DOF pair fits tilt sensors 3–6 by ~9° against 1–2 (their one-second
    overlaps at the sensors' far edges pin the pitch down poorly), so the fused floor falls ~0.5 m along the walkway
    and stance detection finds 4 steps in 7.4 s where every single file finds 2–6 in ~3 s. Turning about the common
    vertical only, the views' floors lie within 6 cm of one another (4 cm; each raw file's own floor-aligned frame
    puts them within 1.6 cm) and the fused walk has ≥ 10 steps (12)."""
    from warpgait.capture.fusion import on_common_clock
    from warpgait.capture.readers import read_capture
    from warpgait.convert import steps_from_stance
    from warpgait.prepare import prepare_capture

    paths = [os.path.join(DATASET, "human1_antalgic2", f"human1_antalgic2_SkeletonData{k}.csv") for k in range(1, 7)]
    caps, _ = on_common_clock([read_capture(p) for p in paths])
    floors = {}
    for level in (True, False):
        _, rep = fuse_captures(caps, level=level)
        floors[level] = _view_floor_heights(caps, rep)
        print("leveled" if level else "6-DOF", [round(h, 3) for h in floors[level]])
    assert np.ptp(floors[True]) < 0.06 < 0.3 < np.ptp(floors[False])
    prepared = prepare_capture(paths, 1.70, 65.0)
    assert prepared.fusion["leveled"]
    assert len(steps_from_stance(prepared.calibrated.time, prepared.stance)) >= 10
