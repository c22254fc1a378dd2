"""Gait-lab input: C3D (ezc3d) and TRC markers → landmarks, force plates, subject mass/height; on synthetic files
written here, and on the shared BTK/OpenSim sample trials when ``../shared/data`` is present."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from warpgait.capture.forceplates import (ForcePlates, PlateLoad, assign_feet, body_weight_check, c3d_force_plates,
                                          foot_ground_forces, interval_mean, read_grf_mot, zero_offset)
from warpgait.capture.gaitlab import read_c3d, read_trc, subject_of
from warpgait.capture.readers import read_capture
from warpgait.capture.recording import CaptureError

ezc3d = pytest.importorskip("ezc3d")
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
RATE, ARATE, F = 100.0, 1000.0, 120
MASS, HEIGHT = 70.0, 1.75
KNEE_W, ANKLE_W, MARKER_D = 0.10, 0.07, 0.014


def _walk():
    """Synthetic Z-up lab walk along +X at 1.2 m/s: true joint centres (m) and Plug-in-Gait markers (mm)."""
    t = np.arange(F) / RATE
    x = 1.2 * t
    J = {}
    pelvis_y = np.zeros(F)
    pw, pd = 0.25, 0.16
    for S, sy in (("L", 1.0), ("R", -1.0)):  # +Y is the subject's left when walking along +X with Z up
        ph = 2 * np.pi * 1.0 * t + (0 if S == "L" else np.pi)
        swing = 0.15 * np.sin(ph)
        J[f"{S}HIP"] = np.stack([x - (0.24 * pd + 0.0099), pelvis_y + sy * (0.33 * pw + 0.0073),
                                 np.full(F, 0.95 - 0.30 * pw - 0.0109)], 1)
        J[f"{S}KNEEC"] = J[f"{S}HIP"] + np.stack([swing, 0 * t, np.full(F, -0.43)], 1)
        J[f"{S}ANKC"] = J[f"{S}KNEEC"] + np.stack([swing, 0 * t, np.full(F, -0.42)], 1)
        J[f"{S}TOEM"] = J[f"{S}ANKC"] + np.array([0.14, 0.0, -0.04])
    o = np.stack([x, np.zeros(F), np.full(F, 0.95)], 1)
    m = {"LASI": o + [0, pw / 2, 0], "RASI": o + [0, -pw / 2, 0], "LPSI": o + [-pd, 0.05, 0.0],
         "RPSI": o + [-pd, -0.05, 0.0]}
    for S, sy in (("L", 1.0), ("R", -1.0)):
        m[f"{S}KNE"] = J[f"{S}KNEEC"] + [0, sy * (KNEE_W + MARKER_D) / 2, 0]
        m[f"{S}ANK"] = J[f"{S}ANKC"] + [0, sy * (ANKLE_W + MARKER_D) / 2, 0]
        m[f"{S}TOE"] = J[f"{S}TOEM"]
        m[f"{S}HEE"] = J[f"{S}ANKC"] + [-0.06, 0, -0.03]
        m[f"{S}SHO"] = o + [0, sy * 0.19, 0.50]
        m[f"{S}ELB"] = o + [0, sy * 0.21, 0.22]
        m[f"{S}WRA"] = o + [0.05, sy * 0.22, -0.03]
        m[f"{S}WRB"] = o + [0.05, sy * 0.18, -0.03]
        m[f"{S}FIN"] = o + [0.07, sy * 0.2, -0.10]
        m[f"{S}FHD"] = o + [0.08, sy * 0.06, 0.78]
        m[f"{S}BHD"] = o + [-0.08, sy * 0.06, 0.78]
    m["C7"], m["CLAV"] = o + [-0.08, 0, 0.55], o + [0.06, 0, 0.52]
    m["T10"], m["STRN"] = o + [-0.1, 0, 0.35], o + [0.1, 0, 0.38]
    return t, J, m


def _write_c3d(path, markers, plate=True, cal_type=2, drop=(), offset=None):
    """A C3D with the markers (mm) and one TYPE-2 plate (600 × 400 mm at x 0.3–0.9 m) loaded by a constant
    700 N vertical reaction at COP (0.55, 0.12) m with the right foot on it; ``offset``: six channel values
    (N, N·mm) added to every sample, an amplifier's zero offset."""
    c = ezc3d.c3d()
    labels = [k for k in markers if k not in drop]
    c["parameters"]["POINT"]["RATE"]["value"] = [RATE]
    c["parameters"]["POINT"]["LABELS"]["value"] = labels
    pts = np.ones((4, len(labels), F))
    for i, k in enumerate(labels):
        pts[:3, i] = markers[k].T * 1000.0
    c["data"]["points"] = pts
    c.add_parameter("POINT", "UNITS", ["mm"])
    c.add_parameter("PROCESSING", "Bodymass", [MASS])
    c.add_parameter("PROCESSING", "Height", [HEIGHT * 1000.0])
    for S in "LR":
        c.add_parameter("PROCESSING", f"{S}KneeWidth", [KNEE_W * 1000])
        c.add_parameter("PROCESSING", f"{S}AnkleWidth", [ANKLE_W * 1000])
    c.add_parameter("PROCESSING", "Marker Diameter", [MARKER_D * 1000])
    if plate:
        n = int(F * ARATE / RATE)
        c["parameters"]["ANALOG"]["RATE"]["value"] = [ARATE]
        c["parameters"]["ANALOG"]["LABELS"]["value"] = ["Fx1", "Fy1", "Fz1", "Mx1", "My1", "Mz1"]
        # plate frame (C3D convention, Z down): X = c1 - c2, Y = c1 - c4 from the corners below
        corners = np.array([[900, 400, 0], [300, 400, 0], [300, 0, 0], [900, 0, 0]], float)  # mm, lab
        ax, ay = corners[0] - corners[1], corners[0] - corners[3]
        R = np.stack([ax / np.linalg.norm(ax), ay / np.linalg.norm(ay),
                      np.cross(ax, ay) / np.linalg.norm(np.cross(ax, ay))], 1)
        centre = corners.mean(0)
        origin = np.array([0.0, 0.0, -40.0])  # mm, transducer → surface centre in the plate frame
        load = np.zeros(n)
        load[(np.arange(n) > 200) & (np.arange(n) < 800)] = 1.0
        f_lab = np.array([30.0, 0.0, 700.0])  # reaction on the subject, N
        cop_lab = np.array([550.0, 120.0, 0.0])  # mm
        f_pl = R.T @ f_lab
        cop_pl = R.T @ (cop_lab - centre)  # on the surface (z = 0)
        m_surface = np.cross(cop_pl, f_pl)  # no free moment
        m_origin = m_surface - np.cross(f_pl, origin)
        a = np.zeros((1, 6, n))
        a[0, :3] = f_pl[:, None] * load
        a[0, 3:] = m_origin[:, None] * load
        if offset is not None:
            a[0] += np.asarray(offset, float)[:, None]
        c["data"]["analogs"] = a
        c.add_parameter("FORCE_PLATFORM", "USED", 1)  # a plain int: ezc3d stores int lists as floats
        c.add_parameter("FORCE_PLATFORM", "TYPE", cal_type)
        c.add_parameter("FORCE_PLATFORM", "CORNERS", corners.T[:, :, None])
        c.add_parameter("FORCE_PLATFORM", "ORIGIN", origin[:, None])
        c.add_parameter("FORCE_PLATFORM", "CHANNEL", [[1], [2], [3], [4], [5], [6]])
    c.write(str(path))
    return path


def test_c3d_joint_centres_units_axes_subject(tmp_path):
    t, J, m = _walk()
    cap = read_c3d(_write_c3d(tmp_path / "walk.c3d", m))
    assert cap.frame == "z_up_floor" and cap.report["units"] == "mm"
    assert cap.report["subject"]["mass_kg"] == MASS and cap.report["subject"]["height_m"] == pytest.approx(HEIGHT)
    assert cap.report["landmarks"]["marker_set"] == "plug-in-gait"
    np.testing.assert_allclose(cap.time, t, atol=1e-9)
    for S, side in (("L", "Left"), ("R", "Right")):
        np.testing.assert_allclose(cap.joint(f"Hip{side}"), J[f"{S}HIP"], atol=1e-4)  # Harrington exactly
        np.testing.assert_allclose(cap.joint(f"Knee{side}"), J[f"{S}KNEEC"], atol=2e-3)  # width offset
        np.testing.assert_allclose(cap.joint(f"Ankle{side}"), J[f"{S}ANKC"], atol=2e-3)
    assert (cap.tracking[:, :21] > 0).all()
    assert subject_of(tmp_path / "walk.c3d")["mass_kg"] == MASS
    assert read_capture(tmp_path / "walk.c3d").report["format"] == "c3d"


def test_c3d_force_plate_cop_and_foot(tmp_path):
    t, J, m = _walk()
    path = _write_c3d(tmp_path / "walk.c3d", m)
    fp = c3d_force_plates(path)
    pl = fp.plates[0]
    on = pl.loaded()
    np.testing.assert_allclose(pl.force[on], np.broadcast_to([30.0, 0.0, 700.0], (on.sum(), 3)), atol=1e-6)
    np.testing.assert_allclose(pl.cop[on], np.broadcast_to([0.55, 0.12, 0.0], (on.sum(), 3)), atol=1e-6)
    np.testing.assert_allclose(pl.free_moment[on], 0.0, atol=1e-6)
    # resampled to the point rate, and in another frame
    r = pl.resampled(np.arange(F) / RATE)
    assert r.force.shape == (F, 3)
    cap = read_c3d(path)
    # the right foot passes nearest (0.55, 0.12)? put it there: shift the right foot's landmarks
    k = [cap.joint_names.index(n) for n in ("AnkleRight", "FootRight")]
    cap.positions[:, k, :2] = [0.53, 0.12]
    assign = assign_feet(fp, cap)
    assert assign and all(a["foot"] == "right" for a in assign) and pl.foot == "right"


def test_c3d_force_plate_zero_offset_removed(tmp_path):
    """An amplifier offset on all six channels (−6 N vertical, as one shared trial's plate reads unloaded) is
    measured over the unloaded stretches and removed: the load and COP are the offset-free ones; ``zero=False``
    keeps the raw reading; a plate that is never unloaded (a standing trial) is not zeroed."""
    t, J, m = _walk()
    offset = [2.0, -1.5, -6.0, 300.0, -200.0, 50.0]  # N, N·mm in the plate frame
    clean = c3d_force_plates(_write_c3d(tmp_path / "clean.c3d", m)).plates[0]
    fp = c3d_force_plates(_write_c3d(tmp_path / "offset.c3d", m, offset=offset))
    assert fp.report["zero_offset_n"] == [pytest.approx(-6.0)]
    pl = fp.plates[0]
    on = clean.loaded()
    np.testing.assert_array_equal(pl.loaded(), on)
    np.testing.assert_allclose(pl.force, clean.force, atol=1e-9)
    np.testing.assert_allclose(pl.cop[on], clean.cop[on], atol=1e-9)
    raw = c3d_force_plates(tmp_path / "offset.c3d", zero=False)
    assert raw.report["zero_offset_n"] == [None]
    assert np.abs(raw.plates[0].force[on, 2] - clean.force[on, 2]).max() == pytest.approx(6.0)
    # the same plate loaded throughout: no unloaded stretch to measure the offset from
    unloaded = np.full(100, 0.5)
    assert zero_offset(np.column_stack([unloaded, unloaded, np.full(100, 700.0)] + [unloaded] * 3), 1000.0) is None
    # unloaded stretches shorter than ZERO_RUN_S (loading edges) do not count
    edges = np.full((1000, 6), 700.0)
    edges[::50, 2] = 3.0
    assert zero_offset(edges, 1000.0) is None


def test_foot_ground_forces_stance_swing_and_off_plate():
    """Left foot standing on a plate for 1 s, then swinging; the right foot swings, then stands off the plates:
    left = the plate's force (interval means, rotated into the calibrated frame), then 0; right = 0, then unknown.
    The interval mean is exact for piecewise-constant samples and NaN where an interval holds a NaN sample."""
    from warpgait.capture.recording import Capture

    t = np.arange(0, 2.0001, 0.01)  # marker clock, Z up
    names = ("AnkleLeft", "FootLeft", "AnkleRight", "FootRight")
    P = np.zeros((len(t), 4, 3))
    moving = np.clip(t - 1.0, 0, None) * 2.0  # the left foot leaves at 1 s at 2 m/s
    P[:, 0, 0] = P[:, 1, 0] = moving
    P[:, 1, 0] += 0.15
    P[:, 2:, 0] = (np.minimum(t, 1.0) * 2.0)[:, None] + np.array([0.0, 0.15])  # the right foot lands at 1 s
    P[:, 2:, 1] = -0.2
    cap = Capture(t, P, np.full((len(t), 4), 2, np.int8), "z_up_floor", names, "synthetic")
    ta = np.arange(0, 2.0001, 0.001)  # plate clock (same origin)
    f = np.zeros((len(ta), 3))
    f[ta <= 0.95, 2] = 600.0
    f[ta <= 0.95, 0] = 30.0
    cop = np.where(f[:, 2:3] > 20, np.array([0.07, 0.0, 0.0]), np.nan)
    plates = ForcePlates([PlateLoad("plate1", ta, f, cop, np.zeros(len(ta)))], "synthetic", up=2)
    frames = np.arange(0.0, 1.9, 1 / 24)
    R = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])  # lab (x fwd, y left, z up) → (left, up, fwd)
    g, rep = foot_ground_forces(plates, cap, frames - 0.05, 1 / 24, rotation=R, time_offset=0.05)
    at = frames  # raw-clock times of the frames
    early = (at > 1 / 24 + 1e-9) & (at < 0.9)
    np.testing.assert_allclose(g[early, 0], np.broadcast_to([0.0, 600.0, 30.0], (early.sum(), 3)), atol=1e-9)
    late = at > 1.35
    np.testing.assert_allclose(g[late, 0], 0.0, atol=1e-9)  # swing: known zero
    assert np.isnan(g[late, 1]).all()  # standing off the plates: unknown
    np.testing.assert_allclose(g[early & (at < 0.7), 1], 0.0, atol=1e-9)
    assert np.isnan(g[0]).all()  # the interval before the plates' first sample
    assert rep["plates"] == 1 and rep["loadings"][0]["foot"] == "left"
    v = np.arange(10.0)
    v[4] = np.nan
    m = interval_mean(np.arange(10.0), v, np.array([3.0, 5.0, 7.0]), 2.0)
    np.testing.assert_allclose(m[[0, 2]], [2.5, 6.5])
    assert np.isnan(m[1])


def test_c3d_bad_inputs(tmp_path):
    t, J, m = _walk()
    with pytest.raises(CaptureError, match=r"nolasi\.c3d: pelvis markers missing: LASI"):
        read_c3d(_write_c3d(tmp_path / "nolasi.c3d", m, plate=False, drop=("LASI",)))
    with pytest.raises(CaptureError, match=r"noknee\.c3d: leg markers missing: LKNE"):
        read_c3d(_write_c3d(tmp_path / "noknee.c3d", m, plate=False, drop=("LKNE",)))
    with pytest.raises(CaptureError, match=r"type4\.c3d: force plate 1: TYPE 4 needs a 6×6 FORCE_PLATFORM:CAL_MATRIX"):
        c3d_force_plates(_write_c3d(tmp_path / "type4.c3d", m, cal_type=4))
    good = _write_c3d(tmp_path / "good.c3d", m)
    cut = tmp_path / "cut.c3d"
    cut.write_bytes(good.read_bytes()[:700])
    with pytest.raises(CaptureError, match=r"cut\.c3d: ") as e:
        read_c3d(cut)
    assert "\n" not in str(e.value)


def _write_trc(path, markers, rate=RATE, truncate=False):
    labels = list(markers)
    n = next(iter(markers.values())).shape[0]
    lines = [f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
             "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
             f"{rate:.2f}\t{rate:.2f}\t{n}\t{len(labels)}\tmm\t{rate:.2f}\t1\t{n}",
             "Frame#\tTime\t" + "\t\t\t".join(labels) + "\t\t",
             "\t\t" + "\t".join(f"{a}{i + 1}" for i in range(len(labels)) for a in "XYZ"), ""]
    for f in range(n if not truncate else n - 5):
        cells = [str(f + 1), f"{f / rate:.5f}"]
        for k in labels:
            p = markers[k][f]
            cells += ["", "", ""] if not np.all(np.isfinite(p)) else [f"{v * 1000:.3f}" for v in p]
        lines.append("\t".join(cells))
    path.write_text("\n".join(lines) + "\n")
    return path


def _opensim_markers(m):
    """The Plug-in-Gait markers renamed to the OpenSim gait2354 set, axes to OpenSim's (X fwd, Y up, Z right)."""
    ren = {"LASI": "L.ASIS", "RASI": "R.ASIS", "SHO": "Acromium", "ELB": "Elbow", "TOE": "Toe.Tip", "HEE": "Heel"}
    out = {}
    for k, v in m.items():
        v = np.stack([v[:, 0], v[:, 2], -v[:, 1]], 1)  # lab Z-up (Y left) → Y-up (Z right)
        if k in ren:
            out[ren[k]] = v
        elif k[0] in "LR" and k[1:] in ren:
            out[f"{k[0]}.{ren[k[1:]]}"] = v
        elif k[0] in "LR" and k[1:] == "WRA":
            out[f"{k[0]}.Wrist.Lat"] = v
        elif k[0] in "LR" and k[1:] == "WRB":
            out[f"{k[0]}.Wrist.Med"] = v
        elif k == "STRN":
            out["Sternum"] = v
    back = 0.5 * (m["LPSI"] + m["RPSI"])
    out["V.Sacral"] = np.stack([back[:, 0], back[:, 2], -back[:, 1]], 1)
    return out


def test_trc_static_cast_units_axes(tmp_path):
    t, J, m = _walk()
    osm = _opensim_markers(m)
    # knee/ankle lateral+medial markers only in the static trial; thigh/shank clusters in both
    static, walk = {}, {}
    for S, sy in (("L", 1.0), ("R", -1.0)):
        for seg, jc, w in (("Knee", "KNEEC", KNEE_W), ("Ankle", "ANKC", ANKLE_W)):
            c = J[f"{S}{jc}"]
            for tag, s2 in (("Lat", 1), ("Med", -1)):
                static[f"{S}.{seg}.{tag}"] = c + [0, s2 * sy * w / 2, 0]
        for seg, jc, names in (("Thigh", "KNEEC", ("Upper", "Front", "Rear")), ("Shank", "ANKC", ("Upper", "Front", "Rear"))):
            c = J[f"{S}{jc}"]
            for n, off in zip(names, ([0, sy * 0.08, 0.2], [0.07, sy * 0.03, 0.12], [-0.07, sy * 0.03, 0.1])):
                walk[f"{S}.{seg}.{n}"] = c + off
    to_y = (lambda v: np.stack([v[:, 0], v[:, 2], -v[:, 1]], 1))
    walk = {**osm, **{k: to_y(v) for k, v in walk.items()}}
    static = {k: np.repeat(v[:1], 10, axis=0) for k, v in {**walk, **{k: to_y(v) for k, v in static.items()}}.items()}
    _write_trc(tmp_path / "s01_static.trc", static)
    p = _write_trc(tmp_path / "s01_walk.trc", walk)
    cap = read_trc(p)
    assert cap.frame == "y_up_floor" and cap.report["static_trial"].endswith("s01_static.trc")
    assert cap.report["landmarks"]["marker_set"] == "opensim-gait2354"
    assert "L.Knee.Med" in cap.report["landmarks"]["static_markers_added"]
    for S, side in (("L", "Left"), ("R", "Right")):
        np.testing.assert_allclose(cap.joint(f"Knee{side}"), to_y(J[f"{S}KNEEC"]), atol=1e-3)
        np.testing.assert_allclose(cap.joint(f"Ankle{side}"), to_y(J[f"{S}ANKC"]), atol=1e-3)
    with pytest.raises(CaptureError, match=r"cut\.trc: .*NumFrames"):
        read_trc(_write_trc(tmp_path / "cut.trc", walk, truncate=True), static=None)


def test_grf_mot_bad_and_good(tmp_path):
    p = tmp_path / "g.mot"
    rows = ["g", "version=1", "nRows=3", "nColumns=7", "inDegrees=yes", "endheader",
            "time\tground_force_r_vx\tground_force_r_vy\tground_force_r_vz\tground_force_r_px\tground_force_r_py"
            "\tground_force_r_pz"]
    data = ["0\t1\t700\t0\t0.5\t0\t0.1", "0.01\t1\t700\t0\t0.5\t0\t0.1", "0.02\t1\t700\t0\t0.5\t0\t0.1"]
    p.write_text("\n".join(rows + data) + "\n")
    fp = read_grf_mot(p)
    assert fp.plates[0].foot == "right" and fp.up == 1
    np.testing.assert_allclose(fp.plates[0].cop[0], [0.5, 0, 0.1])
    p.write_text("\n".join(rows + data[:2]) + "\n")
    with pytest.raises(CaptureError, match=r"g\.mot: 2 data rows, the header says nRows=3"):
        read_grf_mot(p)


# ---- the shared sample trials ------------------------------------------------------------------------------

needs_shared = pytest.mark.skipif(not (SHARED / "c3d-gaitlab").is_dir() or not (SHARED / "opensim-walk").is_dir(),
                                  reason="../shared/data (gait-lab samples) not present")


@needs_shared
@pytest.mark.parametrize("name,mass,height", [("FunctionalWalk.c3d", 60.0, 1.68), ("PiG_Motion3_FF.c3d", 74.0, 1.76)])
def test_shared_c3d_plates_body_weight(name, mass, height):
    path = SHARED / "c3d-gaitlab" / name
    cap = read_c3d(path)
    assert cap.report["subject"]["mass_kg"] == mass and cap.report["subject"]["height_m"] == pytest.approx(height)
    assert cap.frame == "z_up_floor"
    fp = c3d_force_plates(path, zero=False)
    ez = ezc3d.c3d(str(path), extract_forceplat_data=True)["data"]["platform"]
    for pl, e in zip(fp.plates, ez):  # ezc3d's own ForcePlatform module (which does not zero) agrees
        np.testing.assert_allclose(pl.force, e["force"].T, atol=1e-6)
        on = pl.loaded()
        np.testing.assert_allclose(pl.cop[on], e["center_of_pressure"].T[on] * 1e-3, atol=1e-6)
    zeroed = c3d_force_plates(path)
    for pl, z, off in zip(fp.plates, zeroed.plates, zeroed.report["zero_offset_n"]):
        assert off is not None and abs(off) < 10.0  # the unloaded plates read a few newtons
        on = pl.loaded()
        assert np.abs(np.abs(z.force[on, 2] - pl.force[on, 2]) - abs(off)).max() < 1e-6
    for plates in (fp, zeroed):
        bw = body_weight_check(plates, cap, mass)
        assert bw["method"] == "steps" and abs(bw["rel_error"]) < 0.03
    assert all(a["distance_m"] < 0.15 < a["other_m"] for a in assign_feet(fp, cap))


def test_two_plate_walk_windows_recover_the_mass():
    """A periodic walk (step 0.55 s, stance 0.65 s) over two plates, one stance on each; the feet before and after
    stand off the plates and are not recorded. Every two-plate step window lies where all support is on the plates,
    so the impulse over it is m g T: the mass comes back to the trapezoid's error at the loading edges (< 0.5 %)."""
    m, T, stance, dt = 60.0, 0.55, 0.65, 0.001
    t = np.arange(0.0, 2.5, dt)
    amp = m * 9.81 * T / stance  # one stance's impulse = the weight over one step

    def foot(on):
        s = t - on
        f = np.zeros((len(t), 3))
        inside = (s >= 0) & (s < stance)
        f[inside, 2] = amp * (1.0 + 0.5 * np.sin(2 * np.pi * s[inside] / stance))
        return f

    loads = []
    for name, on, side in (("plate1", 0.6, "right"), ("plate2", 0.6 + T, "left")):
        f = foot(on)
        cop = np.where(f[:, 2:3] > 20, 0.0, np.nan) * np.ones((1, 3))
        loads.append(PlateLoad(name, t, f, cop, np.zeros(len(t)), foot=side))
    bw = body_weight_check(ForcePlates(loads, "synthetic", up=2), None, m)
    assert bw["method"] == "two-plate steps" and len(bw["windows_s"]) == 11
    for a, b in bw["windows_s"]:  # between the first stance's end − T and the second's start + T
        assert 0.6 + stance - T - 2 * dt <= a and b <= 0.6 + 2 * T + 2 * dt
    assert abs(bw["rel_error"]) < 0.005


@needs_shared
@pytest.mark.parametrize("name", ["FunctionalWalk.c3d", "PiG_Motion3_FF.c3d"])
def test_shared_two_plate_step_windows_agree_with_steps(name):
    """On the three-plate walks, the two-plate one-step windows (each consecutive pair of plates) give the mass
    of the steps method to 0.5 %."""
    from warpgait.capture.forceplates import G, _com_dv, two_plate_step_windows
    from warpgait.capture.gaitlab import c3d_point

    path = SHARED / "c3d-gaitlab" / name
    cap, fp, com = read_c3d(path), c3d_force_plates(path), c3d_point(path, "CentreOfMass")
    steps = body_weight_check(fp, cap, com=com)
    windows = two_plate_step_windows(fp, cap)
    assert steps["method"] == "steps" and len(windows) >= 11
    t, fv = fp.plates[0].time, fp.total_vertical()
    impulse = sum(np.trapezoid(fv[a:b], t[a:b]) for a, b in windows)
    denom = sum(G * (t[b - 1] - t[a]) + _com_dv(cap, com, fp.up, t[a], t[b - 1]) for a, b in windows)
    assert impulse / denom == pytest.approx(steps["mass_from_grf_kg"], rel=0.005)


@needs_shared
def test_shared_two_plate_walk_body_weight():
    """PiG_Motion-FlatFoot-Full: two plates, one loading per foot → the two-plate step windows (not the kinematic
    window); the file's plates read ≈ 4.5 % under its mass (its static trial on the same plates: 2.6 %)."""
    path = SHARED / "c3d-gaitlab" / "PiG_Motion-FlatFoot-Full.c3d"
    from warpgait.capture.gaitlab import c3d_point

    bw = body_weight_check(c3d_force_plates(path), read_c3d(path), 47.5, com=c3d_point(path, "CentreOfMass"))
    assert bw["method"] == "two-plate steps" and -0.055 < bw["rel_error"] < -0.035
    # against the same subject's static trial on the same plates (standing on them throughout) it is within 3 %
    static = SHARED / "c3d-gaitlab" / "PiG_Calibration-FlatFoot-Full.c3d"
    standing = body_weight_check(c3d_force_plates(static), read_c3d(static), 47.5)
    assert standing["method"] == "standing" and standing["rel_error"] == pytest.approx(-0.026, abs=0.005)
    assert abs(bw["mass_from_grf_kg"] / standing["mass_from_grf_kg"] - 1) < 0.03


@needs_shared
@pytest.mark.parametrize("trc,mot", [("gait2354_subject01/subject01_walk1.trc", "gait2354_subject01/subject01_walk1_grf.mot"),
                                     ("rajagopal2016_walk/motion_capture_walk.trc", "rajagopal2016_walk/grf_walk.mot")])
def test_shared_opensim_body_weight_and_feet(trc, mot):
    cap = read_trc(SHARED / "opensim-walk" / trc)
    assert cap.frame == "y_up_floor" and cap.report["subject"]["mass_kg"] > 70
    fp = read_grf_mot(SHARED / "opensim-walk" / mot)
    file_feet = [p.foot for p in fp.plates]
    assign = assign_feet(fp, cap)
    assert [p.foot for p in fp.plates] == file_feet  # the nearest foot is the one the file names
    assert all(a["distance_m"] < a["other_m"] for a in assign)
    assert all(a["distance_m"] < 0.15 < a["other_m"] for a in assign if a["t1"] - a["t0"] > 0.1)
    bw = body_weight_check(fp, cap, cap.report["subject"]["mass_kg"])
    assert bw["method"] == "steps" and abs(bw["rel_error"]) < 0.03


def test_lower_body_marker_set_gets_a_synthesized_upper_body():
    """Plug-in Gait lower body (no trunk, head or arm markers): the trunk, head and hanging arms are placed on the
    pelvis with de Leva's proportions of the trial's own leg length, upright, all *inferred*."""
    from warpgait.capture.markers import UPPER_BODY_MM, landmarks_from_markers

    t, J, m = _walk()
    lower = {k: v for k, v in m.items() if k[1:] not in ("SHO", "ELB", "WRA", "WRB", "FIN", "FHD", "BHD")
             and k not in ("C7", "CLAV", "T10", "STRN")}
    P, st, rep = landmarks_from_markers(lower, "lower.c3d",
                                        {"LKneeWidth": KNEE_W, "RKneeWidth": KNEE_W, "LAnkleWidth": ANKLE_W,
                                         "RAnkleWidth": ANKLE_W, "MarkerDiameter": MARKER_D})
    from warpgait.capture.kinect import INDEX, INFERRED

    assert rep["upper_body"]["synthesized"] and rep["landmarks_missing"] == []
    legs = np.mean([np.linalg.norm(J[f"{S}HIP"] - J[f"{S}KNEEC"], axis=1).mean()
                    + np.linalg.norm(J[f"{S}KNEEC"] - J[f"{S}ANKC"], axis=1).mean() for S in "LR"])
    trunk = P[:, INDEX["SpineShoulder"]] - P[:, INDEX["SpineBase"]]
    np.testing.assert_allclose(np.linalg.norm(trunk, axis=1), legs * UPPER_BODY_MM["trunk"] / UPPER_BODY_MM["legs"],
                               rtol=0.02)
    assert (trunk[:, 2] / np.linalg.norm(trunk, axis=1) > 0.99).all()  # upright (Z up)
    for name in ("SpineShoulder", "Head", "ShoulderLeft", "WristRight", "HandLeft"):
        assert (st[:, INDEX[name]] == INFERRED).all(), name
    left = P[:, INDEX["ShoulderLeft"]] - P[:, INDEX["ShoulderRight"]]
    assert (left[:, 1] > 0.25).all()  # the left shoulder on the subject's left (+Y when walking along +X)
    assert (P[:, INDEX["WristLeft"], 2] < P[:, INDEX["ElbowLeft"], 2]).all()  # arms hang


def test_treadmill_walk_becomes_the_overground_walk():
    """The embedded healthy sample seen from a frame moving with it (a treadmill walk: the pelvis stays in place)
    calibrates to the overground walk: the belt speed within 10 % of the walking speed, the same frame; a trial
    that neither travels nor shows a belt is refused naming both."""
    from warpgait.capture.calibrate import calibrate
    from warpgait.capture.clean import clean
    from warpgait.capture.recording import Capture
    from warpgait.pipeline import SAMPLE_HEALTHY

    cap = clean(read_capture(SAMPLE_HEALTHY))
    ground, cal0 = calibrate(cap, 1.75)
    fwd = cal0.rotation[2]
    b, t = cap.joint("SpineBase"), cap.time
    v = float(np.dot(b[-1] - b[0], fwd) / (t[-1] - t[0]))
    moving = Capture(t, cap.positions - (t - t[0])[:, None, None] * v * fwd, cap.tracking, cap.frame,
                     cap.joint_names, "treadmill", dict(cap.report), cap.source_time)
    out, cal = calibrate(moving, 1.75)
    assert cal.treadmill_speed == pytest.approx(v, rel=0.10) and cal0.treadmill_speed == 0.0
    assert cal.to_dict()["treadmill_speed_m_s"] == pytest.approx(cal.treadmill_speed * cal.scale)
    np.testing.assert_allclose(cal.rotation, cal0.rotation, atol=0.05)
    d = out.joint("SpineBase") - ground.joint("SpineBase")
    assert np.abs(d[:, :2]).max() < 0.03  # left and up: the same walk
    speed = np.polyfit(out.time, out.joint("SpineBase")[:, 2], 1)[0]
    assert speed == pytest.approx(np.polyfit(ground.time, ground.joint("SpineBase")[:, 2], 1)[0], rel=0.10)
    still = Capture(t, np.broadcast_to(cap.positions[:1], cap.positions.shape).copy(), cap.tracking, cap.frame,
                    cap.joint_names, "static.tsv", {}, None)
    with pytest.raises(CaptureError, match=r"static\.tsv: the subject moves only 0\.00 m and its feet show no treadmill"):
        calibrate(still, 1.75)


@needs_shared
def test_shared_ground_forces_reach_the_target():
    """A treadmill trial with per-foot GRF (OpenSim subject01): the prepared capture's per-foot forces cover nearly
    every frame, carry the body weight, and the optimize target starts with them."""
    from warpgait.identify import capture_target
    from warpgait.prepare import prepare_capture

    base = SHARED / "opensim-walk" / "gait2354_subject01"
    pc = prepare_capture(base / "subject01_walk1.trc", 1.8034, 72.6, grf=base / "subject01_walk1_grf.mot")
    assert pc.calibration.treadmill_speed * pc.calibration.scale == pytest.approx(1.1, abs=0.15)
    assert min(pc.report["ground_forces"]["measured_fraction"]) > 0.9
    g = pc.ground_forces
    both = np.isfinite(g).all((1, 2))
    assert g[both][:, :, 1].sum(1).mean() == pytest.approx(72.6 * 9.81, rel=0.03)
    t = capture_target(pc, settle=0.2)
    assert t.has_ground_forces and t.grf.shape == (t.num_frames, 2, 3)
    np.testing.assert_array_equal(t.grf, g[t.meta["start_frame"]:])


def test_marker_lengths_keep_their_scale(tmp_path):
    """Gait-lab markers are in exact units: the calibration does not rescale them to the given height (a Kinect
    skeleton, whose size is nominal, is), and reports the measured stature against it."""
    from dataclasses import replace

    from warpgait.capture.calibrate import calibrate
    from warpgait.capture.clean import clean

    _, J, m = _walk()
    cap = clean(read_c3d(_write_c3d(tmp_path / "walk.c3d", m)))
    thigh = np.median(np.linalg.norm(J["LKNEEC"] - J["LHIP"], axis=1))
    out, cal = calibrate(cap, 1.60)
    assert cal.scale == 1.0
    got = np.median(np.linalg.norm(out.joint("KneeLeft") - out.joint("HipLeft"), axis=1))
    assert got == pytest.approx(thigh, abs=3e-3)
    assert cal.to_dict()["stature_error"] == pytest.approx(cal.measured_height / 1.60 - 1)
    for wrong in (0.75 * cal.measured_height, 1.3 * cal.measured_height):  # a wrong height is refused, named
        with pytest.raises(CaptureError, match=r"walk\.c3d: its markers give a stature of .* m, [+-]\d+ % of the "
                                               r"height"):
            calibrate(cap, wrong)
    kinect = replace(cap, report=dict(cap.report, format="kinect2-tsv"))
    out_k, cal_k = calibrate(kinect, 1.60)
    assert cal_k.scale == pytest.approx(1.60 / cal_k.measured_height)
    assert cal_k.to_dict()["stature_error"] == pytest.approx(0.0, abs=1e-12)
    got_k = np.median(np.linalg.norm(out_k.joint("KneeLeft") - out_k.joint("HipLeft"), axis=1))
    assert got_k == pytest.approx(thigh * cal_k.scale, abs=3e-3)
