"""Export a model to MJCF so MuJoCo loads the same bodies, inertias, joints, limits and contact geometry.

Coordinates: the MJCF keeps warpgait's Y-up world (``gravity="0 -9.81 0"``, a ground plane whose normal is +Y),
so MuJoCo's qpos/qvel are exactly warpgait's (bodies in depth-first order; a universal joint becomes two
hinges in one body, the first about the parent-side axis). Inertial parameters are explicit
(``inertiafromgeom="false"``). Contact: the model's foot contact points become small spheres that collide
with the ground plane only; the body shapes are exported as visual geoms (contype = conaffinity = 0), as in
warpgait, where only contact points touch the ground.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np

from ..model import Model, quat_to_matrix

CONTACT_SPHERE_RADIUS = 0.005  # m; MuJoCo needs a geom; its centre is raised by this radius


def _f(v) -> str:
    return " ".join(f"{float(x):.12g}" for x in np.atleast_1d(v))


def model_to_mjcf(model: Model, dt: float = 1.0 / 2400.0, gravity=(0.0, -9.81, 0.0), friction: float = 0.8,
                  ground: bool = True, contact_spheres: bool = True, limits: bool = True) -> str:
    """MJCF text of ``model`` (see the module docstring)."""
    model = model.in_dfs_order()
    root = ET.Element("mujoco", model=model.name)
    ET.SubElement(root, "compiler", angle="radian", inertiafromgeom="false", autolimits="true")
    ET.SubElement(root, "option", timestep=f"{dt:.12g}", gravity=_f(gravity), integrator="Euler")
    default = ET.SubElement(root, "default")
    ET.SubElement(default, "joint", damping="0", armature="0", limited="false")
    ET.SubElement(default, "geom", contype="0", conaffinity="0", group="1", rgba="0.7 0.7 0.75 1")
    world = ET.SubElement(root, "worldbody")
    if ground:
        ET.SubElement(world, "geom", name="ground", type="plane", size="0 0 1", zaxis="0 1 0",
                      contype="0", conaffinity="1", group="0", friction=f"{friction} 0.005 0.0001",
                      rgba="0.8 0.8 0.8 1")
    elements = {}
    for i, b in enumerate(model.bodies):
        j = b.joint
        parent_el = world if b.parent is None else elements[b.parent]
        if j.type == "free":
            el = ET.SubElement(parent_el, "body", name=b.name, pos="0 0 0")
            ET.SubElement(el, "freejoint", name=f"{b.name}_root")
        else:
            # body frame at q = 0: rotation quat_parent, origin anchor - R(quat_parent) pos_child
            pos = j.pos_parent - quat_to_matrix(j.quat_parent) @ j.pos_child
            el = ET.SubElement(parent_el, "body", name=b.name, pos=_f(pos), quat=_f(j.quat_parent))
            if j.type == "ball":
                attrs = dict(name=f"{b.name}_ball", type="ball", pos=_f(j.pos_child))
                if limits and not math.isinf(j.cone):
                    attrs.update(limited="true", range=f"0 {j.cone:.12g}")
                if j.damping:
                    attrs["damping"] = f"{j.damping:.12g}"
                ET.SubElement(el, "joint", **attrs)
            else:
                for k, axis in enumerate(j.axes):
                    attrs = dict(name=f"{b.name}_{k}", type="hinge", pos=_f(j.pos_child), axis=_f(axis))
                    if limits and not (math.isinf(j.lower[k]) and math.isinf(j.upper[k])):
                        lo = max(j.lower[k], -1e6)
                        hi = min(j.upper[k], 1e6)
                        attrs.update(limited="true", range=f"{lo:.12g} {hi:.12g}")
                    if j.damping:
                        attrs["damping"] = f"{j.damping:.12g}"
                    ET.SubElement(el, "joint", **attrs)
        ET.SubElement(el, "inertial", pos=_f(b.com), quat=_f(b.inertia_quat), mass=f"{b.mass:.12g}",
                      diaginertia=_f(b.inertia))
        for k, s in enumerate(b.shapes):
            name = f"{b.name}_shape{k}"
            if s.kind == "box":
                ET.SubElement(el, "geom", name=name, type="box", pos=_f(s.pos), quat=_f(s.quat), size=_f(s.half_extents))
            elif s.kind == "capsule":
                ET.SubElement(el, "geom", name=name, type="capsule", fromto=_f(np.concatenate([s.p0, s.p1])),
                              size=f"{s.radius:.12g}")
            else:
                ET.SubElement(el, "geom", name=name, type="sphere", pos=_f(s.pos), size=f"{s.radius:.12g}")
        if contact_spheres:
            for k, p in enumerate(np.asarray(b.contact_points).reshape(-1, 3)):
                ET.SubElement(el, "geom", name=f"{b.name}_contact{k}", type="sphere",
                              pos=_f(p + np.array([0.0, CONTACT_SPHERE_RADIUS, 0.0])),
                              size=f"{CONTACT_SPHERE_RADIUS}", contype="1", conaffinity="0", group="2",
                              friction=f"{friction} 0.005 0.0001", rgba="1 0.3 0.3 1")
        elements[b.name] = el
    ET.indent(root)
    return ET.tostring(root, encoding="unicode")


def export_mjcf(model: Model, path, **kwargs):
    """Write :func:`model_to_mjcf` to ``path`` atomically; returns the path."""
    from ..runfolder import atomic_write_text
    return atomic_write_text(path, model_to_mjcf(model, **kwargs) + "\n")
