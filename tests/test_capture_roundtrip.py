"""Round trip: canonical walk simulated → synthetic Kinect (CSV) → read → clean → calibrate → personal model."""

import numpy as np
import pytest

from warpgait.capture.calibrate import calibrate
from warpgait.capture.clean import clean
from warpgait.capture.personal import personal_model
from warpgait.capture.readers import read_capture, write_warpgait_csv
from warpgait.capture.synthetic import synthetic_kinect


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


@pytest.mark.parametrize("noise", [0.0, 0.015])
def test_stance_detection_matches_the_simulation(simulated, noise):
    from warpgait.capture.stance import detect_stance

    model, rec = simulated
    cap = synthetic_kinect(model, rec.time[0], rec.body_pos[0], rec.body_quat[0], noise=noise, seed=5)
    calibrated, _ = calibrate(clean(cap), height=1.75)
    stance = detect_stance(calibrated)
    # truth: the simulation's foot contact at the capture's frames
    t = calibrated.time + (cap.time[0] - rec.time[0, 0])
    idx = np.clip(np.round(t * 120).astype(int), 0, rec.num_frames - 1)
    truth = rec.foot_contact[0][idx]  # (F, 2): contact bodies in index order: foot_l, foot_r
    agree = np.mean([(stance["left"] == truth[:, 0]).mean(), (stance["right"] == truth[:, 1]).mean()])
    print(f"noise {noise}: stance right on {agree * 100:.1f} % of frames")
    assert agree >= 0.95


def test_joint_rotations_noise_free(simulated):
    """Capture → joint rotations (segment-wise estimate refined by whole-skeleton IK, unfiltered) within 1° RMS
    for every joint the Kinect landmarks determine; a foot's inversion (about its long axis) is not seen by the
    two foot landmarks and is excluded. The whole pipeline (noise-adaptive filter and 2 Hz low-pass) too."""
    from warpgait.capture.motion import capture_qpos

    model, rec = simulated
    cap = synthetic_kinect(model, rec.time[0], rec.body_pos[0], rec.body_quat[0], noise=0.0, seed=3)
    calibrated, _ = calibrate(clean(cap), height=1.75)
    personal, _ = personal_model(calibrated, 1.75, 70.0)
    q = capture_qpos(calibrated, personal, cutoff=None, denoise=False)
    idx = np.clip(np.round(calibrated.time * 120).astype(int), 0, rec.num_frames - 1)
    truth = rec.qpos[0, idx]
    qs = model.q_starts()
    for name in ("trunk", "head", "upper_arm_l", "upper_arm_r", "thigh_l", "thigh_r"):
        i = model.index(name)
        d = 2 * np.degrees(np.arccos(np.clip(np.abs(np.sum(q[:, qs[i]:qs[i] + 4] * truth[:, qs[i]:qs[i] + 4], 1)), 0, 1)))
        assert np.sqrt(np.mean(d ** 2)) < 1.0, name
    for name in ("forearm_l", "forearm_r", "shank_l", "shank_r", "hand_l", "hand_r", "foot_l", "foot_r"):
        i = model.index(name)
        n = 1 if name.startswith("foot") else model.bodies[i].joint.nv  # the ankle's first axis (pitch)
        err = np.degrees(q[:, qs[i]:qs[i] + n] - truth[:, qs[i]:qs[i] + n])
        assert np.sqrt(np.mean(err ** 2)) < 1.0, name
    # the root follows the pelvis height (the horizontal frame differs by the trajectory-line heading)
    np.testing.assert_allclose(q[:, 1], truth[:, 1], atol=0.02)
    filtered = _joint_angle_errors(model, rec, 0.0, 3)
    worst = max(filtered.items(), key=lambda kv: np.mean(kv[1] ** 2))
    assert np.degrees(np.sqrt(np.mean(worst[1] ** 2))) < 1.0, worst[0]


def _joint_angle_errors(model, rec, noise, seed, denoise=True):
    """Per joint component: (F,) errors [rad] of the capture pipeline's joint angles against the simulation's,
    both through the pipeline's 2 Hz low-pass. Ball joints: rotation-vector components of the error in the joint
    frame (X left, Y up, Z forward; the arms' long axis is X, the legs' and trunk's Y)."""
    from scipy.spatial.transform import Rotation

    from warpgait.capture.motion import capture_qpos, lowpass, lowpass_quaternions

    cap = synthetic_kinect(model, rec.time[0], rec.body_pos[0], rec.body_quat[0], noise=noise, seed=seed)
    calibrated, _ = calibrate(clean(cap), height=1.75)
    personal, _ = personal_model(calibrated, 1.75, 70.0)
    q = capture_qpos(calibrated, personal, cutoff=2.0, denoise=denoise)
    fs = 1.0 / float(np.median(np.diff(calibrated.time)))
    t = calibrated.time + calibrated.report["kept"][0]
    truth = rec.qpos[0, np.clip(np.round(t * 120).astype(int), 0, rec.num_frames - 1)]
    qs = model.q_starts()
    out = {}
    for i, b in enumerate(model.bodies):
        j = b.joint
        if j.type == "free":
            continue
        if j.type == "ball":
            tq = lowpass_quaternions(truth[:, qs[i]:qs[i] + 4], fs, 2.0)
            err = (Rotation.from_quat(tq[:, [1, 2, 3, 0]]).inv()
                   * Rotation.from_quat(q[:, qs[i]:qs[i] + 4][:, [1, 2, 3, 0]])).as_rotvec()
        else:
            # a foot's inversion (the ankle's second axis) is not seen by the two foot landmarks: held at zero
            n = 1 if b.name.startswith("foot") else j.nv
            err = q[:, qs[i]:qs[i] + n] - lowpass(truth[:, qs[i]:qs[i] + n], fs, 2.0)
        for k in range(err.shape[1]):
            out[(b.name, k)] = err[:, k]
    return out


def test_joint_rotations_with_noise(simulated):
    """1.5 cm noise (3 cm at ankles and feet), two captures: every joint-angle component the landmarks determine
    within 3° RMS over both (issue 4). The noise-limited per-frame estimate scatters far more (σ·√2/L per frame
    for a segment of length L: ±15° for a slightly bent arm's twist); the noise-adaptive filter
    (warpgait.capture.denoise) is what brings it there, so it is also checked to matter."""
    errors = [_joint_angle_errors(*simulated, 0.015, seed) for seed in (3, 4)]
    rms = {key: float(np.degrees(np.sqrt(np.mean(np.concatenate([e[key] for e in errors]) ** 2)))) for key in errors[0]}
    for key, v in sorted(rms.items(), key=lambda kv: -kv[1])[:8]:
        print(key, round(v, 2))
    assert len(rms) == 28  # 6 ball joints × 3, 2 hinges, 2 wrists × 2, 2 ankles (pitch)
    assert max(rms.values()) <= 3.0, max(rms.items(), key=lambda kv: kv[1])
    overall = np.degrees(np.sqrt(np.mean(np.concatenate([np.concatenate(list(e.values())) for e in errors]) ** 2)))
    assert overall <= 2.0, overall
    plain = _joint_angle_errors(*simulated, 0.015, 3, denoise=False)
    assert max(np.degrees(np.sqrt(np.mean(v ** 2))) for v in plain.values()) > 5.0  # without it: 7° (arm twist)


def test_converted_controller_walks_the_round_trip_capture(tmp_path, simulated):
    """The capture's controller walks the personal model for the capture's duration and 10 s beyond."""
    import json
    import subprocess
    import sys

    model, rec = simulated
    cap = synthetic_kinect(model, rec.time[0], rec.body_pos[0], rec.body_quat[0], noise=0.015, seed=3)
    path = write_warpgait_csv(cap, tmp_path / "walk.csv")
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "warpgait.cli", "capture", str(path), "--height", "1.75", "--mass", "70",
                        "--out", str(out)], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    assert "rad (standing still in the best single pose: " in r.stdout, r.stdout
    s = json.loads((out / "summary.json").read_text())
    assert s["frame_detected"]["up_axis"] == "+y" and s["steps_found"] >= 10
    assert not s["simulation"]["terminated"]
    assert s["simulation"]["duration_s"] >= cap.time[-1] + 10.0 - 0.1
    track = s["conversion"]["tracking"]
    assert track[-1]["rms_angle_error_rad"] <= track[0]["rms_angle_error_rad"]
    for key in ("joints", "joints_vs_captured_usda", "joints_vs_segments_lowpass", "joints_step_aligned"):
        joints = s["tracking_rms_rad"][key]
        assert set(joints) == {"hip_l", "hip_r", "knee_l", "knee_r", "ankle_l", "ankle_r"}
        assert all(0.0 <= v < 1.0 for v in joints.values()), joints
    assert 0.5 < s["tracking_rms_rad"]["step_time_ratio"] < 2.0  # its own walk's cadence, converted
    by_angle = s["tracking_rms_rad"]["by_angle"]
    assert set(by_angle["hip_l"]) == {"flexion", "adduction", "rotation"} and set(by_angle["knee_r"]) == {"flexion"}
    assert set(by_angle["ankle_l"]) == {"flexion", "inversion"}
    assert all(0.0 <= v < 1.0 for a in by_angle.values() for v in a.values()), by_angle
    # a hinge has one angle: the same number both ways
    assert abs(by_angle["knee_r"]["flexion"] - s["tracking_rms_rad"]["joints"]["knee_r"]) < 1e-12
    bias = s["tracking_rms_rad"]["bias_by_angle"]  # each angle's offset: never more than its RMS
    assert {j: set(a) for j, a in bias.items()} == {j: set(a) for j, a in by_angle.items()}
    assert all(abs(bias[j][n]) <= by_angle[j][n] + 1e-12 for j in bias for n in bias[j]), (bias, by_angle)
    # the still-pose baseline over the same frames; step by step, this walk (warpgait's own gait, converted)
    # beats it
    still = s["tracking_rms_rad"]["joints_still_pose"]
    assert set(still) == set(s["tracking_rms_rad"]["joints"]) and all(0.0 < v < 1.0 for v in still.values())
    aligned = s["tracking_rms_rad"]["joints_step_aligned"]
    assert np.mean(list(aligned.values())) < np.mean(list(still.values())), (aligned, still)
    # synthetic Kinect puts the Foot landmark where the tables do: kept
    assert s["foot_landmark"]["used"] is False and s["foot_landmark"]["frames"] > 20
    assert s["conversion"]["calibration"]["verified"] and not s["conversion"]["rescued"]
    for f in ("model.json", "model.usda", "model.osim", "controller.json", "captured.usda", "simulated.usda",
              "captured.mot", "simulated.mot", "compare.usda", "compare.gif"):
        assert (out / f).stat().st_size > 0


def test_capture_cli_bad_input_one_line(tmp_path):
    import subprocess
    import sys

    bad = tmp_path / "bad.csv"
    bad.write_text("1.0\t2.0\n")
    r = subprocess.run([sys.executable, "-m", "warpgait.cli", "capture", str(bad), "--height", "1.7", "--mass", "65",
                        "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert str(bad) in r.stderr and "line 1" in r.stderr


def test_tracking_reference_is_the_estimate_closest_to_the_true_angles(simulated):
    """A conversion's tracking is measured against the capture's joint angles by IK and the noise-adaptive filter
    without the fixed 2 Hz low-pass (convert.TRACKING_REFERENCE): of the pipeline's estimates it is the closest to
    the true hip, knee and ankle angles, noise-free and with 1.5 cm noise, while the segment-wise 2 Hz angles the
    walk calibration aims at are ~0.1 rad off the truth even noise-free (the filter takes out real motion)."""
    from warpgait.capture.motion import capture_qpos
    from warpgait.capture.agreement import TRACKED_JOINTS, joint_angle_error

    model, rec = simulated
    qs = model.q_starts()
    for noise in (0.0, 0.015):
        cap = synthetic_kinect(model, rec.time[0], rec.body_pos[0], rec.body_quat[0], noise=noise, seed=3)
        calibrated, _ = calibrate(clean(cap), 1.75)
        personal, _ = personal_model(calibrated, 1.75, 70.0)
        frames = np.clip(np.searchsorted(rec.time[0], calibrated.time - 1e-9), 0, rec.num_frames - 1)
        inner = slice(30, -30)  # away from the filters' ends
        rms = {}
        for name, kw in (("reference", dict(cutoff=None, ik=True, denoise=True)),
                         ("segments_2hz", dict(cutoff=2.0, ik=False, denoise=False))):
            q = capture_qpos(calibrated, personal, **kw)
            for j in TRACKED_JOINTS:
                i = model.joint_index(j)
                sl = slice(qs[i], qs[i] + model.bodies[i].joint.nq)
                err = joint_angle_error(model.bodies[i].joint, rec.qpos[0][frames][inner, sl], q[inner, sl])
                rms[name, j] = float(np.sqrt(np.mean(err ** 2)))
        for j in TRACKED_JOINTS:
            assert rms["reference", j] < rms["segments_2hz", j], (noise, j, rms)
            if noise == 0.0:
                assert rms["reference", j] < 0.05, (j, rms)
        if noise == 0.0:
            assert min(rms["segments_2hz", j] for j in TRACKED_JOINTS if not j.startswith("ankle")) > 0.07, rms
