"""BVH and CMU ASF/AMC input: parsing, forward kinematics with rotation orders, the joint-name → landmark
mapping, units and bad-input one-liners, on files written here; the shared CMU walk (subject 35, trial 01) when
``../shared/data/cmu-35`` is present."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from warpgait.capture.asfamc import read_asf_amc
from warpgait.capture.bvh import read_bvh
from warpgait.capture.kinect import INDEX, JOINTS
from warpgait.capture.readers import read_capture
from warpgait.capture.recording import CaptureError

CMU = Path(__file__).resolve().parents[2] / "shared" / "data" / "cmu-35"

# ---- a small full-body BVH skeleton (cm, Y up): name, parent, offset, end site -------------------------------
SKELETON = [
    ("Hips", None, (0, 95, 0), None),
    ("LeftUpLeg", "Hips", (9, -5, 0), None), ("LeftLeg", "LeftUpLeg", (0, -42, 0), None),
    ("LeftFoot", "LeftLeg", (0, -42, 0), None), ("LeftToeBase", "LeftFoot", (0, -5, 12), (0, 0, 5)),
    ("RightUpLeg", "Hips", (-9, -5, 0), None), ("RightLeg", "RightUpLeg", (0, -42, 0), None),
    ("RightFoot", "RightLeg", (0, -42, 0), None), ("RightToeBase", "RightFoot", (0, -5, 12), (0, 0, 5)),
    ("Spine", "Hips", (0, 10, 0), None), ("Spine1", "Spine", (0, 20, 0), None),
    ("Neck", "Spine1", (0, 22, 0), None), ("Head", "Neck", (0, 10, 0), (0, 18, 0)),
    ("LeftShoulder", "Spine1", (3, 18, 0), None), ("LeftArm", "LeftShoulder", (15, 0, 0), None),
    ("LeftForeArm", "LeftArm", (28, 0, 0), None), ("LeftHand", "LeftForeArm", (25, 0, 0), (8, 0, 0)),
    ("RightShoulder", "Spine1", (-3, 18, 0), None), ("RightArm", "RightShoulder", (-15, 0, 0), None),
    ("RightForeArm", "RightArm", (-28, 0, 0), None), ("RightHand", "RightForeArm", (-25, 0, 0), (-8, 0, 0)),
]
ROT = "Zrotation Xrotation Yrotation"


def write_bvh(path, frames: np.ndarray, skeleton=SKELETON, frame_time=0.01, scale=1.0, prefix="",
              root_channels="Xposition Yposition Zposition " + ROT, channels=ROT) -> Path:
    """A BVH of ``skeleton`` (offsets × ``scale``), ``frames`` (F, 6 + 3 (J − 1)) in the channel order."""
    kids = {}
    for name, parent, _, _ in skeleton:
        kids.setdefault(parent, []).append(name)
    info = {n: (off, end) for n, _, off, end in skeleton}
    out = ["HIERARCHY"]

    def emit(name, depth, root=False):
        pad = "  " * depth
        off, end = info[name]
        out.append(f"{pad}{'ROOT' if root else 'JOINT'} {prefix}{name}")
        out.append(pad + "{")
        out.append(f"{pad}  OFFSET {' '.join(f'{v * scale:g}' for v in off)}")
        ch = root_channels if root else channels
        out.append(f"{pad}  CHANNELS {len(ch.split())} {ch}")
        for k in kids.get(name, []):
            emit(k, depth + 1)
        if end is not None:
            out.extend([f"{pad}  End Site", pad + "  {",
                        f"{pad}    OFFSET {' '.join(f'{v * scale:g}' for v in end)}", pad + "  }"])
        out.append(pad + "}")

    emit(skeleton[0][0], 0, root=True)
    out += ["MOTION", f"Frames: {len(frames)}", f"Frame Time: {frame_time:g}"]
    out += [" ".join(f"{v:.6g}" for v in row) for row in frames]
    path = Path(path)
    path.write_text("\n".join(out) + "\n")
    return path


def _rest(F=3, root=(0, 95, 0)):
    fr = np.zeros((F, 6 + 3 * (len(SKELETON) - 1)))
    fr[:, :3] = root
    return fr


def _col(joint, k):
    """Column of rotation channel k (0 Z, 1 X, 2 Y) of ``joint``."""
    j = [n for n, *_ in SKELETON].index(joint)
    return 3 + k if j == 0 else 6 + 3 * (j - 1) + k


def test_bvh_hand_computed_frame_and_rotation_order(tmp_path):
    fr = _rest()
    fr[1, _col("Hips", 2)] = 90.0  # root yaw 90° about Y
    fr[1, _col("LeftUpLeg", 0)] = 90.0  # Z then X, both 90°: R = Rz(90) · Rx(90)
    fr[1, _col("LeftUpLeg", 1)] = 90.0
    cap = read_bvh(write_bvh(tmp_path / "a.bvh", fr))
    # hip = root + Ry(90) (9, −5, 0) = (0, 90, −9) cm; knee = hip + Ry(90) Rz(90) Rx(90) (0, −42, 0)
    #     = hip + Ry(90) (0, 0, −42) = hip + (−42, 0, 0) (the other order, Rx·Rz, would give (0, 0, −42))
    np.testing.assert_allclose(cap.positions[1, INDEX["HipLeft"]], [0.0, 0.90, -0.09], atol=1e-9)
    np.testing.assert_allclose(cap.positions[1, INDEX["KneeLeft"]], [-0.42, 0.90, -0.09], atol=1e-9)
    # rest frame: landmarks by the mapping rules (module docstring of warpgait.capture.skeletons)
    P = cap.positions[0]
    np.testing.assert_allclose(P[INDEX["AnkleLeft"]], [0.09, 0.06, 0], atol=1e-9)
    np.testing.assert_allclose(P[INDEX["FootLeft"]], [0.09, 0.01, 0.12], atol=1e-9)
    np.testing.assert_allclose(P[INDEX["SpineBase"]], [0, 0.90, 0], atol=1e-9)
    np.testing.assert_allclose(P[INDEX["SpineShoulder"]], [0, 1.47, 0], atol=1e-9)
    np.testing.assert_allclose(P[INDEX["Head"]], [0, 1.66, 0], atol=1e-9)  # middle of head base 1.57 → top 1.75
    np.testing.assert_allclose(P[INDEX["Neck"]], [0, 1.52, 0], atol=1e-9)
    np.testing.assert_allclose(P[INDEX["ShoulderLeft"]], [0.18, 1.43, 0], atol=1e-9)  # LeftArm, not LeftShoulder
    np.testing.assert_allclose(P[INDEX["WristLeft"]], [0.71, 1.43, 0], atol=1e-9)
    np.testing.assert_allclose(P[INDEX["HandLeft"]], [0.79, 1.43, 0], atol=1e-9)  # LeftHand's end site
    assert cap.tracking[0, INDEX["HandLeft"]] == 2 and cap.tracking[0, INDEX["HandTipLeft"]] == 1
    assert cap.frame == "y_up_floor" and cap.report["unit"] == "cm"
    np.testing.assert_allclose(cap.time, [0, 0.01, 0.02])


def _walk_frames(F=200, dt=0.01):
    t = np.arange(F) * dt
    fr = _rest(F)
    fr[:, 2] = 120.0 * t  # 1.2 m/s along +Z
    ph = 2 * np.pi * 0.9 * t
    for side, sgn in (("Left", 1), ("Right", -1)):
        fr[:, _col(f"{side}UpLeg", 1)] = -25 * sgn * np.sin(ph)  # hip flexion about X
        fr[:, _col(f"{side}Leg", 1)] = 30 * np.clip(sgn * np.sin(ph + 1.0), 0, None)
        fr[:, _col(f"{side}Arm", 1)] = 15 * sgn * np.sin(ph)
    return fr


def test_bvh_walk_mapping_units_and_mixamo_names(tmp_path):
    fr = _walk_frames()
    cm = read_capture(write_bvh(tmp_path / "walk.bvh", fr))
    assert cm.num_frames == 200 and cm.report["format"] == "bvh"
    assert cm.report["landmarks"]["landmarks_missing"] == []
    assert np.all(cm.tracking > 0)
    walked = cm.positions[-1, INDEX["SpineBase"], 2] - cm.positions[0, INDEX["SpineBase"], 2]
    assert walked == pytest.approx(1.2 * 1.99, abs=1e-6)
    assert 1.6 < cm.report["stature_from_legs_m"] < 1.8
    # the same walk in metres and in inches (positions scaled too), and with Mixamo's joint names
    fm = fr.copy()
    fm[:, :3] /= 100.0
    m = read_bvh(write_bvh(tmp_path / "walk_m.bvh", fm, scale=0.01))
    fi = fr.copy()
    fi[:, :3] /= 2.54
    inch = read_bvh(write_bvh(tmp_path / "walk_in.bvh", fi, scale=1 / 2.54))
    mix = read_bvh(write_bvh(tmp_path / "walk_mixamo.bvh", fr, prefix="mixamorig:"))
    assert (m.report["unit"], inch.report["unit"]) == ("m", "inch")
    for other in (m, inch, mix):
        np.testing.assert_allclose(other.positions, cm.positions, atol=1e-5)
    # a given scale wins over detection
    given = read_bvh(tmp_path / "walk.bvh", scale=0.02)
    joints = cm.tracking[0] == 2  # the inferred thumbs sit a fixed 4 cm off the hand, not scaled
    np.testing.assert_allclose(given.positions[:, joints], 2 * cm.positions[:, joints], atol=1e-9)
    # the joint names a skeleton cannot give stay untracked: no arms → no arm landmarks, legs fine
    legs_only = [j for j in SKELETON if "Arm" not in j[0] and "Hand" not in j[0] and "Shoulder" not in j[0]]
    keep = [0, 1, 2] + [c for n, *_ in legs_only for c in ([3, 4, 5] if n == "Hips" else
                                                           [_col(n, 0), _col(n, 1), _col(n, 2)])]
    lo = read_bvh(write_bvh(tmp_path / "legs.bvh", fr[:, keep], skeleton=legs_only))
    assert set(lo.report["landmarks"]["landmarks_missing"]) >= {"ShoulderLeft", "WristRight", "HandTipLeft"}
    assert np.all(lo.tracking[:, INDEX["ElbowLeft"]] == 0) and np.isnan(lo.positions[:, INDEX["ElbowLeft"]]).all()


def test_bvh_bad_inputs_are_one_line(tmp_path):
    good = write_bvh(tmp_path / "g.bvh", _rest(4)).read_text().splitlines()

    def bad(name, lines):
        p = tmp_path / name
        p.write_text("\n".join(lines) + "\n")
        with pytest.raises(CaptureError) as e:
            read_capture(p)
        msg = str(e.value)
        assert "\n" not in msg and str(p) in msg
        return msg

    assert "line" in bad("trunc.bvh", good[:-2]) and "truncated" in bad("trunc.bvh", good[:-2])
    short = good[:-1] + [" ".join(good[-1].split()[:-5])]
    assert f"line {len(good)}" in bad("short.bvh", short)
    unk = [ln.replace("Xposition", "Wposition", 1) for ln in good]
    assert "unknown channel 'Wposition'" in bad("unk.bvh", unk) and "line 5" in bad("unk.bvh", unk)
    assert "line 1" in bad("nothdr.bvh", ["HELLO"] + good[1:])
    nan = good[:-1] + [good[-1].replace("95", "nan", 1)]
    assert "NaN" in bad("nan.bvh", nan)
    noleg = [j for j in SKELETON if "Left" not in j[0] or "Arm" in j[0] or "Hand" in j[0] or "Shoulder" in j[0]]
    p = write_bvh(tmp_path / "noleg.bvh", np.zeros((3, 6 + 3 * (len(noleg) - 1))), skeleton=noleg)
    with pytest.raises(CaptureError, match="HipLeft.*KneeLeft.*AnkleLeft.*FootLeft"):
        read_capture(p)


# ---- ASF/AMC ------------------------------------------------------------------------------------------------
ASF = """# test skeleton
:version 1.10
:name test
:units
  mass 1.0
  length 0.45
  angle deg
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
{bones}
:hierarchy
  begin
    root lhipjoint rhipjoint lowerback
    lhipjoint lfemur
    lfemur ltibia
    ltibia lfoot
    lfoot ltoes
    rhipjoint rfemur
    rfemur rtibia
    rtibia rfoot
    rfoot rtoes
    lowerback thorax
    thorax lowerneck
    lowerneck head
  end
"""
BONES = [  # name, direction, length, axis (deg, XYZ), dof
    ("lhipjoint", (1, -1, 0), 2.0, (0, 0, 0), ""), ("lfemur", (0, -1, 0), 7.4, (0, 0, 20), "rx ry rz"),
    ("ltibia", (0, -1, 0), 7.9, (0, 0, 0), "rx"), ("lfoot", (0, -0.3, 1), 2.3, (0, 0, 0), "rx rz"),
    ("ltoes", (0, 0, 1), 1.1, (0, 0, 0), "rx"),
    ("rhipjoint", (-1, -1, 0), 2.0, (0, 0, 0), ""), ("rfemur", (0, -1, 0), 7.4, (0, 0, -20), "rx ry rz"),
    ("rtibia", (0, -1, 0), 7.9, (0, 0, 0), "rx"), ("rfoot", (0, -0.3, 1), 2.3, (0, 0, 0), "rx rz"),
    ("rtoes", (0, 0, 1), 1.1, (0, 0, 0), "rx"),
    ("lowerback", (0, 1, 0), 4.0, (0, 0, 0), "rx ry rz"), ("thorax", (0, 1, 0), 5.0, (0, 0, 0), "rx ry rz"),
    ("lowerneck", (0, 1, 0), 2.0, (0, 0, 0), "rx ry rz"), ("head", (0, 1, 0), 3.0, (0, 0, 0), "rx ry rz"),
]
U = 0.0254 / 0.45  # m per ASF unit


def write_asf_amc(folder, frames: dict, F: int, bones=BONES, drop_last_line=False) -> tuple:
    """``frames``: {bone: (F, ndof)} (missing → zeros); root (F, 6)."""
    blocks = []
    for i, (n, d, L, ax, dof) in enumerate(bones, 1):
        b = ["  begin", f"     id {i}", f"     name {n}", f"     direction {' '.join(map(str, d))}",
             f"     length {L}", f"     axis {' '.join(map(str, ax))} XYZ"]
        if dof:
            b.append(f"    dof {dof}")
        blocks.append("\n".join(b + ["  end"]))
    asf = Path(folder) / "77.asf"
    asf.write_text(ASF.format(bones="\n".join(blocks)))
    lines = [":FULLY-SPECIFIED", ":DEGREES"]
    for f in range(F):
        lines.append(str(f + 1))
        lines.append("root " + " ".join(f"{v:.6f}" for v in frames.get("root", np.zeros((F, 6)))[f]))
        for n, _, _, _, dof in bones:
            if dof:
                v = frames.get(n, np.zeros((F, len(dof.split()))))[f]
                lines.append(f"{n} " + " ".join(f"{x:.6f}" for x in v))
    if drop_last_line:
        lines = lines[:-1]
    amc = Path(folder) / "77_01.amc"
    amc.write_text("\n".join(lines) + "\n")
    return asf, amc


def _rx(a):
    c, s = np.cos(np.radians(a)), np.sin(np.radians(a))
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rz(a):
    c, s = np.cos(np.radians(a)), np.sin(np.radians(a))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_asf_amc_forward_kinematics_by_hand(tmp_path):
    F = 4
    root = np.zeros((F, 6))
    root[:, 1] = 17.0
    root[:, 2] = np.arange(F) * 0.2
    lfemur = np.zeros((F, 3))
    lfemur[1, 0] = 30.0  # rx = 30° about the bone's axis frame (C = Rz(20))
    asf, amc = write_asf_amc(tmp_path, {"root": root, "lfemur": lfemur}, F)
    cap = read_capture(amc)  # the .asf found beside the .amc
    assert cap.report["format"] == "asf-amc" and cap.num_frames == F
    np.testing.assert_allclose(cap.time, np.arange(F) / 120.0)
    hip = np.array([0, 17.0, 0.2]) + 2.0 * np.array([1, -1, 0]) / np.sqrt(2)
    C = _rz(20)
    knee = hip + 7.4 * (C @ _rx(30) @ C.T) @ np.array([0, -1, 0])
    np.testing.assert_allclose(cap.positions[1, INDEX["HipLeft"]], hip * U, atol=1e-9)
    np.testing.assert_allclose(cap.positions[1, INDEX["KneeLeft"]], knee * U, atol=1e-9)
    # the rest frame: the knee straight below the hip, the toes' start is FootLeft
    np.testing.assert_allclose(cap.positions[0, INDEX["KneeLeft"]] - cap.positions[0, INDEX["HipLeft"]],
                               [0, -7.4 * U, 0], atol=1e-9)
    assert cap.frame == "y_up_floor"
    assert cap.report["landmarks"]["joints_used"]["FootLeft"] == "ltoes"
    # no arms in this skeleton: arm landmarks untracked; head from the head bone's middle
    assert np.all(cap.tracking[:, INDEX["ElbowLeft"]] == 0)
    head_mid = np.array([0, 17.0 + 4 + 5 + 2 + 1.5, 0.0])
    np.testing.assert_allclose(cap.positions[0, INDEX["Head"]], head_mid * U, atol=1e-9)
    # the .asf path with its one .amc beside it reads the same
    np.testing.assert_allclose(read_capture(asf).positions, cap.positions)


def test_asf_amc_bad_inputs(tmp_path):
    F = 3
    asf, amc = write_asf_amc(tmp_path, {}, F, drop_last_line=True)
    with pytest.raises(CaptureError, match=r"77_01\.amc: line \d+: frame 3 .* lacks head") as e:
        read_capture(amc)
    assert "\n" not in str(e.value)
    text = amc.read_text().replace("lfoot 0", "lfooot 0", 1)
    amc.write_text(text)
    with pytest.raises(CaptureError, match=r"line \d+: unknown bone 'lfooot'"):
        read_asf_amc(asf, amc)
    asf.write_text(asf.read_text().replace("dof rx ry rz", "dof rx ry tx", 1))
    with pytest.raises(CaptureError, match=r"77\.asf: line \d+: unsupported dof 'tx'"):
        read_asf_amc(asf, amc)
    sub = tmp_path / "noleg"
    sub.mkdir()
    asf2, amc2 = write_asf_amc(sub, {}, F)
    for p in (asf2, amc2):
        p.write_text(p.read_text().replace("ltibia", "lshank"))  # a name the mapping does not know
    with pytest.raises(CaptureError, match="77_01.amc: joints needed for the pelvis and legs are missing: KneeLeft"):
        read_asf_amc(asf2, amc2)
    lonely = tmp_path / "lonely" / "12_03.amc"
    lonely.parent.mkdir()
    lonely.write_text(":DEGREES\n1\nroot 0 0 0 0 0 0\n")
    with pytest.raises(CaptureError, match=r"12_03\.amc: no skeleton: expected 12\.asf"):
        read_capture(lonely)


def _asf_to_bvh(asf, amc, path):
    """The CMU motion as a BVH in cm (each bone a joint whose OFFSET is its parent bone's rest vector and whose
    rotation is C · M · Cᵀ as ZXY Euler angles): a second, independent route to the same joint positions."""
    from scipy.spatial.transform import Rotation

    from warpgait.capture.asfamc import euler, parse_amc, parse_asf

    sk = parse_asf(asf)
    root, values = parse_amc(amc, sk)
    F = root.shape[0]
    cm = 100 * 0.0254 / sk["length"]
    bones = sk["bones"]
    rest = {n: bones[n].length * bones[n].direction * cm for n in bones}
    kids = {}
    for n in sk["order"]:
        kids.setdefault(bones[n].parent, []).append(n)
    cols, out = [], ["HIERARCHY"]

    def local(n):
        b = bones[n]
        a = np.zeros((F, 3))
        for k, d in enumerate(b.dof):
            a[:, "xyz".index(d[1])] = values[n][:, k]
        C = euler(b.axis[None], b.order)[0]
        return Rotation.from_matrix(C @ euler(a, b.order) @ C.T).as_euler("ZXY", degrees=True)

    def emit(n, depth):
        pad = "  " * depth
        off = rest[bones[n].parent] if bones[n].parent != "root" else np.zeros(3)
        out.extend([f"{pad}JOINT {n}", pad + "{", f"{pad}  OFFSET {' '.join(f'{v:.9g}' for v in off)}",
                    f"{pad}  CHANNELS 3 {ROT}"])
        cols.append(local(n))
        for k in kids.get(n, []):
            emit(k, depth + 1)
        if n not in kids:
            out.extend([f"{pad}  End Site", pad + "  {", f"{pad}    OFFSET {' '.join(f'{v:.9g}' for v in rest[n])}",
                        pad + "  }"])
        out.append(pad + "}")

    C = euler(sk["root"]["orientation"][None], sk["root"]["axis"])[0]
    Rr = C @ euler(root[:, 3:6], "xyz") @ C.T
    out += ["ROOT root", "{", "  OFFSET 0 0 0", "  CHANNELS 6 Xposition Yposition Zposition " + ROT]
    cols.append(np.concatenate([root[:, :3] * cm, Rotation.from_matrix(Rr).as_euler("ZXY", degrees=True)], 1))
    for k in kids["root"]:
        emit(k, 1)
    out.append("}")
    data = np.concatenate(cols, axis=1)
    out += ["MOTION", f"Frames: {F}", f"Frame Time: {1 / 120:.9f}"]
    out += [" ".join(f"{v:.9g}" for v in row) for row in data]
    Path(path).write_text("\n".join(out) + "\n")
    return Path(path)


@pytest.mark.skipif(not (CMU / "35_01.amc").is_file(), reason="shared CMU walk not present")
def test_cmu_walk(tmp_path):
    cap = read_capture(CMU / "35_01.amc")
    assert cap.num_frames == 358 and cap.time[-1] == pytest.approx(357 / 120)
    assert cap.frame == "y_up_floor" and cap.report["landmarks"]["landmarks_missing"] == []
    assert 1.6 < cap.report["stature_from_legs_m"] < 1.9
    base = cap.positions[:, INDEX["SpineBase"]]
    assert base[-1, 2] - base[0, 2] == pytest.approx(3.83, abs=0.05)  # walks along +Z, README: 3.83 m
    femur = np.linalg.norm(cap.positions[:, INDEX["KneeLeft"]] - cap.positions[:, INDEX["HipLeft"]], axis=1)
    np.testing.assert_allclose(femur, 7.41015 * U, atol=1e-9)  # README: lfemur 7.41015 → 0.418 m
    # left is +X when walking along +Z with Y up
    assert np.median(cap.positions[:, INDEX["HipLeft"], 0] - cap.positions[:, INDEX["HipRight"], 0]) > 0.1
    # the same motion through a BVH (cm, ZXY channels) gives the same landmarks
    bvh = read_capture(_asf_to_bvh(CMU / "35.asf", CMU / "35_01.amc", tmp_path / "35_01.bvh"))
    assert bvh.report["unit"] == "cm"
    np.testing.assert_allclose(bvh.positions, cap.positions, atol=1e-6)
    assert list(JOINTS) == list(bvh.joint_names)
    # and with the joint names of the CMU BVH conversions (LeftUpLeg, LeftHand = the wrist, LeftFingerBase, …)
    import re

    text = (tmp_path / "35_01.bvh").read_text()
    text = re.sub(r"\b(JOINT|ROOT) (\w+)", lambda m: f"{m[1]} {CMU_BVH_NAMES.get(m[2], m[2])}", text)
    (tmp_path / "named.bvh").write_text(text)
    named = read_capture(tmp_path / "named.bvh")
    np.testing.assert_allclose(named.positions, cap.positions, atol=1e-6)
    assert named.report["landmarks"]["joints_used"]["WristLeft"] == "LeftHand"


CMU_BVH_NAMES = {"root": "Hips", "lhipjoint": "LHipJoint", "lfemur": "LeftUpLeg", "ltibia": "LeftLeg",
                 "lfoot": "LeftFoot", "ltoes": "LeftToeBase", "lowerback": "LowerBack", "upperback": "Spine",
                 "thorax": "Spine1", "lowerneck": "Neck", "upperneck": "Neck1", "head": "Head",
                 "lclavicle": "LeftShoulder", "lhumerus": "LeftArm", "lradius": "LeftForeArm", "lwrist": "LeftHand",
                 "lhand": "LeftPalm", "lfingers": "LeftFingerBase", "lthumb": "LThumb"}
CMU_BVH_NAMES.update({"r" + k[1:]: v.replace("Left", "Right").replace("LHip", "RHip").replace("LThumb", "RThumb")
                      for k, v in CMU_BVH_NAMES.items() if k.startswith("l") and k != "lowerback"
                      and k != "lowerneck"})
