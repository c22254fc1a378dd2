"""OpenSim export: the .osim loads in OpenSim with the same masses, COMs and inertias; a walk's .mot, read back
by OpenSim, puts every body where warpgait's forward kinematics does. The XML/format checks run without
OpenSim; the rest skip cleanly when the ``opensim`` package is missing."""

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from conftest import random_model, random_state
from scipy.spatial.transform import Rotation

from warpgait import Engine, SimOptions, standard_human
from warpgait.export.opensim import (R_GROUND_WORLD, coordinate_names, euler_body_fixed, export_model_osim,
                                     export_motion_mot, motion_coordinates, rotational_mask)
from warpgait.kinematics import forward_kinematics
from warpgait.walks import canonical_walk, walk_initial_state

POS_TOL = 1e-3  # m
ANGLE_TOL = 1e-6  # rad


def _fitted_model():
    """A 'personal' model: the standard human with weights hung off-COM (non-diagonal body-frame inertias)."""
    m = standard_human(1.75, 70.0)
    m = m.with_added_mass("shank_r", 2.3, [0.05, -0.38, 0.02])
    return m.with_added_mass("trunk", 4.0, [0.03, 0.1, -0.12])


def _random_model():
    """Random joint frames (quat_parent, pos_child), axes (non-orthogonal universal), COMs and principal axes."""
    return random_model(np.random.default_rng(7), 12)


@pytest.fixture(scope="module")
def walk():
    """Half a second (13 frames at 24 Hz) of the canonical walk from its limit-cycle state."""
    model = standard_human(1.75, 70.0)
    controller = canonical_walk()
    q0, v0 = walk_initial_state(model, controller)
    eng = Engine(model, SimOptions(), device="cpu", controller=controller)
    eng.reset(q0, v0)
    rec = eng.simulate(0.5, record_dt=1 / 24)
    return model, rec.time[0], rec.qpos[0]


# ---- without OpenSim --------------------------------------------------------------------------------------

@pytest.mark.parametrize("make", [_fitted_model, _random_model], ids=["fitted", "random"])
def test_osim_xml_well_formed(tmp_path, make):
    model = make()
    root = ET.parse(export_model_osim(model, tmp_path / "m.osim")).getroot()
    assert root.tag == "OpenSimDocument"
    bodies = root.findall("./Model/BodySet/objects/Body")
    assert [b.get("name") for b in bodies] == model.in_dfs_order().body_names
    masses = [float(b.findtext("mass")) for b in bodies]
    assert sum(masses) == pytest.approx(model.total_mass, rel=1e-12)
    joints = list(root.find("./Model/JointSet/objects"))
    assert len(joints) == len(model.bodies)
    coords = [c.get("name") for j in joints for c in j.findall("./coordinates/Coordinate")]
    assert coords == coordinate_names(model) and len(set(coords)) == len(coords)
    kinds = [j.tag for j in joints]
    assert kinds.count("BallJoint") == sum(b.joint.type == "ball" for b in model.bodies)
    assert kinds.count("CustomJoint") == len(model.bodies) - kinds.count("BallJoint")
    # every socket names an offset frame of its own joint
    for j in joints:
        frames = {f.get("name") for f in j.findall("./frames/PhysicalOffsetFrame")}
        assert {j.findtext("socket_parent_frame"), j.findtext("socket_child_frame")} <= frames


def test_standard_model_joint_mapping(tmp_path):
    root = ET.parse(export_model_osim(standard_human(1.75, 70.0), tmp_path / "m.osim")).getroot()
    kinds = [j.tag for j in root.find("./Model/JointSet/objects")]
    assert kinds.count("BallJoint") == 6 and kinds.count("CustomJoint") == 9  # root + 4 hinges + 4 universals
    assert len(coordinate_names(standard_human())) == 6 + 6 * 3 + 4 + 4 * 2


@pytest.mark.parametrize("order", ["XYZ", "ZXY"])
def test_euler_angles_reproduce_rotations(order):
    rng = np.random.default_rng(1)
    Rs = list(Rotation.random(50, random_state=rng).as_matrix())
    # the singular middle angle ±90°
    Rs += [Rotation.from_euler(order, [0.3, s * np.pi / 2, -0.7]).as_matrix() for s in (1, -1)]
    for R in Rs:
        a = euler_body_fixed(R, order)
        assert np.abs(Rotation.from_euler(order, a).as_matrix() - R).max() < 1e-12


def test_mot_header_and_table(tmp_path, walk):
    model, time, qpos = walk
    path = export_motion_mot(model, time, qpos, tmp_path / "walk.mot")
    lines = path.read_text().splitlines()
    end = lines.index("endheader")
    header = dict(line.split("=", 1) for line in lines[1:end] if "=" in line)
    labels = lines[end + 1].split("\t")
    rows = np.array([[float(x) for x in line.split("\t")] for line in lines[end + 2:]])
    assert header == {"version": "1", "nRows": str(len(time)), "nColumns": str(len(labels)), "inDegrees": "yes"}
    assert labels == ["time"] + coordinate_names(model)
    assert rows.shape == (len(time), len(labels))
    np.testing.assert_allclose(rows[:, 0], time, atol=1e-12)
    expected = motion_coordinates(model, qpos)
    rot = rotational_mask(model)
    np.testing.assert_allclose(np.radians(rows[:, 1:][:, rot]), expected[:, rot], atol=1e-9)
    np.testing.assert_allclose(rows[:, 1:][:, ~rot], expected[:, ~rot], atol=1e-9)
    # the ball joints' X-Y-Z angles stay far from their singularity (middle angle ±90°) in a walk
    ry = [i for i, n in enumerate(coordinate_names(model)) if n.endswith("_ry")]
    assert np.abs(expected[:, ry]).max() < np.radians(60)


# ---- with OpenSim -----------------------------------------------------------------------------------------

def _opensim():
    osim = pytest.importorskip("opensim")
    osim.Logger.removeFileSink()  # no opensim.log next to the loaded files
    osim.Logger.setLevelString("warn")
    return osim


def _vec(v, n=3):
    return np.array([v.get(k) for k in range(n)])


def _mat(R):
    return np.array([[R.get(r, c) for c in range(3)] for r in range(3)])


@pytest.mark.parametrize("make", [_fitted_model, _random_model], ids=["fitted", "random"])
def test_opensim_loads_mass_com_inertia(tmp_path, make):
    osim = _opensim()
    model = make().in_dfs_order()
    om = osim.Model(str(export_model_osim(model, tmp_path / "m.osim")))
    om.initSystem()
    assert om.getNumBodies() == len(model.bodies) and om.getNumJoints() == len(model.bodies)
    assert om.getNumCoordinates() == len(coordinate_names(model))
    worst = {"mass": 0.0, "com": 0.0, "inertia": 0.0}
    for b in model.bodies:
        ob = om.getBodySet().get(b.name)
        worst["mass"] = max(worst["mass"], abs(ob.getMass() - b.mass) / b.mass)
        worst["com"] = max(worst["com"], np.abs(_vec(ob.getMassCenter()) - b.com).max())
        I = ob.getInertia()
        I_os = np.zeros((3, 3))
        moments, products = _vec(I.getMoments()), _vec(I.getProducts())
        I_os[np.diag_indices(3)] = moments
        I_os[0, 1] = I_os[1, 0] = products[0]
        I_os[0, 2] = I_os[2, 0] = products[1]
        I_os[1, 2] = I_os[2, 1] = products[2]
        I_w = b.inertia_matrix()
        worst["inertia"] = max(worst["inertia"], np.abs(I_os - I_w).max() / np.abs(I_w).max())
    print(f"{make.__name__}: max relative mass error {worst['mass']:.2e}, COM {worst['com']:.2e} m, "
          f"relative inertia {worst['inertia']:.2e}")
    assert worst["mass"] <= 1e-9 and worst["com"] <= 1e-12 and worst["inertia"] <= 1e-12
    total = sum(om.getBodySet().get(i).getMass() for i in range(om.getNumBodies()))
    assert total == pytest.approx(model.total_mass, rel=1e-9)


def _read_mot(osim, path) -> tuple:
    """A .mot as OpenSim reads it: (column labels, values (F, n), in degrees?)."""
    table = osim.TimeSeriesTable(str(path))
    return (list(table.getColumnLabels()), table.getMatrix().to_numpy(),
            table.getTableMetaDataAsString("inDegrees") == "yes")


def _compare(osim, model, time, qpos, tmp_path, in_degrees) -> tuple:
    """Max body-origin position [m] and orientation [rad] differences between OpenSim, posed from the .mot as
    OpenSim reads it, and warpgait's forward kinematics of ``qpos`` (rotated into OpenSim's ground)."""
    model = model.in_dfs_order()
    om = osim.Model(str(export_model_osim(model, tmp_path / "m.osim")))
    state = om.initSystem()
    coords = om.getCoordinateSet()
    labels, values, read_degrees = _read_mot(osim, export_motion_mot(model, time, qpos, tmp_path / "m.mot",
                                                                     in_degrees=in_degrees))
    assert labels == [coords.get(i).getName() for i in range(coords.getSize())]
    assert read_degrees == in_degrees and values.shape == (len(time), len(labels))
    dp = da = 0.0
    for f in range(len(time)):
        for i, name in enumerate(labels):
            c = coords.get(name)
            v = float(values[f, i])
            if in_degrees and c.getMotionType() == osim.Coordinate.Rotational:
                v = np.radians(v)
            c.setValue(state, v, False)
        om.realizePosition(state)
        pos, rot = forward_kinematics(model, qpos[f])
        for k, b in enumerate(model.bodies):
            ob = om.getBodySet().get(b.name)
            p_os = _vec(ob.getPositionInGround(state))
            R_os = _mat(ob.getTransformInGround(state).R())
            dp = max(dp, np.abs(p_os - R_GROUND_WORLD @ pos[k]).max())
            da = max(da, Rotation.from_matrix(R_os.T @ R_GROUND_WORLD @ rot[k]).magnitude())
    return dp, da


def test_opensim_walk_motion_matches_forward_kinematics(tmp_path, walk):
    osim = _opensim()
    model, time, qpos = walk
    dp, da = _compare(osim, model, time, qpos, tmp_path, in_degrees=True)
    print(f"walk ({len(time)} frames, .mot in degrees): max position difference {dp:.2e} m, "
          f"orientation {da:.2e} rad")
    assert dp <= POS_TOL and da <= ANGLE_TOL


def test_opensim_random_model_and_poses(tmp_path):
    """General joint frames and axes, poses anywhere (radians in the .mot)."""
    osim = _opensim()
    rng = np.random.default_rng(3)
    model = _random_model()
    qpos = np.stack([random_state(rng, model)[0] for _ in range(6)])
    dp, da = _compare(osim, model, np.arange(6) * 0.01, qpos, tmp_path, in_degrees=False)
    print(f"random model (6 poses, .mot in radians): max position difference {dp:.2e} m, orientation {da:.2e} rad")
    assert dp <= POS_TOL and da <= ANGLE_TOL


def test_opensim_reads_mot_with_storage(tmp_path, walk):
    osim = _opensim()
    model, time, qpos = walk
    path = export_motion_mot(model, time, qpos, tmp_path / "walk.mot")
    sto = osim.Storage(str(path))
    assert sto.getSize() == len(time) and sto.isInDegrees()
    labels = sto.getColumnLabels()
    assert [labels.get(i) for i in range(labels.getSize())] == ["time"] + coordinate_names(model)
    t = osim.ArrayDouble()
    sto.getTimeColumn(t)
    np.testing.assert_allclose([t.get(i) for i in range(t.getSize())], time, atol=1e-12)
    # the standard OpenSim conversion to radians agrees with the exporter's own radians
    om = osim.Model(str(export_model_osim(model, tmp_path / "m.osim")))
    om.initSystem()
    om.getSimbodyEngine().convertDegreesToRadians(sto)
    expected = motion_coordinates(model, qpos)
    for f in range(len(time)):
        row = sto.getStateVector(f).getData()
        np.testing.assert_allclose([row.get(i) for i in range(row.getSize())], expected[f], atol=1e-9)


def test_opensim_capsule_geometry(tmp_path):
    """Display geometry: each capsule's Cylinder spans its end points p0 → p1 in the body frame."""
    osim = _opensim()
    model = standard_human(1.75, 70.0)
    om = osim.Model(str(export_model_osim(model, tmp_path / "m.osim")))
    om.initSystem()
    worst, n = 0.0, 0
    for b in model.bodies:
        for k, s in enumerate(b.shapes):
            if s.kind != "capsule":
                continue
            frame = osim.PhysicalOffsetFrame.safeDownCast(om.getComponent(f"/bodyset/{b.name}/{b.name}_shape{k}"))
            X = frame.findTransformInBaseFrame()
            p, axis = _vec(X.p()), _mat(X.R())[:, 1]
            h = osim.Cylinder.safeDownCast(frame.get_attached_geometry(0)).get_half_height()
            assert osim.Cylinder.safeDownCast(frame.get_attached_geometry(0)).get_radius() == s.radius
            worst = max(worst, np.abs(p - h * axis - s.p0).max(), np.abs(p + h * axis - s.p1).max())
            n += 1
    assert n == 10 and worst < 1e-12


def test_a_fallen_walk_exports_the_frames_it_simulated(tmp_path):
    """A walk pushed over is terminated and frozen: its recording's later frames repeat the fall's state and time.
    The simulated motion's .mot (`warpgait capture`, `warpgait optimize`) holds the frames up to the fall, where it
    used to stop the command with "time must be finite and strictly increasing"."""
    from warpgait.export.opensim import export_recording_mot

    model = standard_human(1.75, 70.0)
    controller = canonical_walk()
    q0, v0 = walk_initial_state(model, controller)
    eng = Engine(model, SimOptions(), device="cpu", controller=controller)
    eng.reset(q0, v0)
    force = np.zeros((1, len(model.bodies), 3))
    force[0, model.body_names.index("trunk")] = [600.0, 0.0, 0.0]  # a steady sideways shove: it falls
    eng.set_body_wrench(force, np.zeros_like(force))
    rec = eng.simulate(3.0, record_dt=1 / 24)
    n = rec.frames_simulated(0)
    assert rec.terminated[0, -1] != 0 and 1 < n < rec.num_frames
    assert np.all(np.diff(rec.time[0][:n]) > 0) and rec.time[0][n] == rec.time[0][n - 1]
    lines = export_recording_mot(model, rec, tmp_path / "fallen.mot").read_text().splitlines()
    assert f"nRows={n}" in lines
    rows = lines[lines.index("endheader") + 2:]
    assert len(rows) == n and float(rows[-1].split("\t")[0]) == pytest.approx(rec.time[0][n - 1], abs=1e-9)
