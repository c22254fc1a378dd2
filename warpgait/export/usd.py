"""USD export: the character as a UsdPhysics articulation, and recorded motions as time-sampled body transforms.

Layout (one file that usdview plays; structure from ``shared/research/usd-warp-cma-kinect-ecosystem.md`` §1)::

    /World                      defaultPrim; stage upAxis = Y, metersPerUnit = 1, kilogramsPerUnit = 1
      PhysicsScene              gravity direction (0, -1, 0), magnitude 9.81 m/s²
      Ground                    Plane (axis Y) with PhysicsCollisionAPI
      <character>               Xform
        <body> ...              flat Xforms: PhysicsRigidBodyAPI + PhysicsMassAPI (mass, diagonalInertia,
                                principalAxes, centerOfMass); xformOp:translate + xformOp:orient with a
                                default value (the rest pose: T-pose standing on the ground) and, for a motion,
                                one time sample per recorded frame; collision shapes as children. The root body
                                carries PhysicsArticulationRootAPI (floating articulation).
        joints/<body>           ball → PhysicsSphericalJoint (cone limit), hinge → PhysicsRevoluteJoint,
                                universal → PhysicsJoint (D6: translations and the third rotation locked)

Time codes are frame indices; timeCodesPerSecond = framesPerSecond = 1 / record_dt. ``pxr`` is imported
lazily so the rest of warpgait works without usd-core loaded.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..model import Model, matrix_to_quat, quat_to_matrix


def _quat_between(a, b) -> np.ndarray:
    """Shortest rotation (w, x, y, z) taking unit vector a to unit vector b."""
    a = np.asarray(a, float) / np.linalg.norm(a)
    b = np.asarray(b, float) / np.linalg.norm(b)
    c = np.cross(a, b)
    d = float(np.dot(a, b))
    if d < -1 + 1e-12:
        perp = np.cross(a, [1.0, 0, 0]) if abs(a[0]) < 0.9 else np.cross(a, [0, 1.0, 0])
        return np.array([0.0, *(perp / np.linalg.norm(perp))])
    q = np.array([1 + d, *c])
    return q / np.linalg.norm(q)


def _gf_quatf(q):
    from pxr import Gf
    return Gf.Quatf(float(q[0]), Gf.Vec3f(float(q[1]), float(q[2]), float(q[3])))


def _gf_vec3(v):
    from pxr import Gf
    return Gf.Vec3f(*[float(x) for x in v])


def _sanitize(name: str) -> str:
    out = "".join(ch if ch.isalnum() or ch == "_" else "_" for ch in name)
    return out if out and not out[0].isdigit() else f"_{out}"


def new_stage(path, fps: float | None = None, frames: int | None = None):
    """Create a Y-up, metre/kilogram stage with /World as default prim, a physics scene and a ground plane."""
    from pxr import Gf, Usd, UsdGeom, UsdPhysics

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    stage = Usd.Stage.CreateInMemory(path.name)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdPhysics.SetStageKilogramsPerUnit(stage, 1.0)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    scene = UsdPhysics.Scene.Define(stage, "/World/PhysicsScene")
    scene.CreateGravityDirectionAttr(Gf.Vec3f(0, -1, 0))
    scene.CreateGravityMagnitudeAttr(9.81)
    ground = UsdGeom.Plane.Define(stage, "/World/Ground")
    ground.CreateAxisAttr(UsdGeom.Tokens.y)
    ground.CreateWidthAttr(40.0)
    ground.CreateLengthAttr(40.0)
    UsdPhysics.CollisionAPI.Apply(ground.GetPrim())
    if fps is not None:
        stage.SetTimeCodesPerSecond(fps)
        stage.SetFramesPerSecond(fps)
        stage.SetStartTimeCode(0)
        stage.SetEndTimeCode(max((frames or 1) - 1, 0))
    stage.GetRootLayer().documentation = "written by warpgait; X left, Y up, Z forward; metres, kilograms"
    return stage


def add_character(stage, model: Model, prim_path: str = "/World/Character", rest_qpos=None,
                  body_pos=None, body_quat=None, offset=(0.0, 0.0, 0.0), physics: bool = True):
    """Add ``model`` under ``prim_path``.

    Args:
        rest_qpos: MuJoCo-layout qpos of the default (rest) pose; default T-pose on the ground.
        body_pos: (F, B, 3) recorded body positions [m] to author as time samples (frame index = time code).
        body_quat: (F, B, 4) recorded orientations (w, x, y, z).
        offset: world translation added to every body [m] (to place captured and simulated side by side).
        physics: author UsdPhysics schemas (rigid bodies, mass, joints, collision).
    """
    from pxr import Gf, Sdf, UsdGeom, UsdPhysics

    from ..kinematics import forward_kinematics
    from ..standard import standing_qpos

    model = model.in_dfs_order()
    offset = np.asarray(offset, float)
    rest = standing_qpos(model) if rest_qpos is None else np.asarray(rest_qpos, float)
    rest_pos, rest_rot = forward_kinematics(model, rest)
    UsdGeom.Xform.Define(stage, prim_path)
    body_paths = {}
    for i, b in enumerate(model.bodies):
        path = f"{prim_path}/{_sanitize(b.name)}"
        body_paths[b.name] = path
        xf = UsdGeom.Xform.Define(stage, path)
        t_op = xf.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble)
        r_op = xf.AddOrientOp(UsdGeom.XformOp.PrecisionFloat)
        t_op.Set(Gf.Vec3d(*(rest_pos[i] + offset)))
        r_op.Set(_gf_quatf(matrix_to_quat(rest_rot[i])))
        if body_pos is not None:
            for f in range(body_pos.shape[0]):
                t_op.Set(Gf.Vec3d(*[float(x) for x in body_pos[f, i] + offset]), f)
                r_op.Set(_gf_quatf(body_quat[f, i]), f)
        prim = xf.GetPrim()
        if physics:
            UsdPhysics.RigidBodyAPI.Apply(prim)
            mass = UsdPhysics.MassAPI.Apply(prim)
            mass.CreateMassAttr(float(b.mass))
            mass.CreateDiagonalInertiaAttr(_gf_vec3(b.inertia))
            mass.CreatePrincipalAxesAttr(_gf_quatf(b.inertia_quat))
            mass.CreateCenterOfMassAttr(Gf.Vec3f(*[float(x) for x in b.com]))
            if b.parent is None:
                UsdPhysics.ArticulationRootAPI.Apply(prim)
        if len(b.contact_points):
            prim.CreateAttribute("warpgait:contactPoints", Sdf.ValueTypeNames.Point3fArray).Set(
                [Gf.Vec3f(*[float(x) for x in p]) for p in b.contact_points])
        for k, s in enumerate(b.shapes):
            _add_shape(stage, f"{path}/shape{k}", s, physics)
    if physics:
        UsdGeom.Scope.Define(stage, f"{prim_path}/joints")
        for b in model.bodies:
            if b.parent is not None:
                _add_joint(stage, f"{prim_path}/joints/{_sanitize(b.name)}", b, body_paths)
    return prim_path


def _add_shape(stage, path, s, physics):
    from pxr import Gf, UsdGeom, UsdPhysics

    if s.kind == "capsule":
        g = UsdGeom.Capsule.Define(stage, path)
        axis = s.p1 - s.p0
        length = float(np.linalg.norm(axis))
        g.CreateAxisAttr(UsdGeom.Tokens.z)
        g.CreateHeightAttr(length)
        g.CreateRadiusAttr(float(s.radius))
        center, quat = 0.5 * (s.p0 + s.p1), _quat_between([0, 0, 1], axis / length)
        g.AddTranslateOp().Set(Gf.Vec3d(*center))
        g.AddOrientOp().Set(_gf_quatf(quat))
        g.CreateExtentAttr([Gf.Vec3f(-s.radius, -s.radius, -0.5 * length - s.radius),
                            Gf.Vec3f(s.radius, s.radius, 0.5 * length + s.radius)])
    elif s.kind == "box":
        g = UsdGeom.Cube.Define(stage, path)
        g.CreateSizeAttr(2.0)
        g.AddTranslateOp().Set(Gf.Vec3d(*s.pos))
        g.AddOrientOp().Set(_gf_quatf(s.quat))
        g.AddScaleOp().Set(_gf_vec3(s.half_extents))
    else:
        g = UsdGeom.Sphere.Define(stage, path)
        g.CreateRadiusAttr(float(s.radius))
        g.AddTranslateOp().Set(Gf.Vec3d(*s.pos))
        g.CreateExtentAttr([Gf.Vec3f(-s.radius), Gf.Vec3f(s.radius)])
    if physics:
        UsdPhysics.CollisionAPI.Apply(g.GetPrim())


def _add_joint(stage, path, b, body_paths):
    """Joint frames: localRot0 = quat_parent ⊗ align, localRot1 = align, where ``align`` turns the joint's
    first axis onto X (so revolute axis X, D6 rotX / rotY are the universal joint's axes)."""
    from pxr import UsdPhysics

    j = b.joint
    if j.type == "ball":
        joint = UsdPhysics.SphericalJoint.Define(stage, path)
        joint.CreateAxisAttr("X")
        if not math.isinf(j.cone):
            joint.CreateConeAngle0LimitAttr(math.degrees(j.cone))
            joint.CreateConeAngle1LimitAttr(math.degrees(j.cone))
        align = np.array([1.0, 0, 0, 0])
    elif j.type == "hinge":
        joint = UsdPhysics.RevoluteJoint.Define(stage, path)
        joint.CreateAxisAttr("X")
        align = _quat_between([1, 0, 0], j.axes[0])
        if not (math.isinf(j.lower[0]) or math.isinf(j.upper[0])):
            joint.CreateLowerLimitAttr(math.degrees(j.lower[0]))
            joint.CreateUpperLimitAttr(math.degrees(j.upper[0]))
    else:
        joint = UsdPhysics.Joint.Define(stage, path)
        # frame with X along the first axis and Y along the (orthogonalized) second axis
        x = np.asarray(j.axes[0], float)
        y = np.asarray(j.axes[1], float) - np.dot(j.axes[1], x) * x
        y /= np.linalg.norm(y)
        align = matrix_to_quat(np.stack([x, y, np.cross(x, y)], axis=1))
        prim = joint.GetPrim()
        for dof in ("transX", "transY", "transZ", "rotZ"):
            lim = UsdPhysics.LimitAPI.Apply(prim, dof)
            lim.CreateLowAttr(1.0)
            lim.CreateHighAttr(-1.0)  # low > high: locked
        for dof, k in (("rotX", 0), ("rotY", 1)):
            lim = UsdPhysics.LimitAPI.Apply(prim, dof)
            lim.CreateLowAttr(math.degrees(max(j.lower[k], -math.pi)))
            lim.CreateHighAttr(math.degrees(min(j.upper[k], math.pi)))
    joint.CreateBody0Rel().SetTargets([body_paths[b.parent]])
    joint.CreateBody1Rel().SetTargets([body_paths[b.name]])
    joint.CreateLocalPos0Attr(_gf_vec3(j.pos_parent))
    joint.CreateLocalRot0Attr(_gf_quatf(matrix_to_quat(quat_to_matrix(j.quat_parent) @ quat_to_matrix(align))))
    joint.CreateLocalPos1Attr(_gf_vec3(j.pos_child))
    joint.CreateLocalRot1Attr(_gf_quatf(align))


def save_stage(stage, path) -> Path:
    """Export the in-memory stage to ``path`` atomically (.usda text or .usdc binary by extension)."""
    from ..runfolder import atomic_write_bytes

    path = Path(path)
    if path.suffix == ".usdc":
        import tempfile
        with tempfile.TemporaryDirectory() as tmp:
            tmp_file = Path(tmp) / path.name
            stage.GetRootLayer().Export(str(tmp_file))
            return atomic_write_bytes(path, tmp_file.read_bytes())
    return atomic_write_bytes(path, stage.GetRootLayer().ExportToString().encode("utf-8"))


def export_model_usd(model: Model, path, name: str | None = None) -> Path:
    """Write the character (rest pose, UsdPhysics) to ``path``."""
    stage = new_stage(path)
    add_character(stage, model, f"/World/{_sanitize(name or model.name)}")
    return save_stage(stage, path)


def export_motion_usd(model: Model, recording, path, world=0, name: str | None = None, spacing: float = 1.0,
                      models=None) -> Path:
    """Write world ``world`` of ``recording`` (or a list of worlds, side by side ``spacing`` metres apart
    along −X, each named ``<name>_w<k>``) as time-sampled body transforms. ``models``: per-world models (for
    their masses), default ``model`` for all."""
    fps = 1.0 / recording.record_dt
    stage = new_stage(path, fps=fps, frames=recording.num_frames)
    worlds = [world] if isinstance(world, (int, np.integer)) else list(world)
    base = _sanitize(name or model.name)
    for n, w in enumerate(worlds):
        prim = f"/World/{base}" if len(worlds) == 1 else f"/World/{base}_w{w}"
        add_character(stage, model if models is None else models[w], prim, body_pos=recording.body_pos[w],
                      body_quat=recording.body_quat[w], offset=(-spacing * n, 0.0, 0.0))
    return save_stage(stage, path)
