"""Interop: USD files reopen and validate; joint frames agree; MJCF loads in MuJoCo with the same physics."""

import numpy as np
import pytest

from warpgait import Engine, SimOptions, standard_human, standing_qpos
from warpgait.export.mjcf import model_to_mjcf
from warpgait.export.usd import export_model_usd, export_motion_usd

pxr = pytest.importorskip("pxr")


def _validation_errors(stage):
    from pxr import UsdValidation

    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    errors = UsdValidation.ValidationContext(validators).Validate(stage)
    return [f"{e.GetName()}: {e.GetMessage()}" for e in errors]


@pytest.fixture(scope="module")
def motion(tmp_path_factory):
    model = standard_human()
    eng = Engine(model, SimOptions(), device="cpu")
    eng.reset(standing_qpos(model))
    eng.set_pd(1000.0, 100.0)
    rec = eng.simulate(1.0)
    path = export_motion_usd(model, rec, tmp_path_factory.mktemp("usd") / "motion.usda")
    return model, rec, path


def test_model_usd_validates(tmp_path):
    from pxr import Sdf, Usd, UsdGeom, UsdPhysics

    model = standard_human()
    path = export_model_usd(model, tmp_path / "model.usda")
    stage = Usd.Stage.Open(str(path))
    assert _validation_errors(stage) == []
    assert UsdGeom.GetStageUpAxis(stage) == "Y"
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0 and UsdPhysics.GetStageKilogramsPerUnit(stage) == 1.0
    parsed = UsdPhysics.UsdPhysicsLoadStageFromPrimRange(stage, [Sdf.Path("/")])
    kinds = {str(k).split(".")[-1]: len(v[0]) for k, v in parsed.items()}
    assert kinds["RigidBody"] == 15 and kinds["Articulation"] == 1 and kinds["Scene"] == 1
    assert kinds["SphericalJoint"] == 6 and kinds["RevoluteJoint"] == 4 and kinds["D6Joint"] == 4
    pelvis = stage.GetPrimAtPath("/World/" + model.name.replace(".", "_") + "/pelvis")
    mass = UsdPhysics.MassAPI(pelvis)
    assert mass.GetMassAttr().Get() == pytest.approx(model.body("pelvis").mass, rel=1e-6)
    assert pelvis.HasAPI(UsdPhysics.ArticulationRootAPI)


def test_joint_frames_agree_at_rest(tmp_path):
    """body0 pose · local frame 0 == body1 pose · local frame 1 for every joint (no validator checks this)."""
    from pxr import Gf, Usd, UsdGeom, UsdPhysics

    path = export_model_usd(standard_human(), tmp_path / "m.usda")
    stage = Usd.Stage.Open(str(path))
    cache = UsdGeom.XformCache(Usd.TimeCode.Default())
    n = 0
    for prim in stage.Traverse():
        if not prim.IsA(UsdPhysics.Joint):
            continue
        j = UsdPhysics.Joint(prim)
        frames = []
        for rel, pos, rot in ((j.GetBody0Rel(), j.GetLocalPos0Attr(), j.GetLocalRot0Attr()),
                              (j.GetBody1Rel(), j.GetLocalPos1Attr(), j.GetLocalRot1Attr())):
            body = stage.GetPrimAtPath(rel.GetTargets()[0])
            M = cache.GetLocalToWorldTransform(body)
            local = Gf.Matrix4d().SetRotate(Gf.Quatd(rot.Get())) * Gf.Matrix4d().SetTranslate(Gf.Vec3d(pos.Get()))
            frames.append(np.array(local * M))
        np.testing.assert_allclose(frames[0], frames[1], atol=1e-6, err_msg=str(prim.GetPath()))
        n += 1
    assert n == 14


def test_motion_usd_plays_recorded_frames(motion):
    from pxr import Usd, UsdGeom

    model, rec, path = motion
    stage = Usd.Stage.Open(str(path))
    assert _validation_errors(stage) == []
    assert stage.GetTimeCodesPerSecond() == pytest.approx(24.0) and stage.GetFramesPerSecond() == pytest.approx(24.0)
    assert stage.GetStartTimeCode() == 0 and stage.GetEndTimeCode() == rec.num_frames - 1
    prim = stage.GetPrimAtPath(f"/World/{model.name.replace('.', '_')}/thigh_r")
    ops = UsdGeom.Xformable(prim).GetOrderedXformOps()
    for op in ops:
        assert op.Get() is not None, "every animated op needs a default value"
        assert op.GetNumTimeSamples() == rec.num_frames
    f = rec.num_frames - 1
    translate = np.array(ops[0].Get(f))
    np.testing.assert_allclose(translate, rec.body_pos[0, f, model.index("thigh_r")], atol=1e-9)


def test_mjcf_loads_with_same_physics():
    mujoco = pytest.importorskip("mujoco")
    model = standard_human()
    mj = mujoco.MjModel.from_xml_string(model_to_mjcf(model))
    assert mj.nq == model.nq and mj.nv == model.nv and mj.nbody == len(model.bodies) + 1
    np.testing.assert_allclose(mj.body_mass[1:], [b.mass for b in model.bodies])
    for i, b in enumerate(model.bodies):
        np.testing.assert_allclose(np.sort(mj.body_inertia[i + 1]), np.sort(b.inertia), rtol=1e-9)
    knee = mj.joint("shank_l_0")
    assert knee.range.tolist() == pytest.approx([0.0, 2.5]) and bool(mj.jnt_limited[knee.id])
    n_contact = sum(1 for g in range(mj.ngeom) if mj.geom_contype[g] == 1)
    assert n_contact == 8
