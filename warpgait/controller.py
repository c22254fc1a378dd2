"""SIMBICON controller descriptions (data only, numpy-free): states, trajectories, gains; JSON/TOML I/O.

Semantics follow Cartwheel-3d's SimBiController (``shared/research/simbicon-cartwheel-identification.md``
§A.2.2); where warpgait differs it says so here.

* **Phase**: each state has an expected ``duration`` [s]; its phase φ advances by dt / duration and every
  trajectory is evaluated at min(φ, 1). Knot abscissae are phases in [0, 1].
* **Transition** ``foot_contact``: when φ > ``min_phase`` (0.5) and the swing foot's vertical ground force
  exceeds ``min_swing_force`` (20 N), or when φ ≥ 1. ``time``: when φ ≥ 1. The next stance comes from the next
  state's ``stance`` rule: ``left``, ``right``, ``reverse`` (swap), ``same``.
* **Trajectory** of a joint: components, each a rotation about ``axis`` by
  ``angle = offset + scale·spline(φ)`` (Catmull-Rom through the knots, held constant outside them), negated when
  the stance is the side named by ``reverse_on`` — only that base angle — then plus the balance feedback
  ``cd·clamp(d·a, d_min, d_max) + cv·clamp(v·a, v_min, v_max)`` with d = COM − stance ankle and v = COM velocity,
  both in the heading frame, a = the feedback projection axis. Components compose as q = q_n ⋯ q_2 · q_1 (the
  first listed acts first, about the fixed frame's axes).
* **Frames**: ``parent`` (the child's orientation relative to its parent body) or ``character`` (relative to the
  heading frame: the pelvis's rotation about the vertical); the swing hip is always character-relative. The
  ``root`` trajectory is the pelvis's world orientation, turned by the desired heading.
* **Joint names** are the model's (``hip_l``, ``knee_r``, …) or roles resolved by the current stance:
  ``SWING_hip`` → ``hip_r`` in left stance, ``STANCE_knee`` → ``knee_l``.
* **PD**: τ = kp·(rotation error, axis·angle) − kd·ω_rel, i.e. the desired relative angular velocity is zero, as in
  Cartwheel; then scaled per axis in the child frame (``torque_scale``) and clamped per axis to ``max_torque``.
  Hinge and universal joints take the projection of this torque on their axes.
* **Hips** (SIMBICON/Cartwheel): the pelvis is PD-controlled in the world frame (gains of ``root``); the makeup
  torque −τ_root − Σ τ(joints whose parent is the pelvis) is added to the stance hip (share r = the stance foot's
  fraction of the vertical ground force) and the swing hip (1 − r); with no foot on the ground the root torque is
  off. Hip torques are clamped after the makeup.
* **Swing-foot clearance** (warpgait's addition, off by default; virtual model control as in Coros et al. 2010):
  between phases ``phase_start`` and ``phase_end`` of a state the swing foot's lowest contact point p is pulled up
  towards the height h(φ) = ``height``·sin(π·(φ − phase_start)/(phase_end − phase_start)) by the vertical force
  F = clamp(kp·(h − p_y) − kd·ṗ_y, 0, ``max_force``), realized through the swing leg's joints by the Jacobian
  transpose (τ_j = (p − o_j) × F for the ankle, knee and swing hip; the stance hip takes the pelvis's share as for
  every hip torque). A PD curve alone cannot lift a foot whose knee and ankle targets are the capture's: the
  ankle's PD is weak and the toe drags (docs/capture.md).
* **Swing lift** (``swing_lift``, warpgait's addition, off by default): the swing leg's PD *targets* follow a
  height curve h(φ) = ``height``·sin(π·(φ − phase_start)/(phase_end − phase_start)) of the swing foot's lowest
  contact point above the ground. Where the swing hip's and knee's trajectory targets would put the ankle lower
  than the curve needs (h(φ) plus the lowest point's current depth below the ankle), the ankle's target rises by
  ``weight`` of the difference at the same horizontal place (so the balance feedback's foot placement stays), and
  two-link inverse kinematics turns that into the knee's angle about its hinge and the shortest turn of the
  thigh. Joint-space targets keep the swing foot up however the pelvis sinks or tilts, so that the foot lands
  near the end of the state, not at ``min_phase`` (docs/capture.md, "The cadence").
* **Gravity compensation** (``gravity_compensation``, a fraction of the weight, off by default; Coros et al. 2010):
  the stance leg's joints (ankle, knee, hip) add the Jacobian-transpose torques of an upward virtual force of that
  fraction of the weight of every body but the stance foot, at their centre of mass, times the stance foot's
  share of the sensed vertical ground force, so that knee and ankle PD gains of a captured walk need not carry the
  body (the stance hip's own share is then replaced by the pelvis makeup, as for any hip torque).
* **Speed control** (``speed_control`` {``speed`` [m/s], ``gain`` [1/s], ``max_force`` [N]}, warpgait's addition,
  off by default; the velocity tuning of Coros et al. 2010's virtual COM force): the stance leg's joints add the
  Jacobian-transpose torques of a horizontal virtual force along the heading, ``gain`` × (``speed`` − the COM's
  forward velocity) × the mass above the stance foot, clamped to ±``max_force``, at that mass's centre, times the
  stance foot's share of the sensed vertical ground force (the gravity compensation's point and share), so that a
  walk keeps a given speed instead of the one its trajectories and feedback settle at.
* **Fade-out**: all torques scale linearly from 1 at pelvis height ``fade_start`` to 0 at ``fade_end`` [m].
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from .errors import WarpgaitError


class ControllerError(WarpgaitError):
    """An invalid controller description (names the field)."""


STANCE_RULES = ("left", "right", "reverse", "same")
TRANSITIONS = ("foot_contact", "time")
FRAMES = ("parent", "character")
ROLE_PREFIXES = ("SWING_", "STANCE_")


@dataclass
class Feedback:
    """Linear balance feedback of one component: angle += cd·clamp(d·axis) + cv·clamp(v·axis) [rad]."""

    axis: list
    cd: float = 0.0
    cv: float = 0.0
    d_min: float = -1000.0
    d_max: float = 1000.0
    v_min: float = -1000.0
    v_max: float = 1000.0


@dataclass
class Component:
    """A rotation about ``axis`` by a phase-parameterized angle [rad]."""

    axis: list
    knots: list  # [[phase, angle], ...]
    reverse_on: str | None = None  # 'left' | 'right' | None
    feedback: Feedback | None = None
    offset: float = 0.0
    scale: float = 1.0


def catmull_rom(knots, t: float) -> float:
    """Host reference of the kernel's spline: Catmull-Rom through ``knots`` [[phase, value], ...], held
    constant outside them (tangents (p[i+1] − p[i−1]) / (t[i+1] − t[i−1]), end knots repeated)."""
    ts = [k[0] for k in knots]
    ps = [k[1] for k in knots]
    n = len(ts)
    if n == 1 or t <= ts[0]:
        return float(ps[0])
    if t >= ts[-1]:
        return float(ps[-1])
    j = next(i for i in range(1, n) if ts[i] > t)
    i1, i0, i3 = j - 1, max(j - 2, 0), min(j + 1, n - 1)
    h = ts[j] - ts[i1]
    m1 = (ps[j] - ps[i0]) / max(ts[j] - ts[i0], 1e-9) * h
    m2 = (ps[i3] - ps[i1]) / max(ts[i3] - ts[i1], 1e-9) * h
    u = (t - ts[i1]) / h
    return float((2 * u**3 - 3 * u**2 + 1) * ps[i1] + (u**3 - 2 * u**2 + u) * m1 + (3 * u**2 - 2 * u**3) * ps[j]
                 + (u**3 - u**2) * m2)


@dataclass
class Trajectory:
    joint: str  # joint name, role (SWING_hip, STANCE_ankle, ...) or 'root'
    components: list
    frame: str = "parent"


@dataclass
class State:
    name: str
    duration: float
    stance: str = "reverse"
    transition: str = "foot_contact"
    next_state: str | None = None  # default: itself
    min_phase: float = 0.5
    min_swing_force: float = 20.0  # N
    trajectories: list = field(default_factory=list)


@dataclass
class Gains:
    kp: float
    kd: float
    max_torque: float = 10000.0
    torque_scale: list = field(default_factory=lambda: [1.0, 1.0, 1.0])


@dataclass
class Termination:
    """When a world stops (it is then frozen and the time and reason are recorded)."""

    #: fall when the COM is below this fraction of its initial height. 0.7: a walking COM moves ±3 % of its
    #: height, a stumble that recovers rarely goes below 0.85, and at 0.7 the character can no longer be
    #: caught; the report's 0.1 only fires when the body already lies on the floor.
    fall_com_fraction: float = 0.7
    body_contact: bool = True  #: a body other than a foot touches the ground
    max_heading_deviation: float | None = None  #: [rad] from the desired heading, e.g. 0.785 (45°)
    leg_crossing: bool = False  #: the swing ankle crosses the stance ankle's mid-line by more than 2 cm
    #: flew away (a world the dynamics threw off the ground costs what a fall does): no foot carries load for
    #: longer than this [s] (a walk always has one; a run's flight lasts ~0.1 s), or null: off
    max_airborne: float | None = 0.5
    #: flew away: the COM rises above this multiple of its initial height (a walk's COM moves ±3 %), or null: off
    rise_com_fraction: float | None = 1.5


@dataclass
class SwingClearance:
    """Swing-foot clearance force (see the module docstring); ``max_force`` 0 turns it off."""

    height: float = 0.0  #: [m] peak of the desired clearance of the swing foot's lowest contact point
    kp: float = 0.0  #: [N/m]
    kd: float = 0.0  #: [N·s/m]
    max_force: float = 0.0  #: [N] upper clamp of the (upward-only) force; 0: off
    phase_start: float = 0.05  #: phase of the state where the clearance bump starts
    phase_end: float = 0.8  #: ... and ends

    @property
    def enabled(self) -> bool:
        return self.max_force > 0


@dataclass
class SwingLift:
    """The swing leg's targets lifted by inverse kinematics (see the module docstring); ``weight`` 0 turns it off."""

    weight: float = 0.0  #: share (0…1) of the missing height the swing ankle's target rises by
    height: float = 0.0  #: [m] peak of the height curve of the swing foot's lowest contact point
    phase_start: float = 0.05  #: phase of the state where the curve starts
    phase_end: float = 0.9  #: ... and ends

    @property
    def enabled(self) -> bool:
        return self.weight > 0 and self.height > 0


@dataclass
class SpeedControl:
    """The stance leg's horizontal virtual force toward a forward speed (see the module docstring); ``gain`` or
    ``max_force`` 0 turns it off."""

    speed: float = 0.0  #: [m/s] desired forward speed of the COM along the heading
    gain: float = 0.0  #: [1/s] force per kg of the mass above the stance foot per m/s of speed error
    max_force: float = 0.0  #: [N] clamp of the force's magnitude; 0: off

    @property
    def enabled(self) -> bool:
        return self.gain > 0 and self.max_force > 0


@dataclass
class Controller:
    """A SIMBICON controller (see the module docstring for semantics)."""

    name: str
    states: list
    gains: dict  # joint name (or 'hip' for both hip_l/hip_r, 'root') -> Gains
    start_state: str | None = None
    start_stance: str = "left"
    desired_heading: float = 0.0  # [rad] about +Y; 0 = walking along +Z
    fade_start: float = 0.4  # [m] pelvis height where torques start fading
    fade_end: float = 0.2
    termination: Termination = field(default_factory=Termination)
    swing_clearance: SwingClearance = field(default_factory=SwingClearance)
    swing_lift: SwingLift = field(default_factory=SwingLift)
    gravity_compensation: float = 0.0  # fraction of the weight carried by the stance leg's virtual force (0: off)
    speed_control: SpeedControl = field(default_factory=SpeedControl)

    # ---- validation -----------------------------------------------------------------------------
    def validate(self, joint_names=None, source: str = "controller") -> "Controller":
        def err(where, msg):
            raise ControllerError(f"{source}: {where}: {msg}")

        if not self.states:
            err("states", "at least one state is needed")
        names = [s.name for s in self.states]
        for i, s in enumerate(self.states):
            w = f"states[{i}] ({s.name})"
            if names.index(s.name) != i:
                err(f"{w}.name", f"duplicate state name {s.name!r}")
            if s.stance not in STANCE_RULES:
                err(f"{w}.stance", f"expected one of {', '.join(STANCE_RULES)}, got {s.stance!r}")
            if s.transition not in TRANSITIONS:
                err(f"{w}.transition", f"expected one of {', '.join(TRANSITIONS)}, got {s.transition!r}")
            if not (_finite(s.duration) and s.duration > 0):
                err(f"{w}.duration", f"must be > 0 s, got {s.duration!r}")
            if s.next_state is not None and s.next_state not in names:
                err(f"{w}.next_state", f"unknown state {s.next_state!r}")
            if not (_finite(s.min_phase) and 0 <= s.min_phase <= 1):
                err(f"{w}.min_phase", f"must be in [0, 1], got {s.min_phase!r}")
            if not (_finite(s.min_swing_force) and s.min_swing_force >= 0):
                err(f"{w}.min_swing_force", f"must be >= 0 N, got {s.min_swing_force!r}")
            for k, t in enumerate(s.trajectories):
                tw = f"{w}.trajectories[{k}] ({t.joint})"
                if t.frame not in FRAMES:
                    err(f"{tw}.frame", f"expected one of {', '.join(FRAMES)}, got {t.frame!r}")
                if joint_names is not None:
                    resolve_joint(t.joint, "left", joint_names, where=f"{source}: {tw}.joint")
                if not t.components:
                    err(f"{tw}.components", "at least one component is needed")
                for c, comp in enumerate(t.components):
                    cw = f"{tw}.components[{c}]"
                    _check_axis(comp.axis, f"{cw}.axis", err)
                    if comp.reverse_on not in (None, "left", "right"):
                        err(f"{cw}.reverse_on", f"expected 'left', 'right' or null, got {comp.reverse_on!r}")
                    if not isinstance(comp.knots, list) or not comp.knots:
                        err(f"{cw}.knots", "need at least one [phase, angle] knot")
                    last = -math.inf
                    for n, kn in enumerate(comp.knots):
                        if not (isinstance(kn, (list, tuple)) and len(kn) == 2 and all(_finite(x) for x in kn)):
                            err(f"{cw}.knots[{n}]", f"expected [phase, angle] numbers, got {kn!r}")
                        if not (0 <= kn[0] <= 1):
                            err(f"{cw}.knots[{n}]", f"phase {kn[0]} is outside [0, 1] (phases, not seconds)")
                        if kn[0] <= last:
                            err(f"{cw}.knots[{n}]", "phases must increase")
                        last = kn[0]
                    if not (_finite(comp.offset) and _finite(comp.scale)):
                        err(f"{cw}.offset/scale", "must be finite")
                    fb = comp.feedback
                    if fb is not None:
                        _check_axis(fb.axis, f"{cw}.feedback.axis", err)
                        for key in ("cd", "cv", "d_min", "d_max", "v_min", "v_max"):
                            if not _finite(getattr(fb, key)):
                                err(f"{cw}.feedback.{key}", f"must be a finite number, got {getattr(fb, key)!r}")
                        if fb.d_min > fb.d_max or fb.v_min > fb.v_max:
                            err(f"{cw}.feedback", "min clamp above max clamp")
        if self.start_state is not None and self.start_state not in names:
            err("start_state", f"unknown state {self.start_state!r}")
        if self.start_stance not in ("left", "right"):
            err("start_stance", f"expected 'left' or 'right', got {self.start_stance!r}")
        if "root" not in self.gains:
            err("gains.root", "the pelvis (root) gains are required")
        for name, g in self.gains.items():
            w = f"gains.{name}"
            if joint_names is not None and name != "root" and name not in joint_names and not any(
                    f"{name}_{s}" in joint_names for s in ("l", "r")):
                err(w, f"unknown joint {name!r}")
            for key in ("kp", "kd", "max_torque"):
                v = getattr(g, key)
                if not (_finite(v) and v >= 0):
                    err(f"{w}.{key}", f"must be a number >= 0, got {v!r}")
            if not (isinstance(g.torque_scale, (list, tuple)) and len(g.torque_scale) == 3
                    and all(_finite(x) and x >= 0 for x in g.torque_scale)):
                err(f"{w}.torque_scale", f"expected 3 numbers >= 0, got {g.torque_scale!r}")
        if not (_finite(self.desired_heading)):
            err("desired_heading", "must be finite")
        if not (_finite(self.fade_start) and _finite(self.fade_end) and self.fade_start > self.fade_end >= 0):
            err("fade_start/fade_end", "need fade_start > fade_end >= 0 [m]")
        t = self.termination
        if not (_finite(t.fall_com_fraction) and 0 <= t.fall_com_fraction < 1):
            err("termination.fall_com_fraction", f"must be in [0, 1), got {t.fall_com_fraction!r}")
        if t.max_heading_deviation is not None and not (_finite(t.max_heading_deviation) and t.max_heading_deviation > 0):
            err("termination.max_heading_deviation", "must be > 0 rad or null")
        if t.max_airborne is not None and not (_finite(t.max_airborne) and t.max_airborne > 0):
            err("termination.max_airborne", f"must be > 0 s or null, got {t.max_airborne!r}")
        if t.rise_com_fraction is not None and not (_finite(t.rise_com_fraction) and t.rise_com_fraction > 1):
            err("termination.rise_com_fraction", f"must be > 1 or null, got {t.rise_com_fraction!r}")
        if not (_finite(self.gravity_compensation) and 0 <= self.gravity_compensation <= 2):
            err("gravity_compensation", f"must be a fraction in [0, 2], got {self.gravity_compensation!r}")
        sc = self.swing_clearance
        for key in ("height", "kp", "kd", "max_force"):
            v = getattr(sc, key)
            if not (_finite(v) and v >= 0):
                err(f"swing_clearance.{key}", f"must be a number >= 0, got {v!r}")
        if not (_finite(sc.phase_start) and _finite(sc.phase_end) and 0 <= sc.phase_start < sc.phase_end <= 1):
            err("swing_clearance.phase_start/phase_end", "need 0 <= phase_start < phase_end <= 1, got "
                f"{sc.phase_start!r}, {sc.phase_end!r}")
        sp = self.speed_control
        if not (_finite(sp.speed) and abs(sp.speed) <= 10):
            err("speed_control.speed", f"must be a speed in [-10, 10] m/s, got {sp.speed!r}")
        for key in ("gain", "max_force"):
            v = getattr(sp, key)
            if not (_finite(v) and v >= 0):
                err(f"speed_control.{key}", f"must be a number >= 0, got {v!r}")
        sl = self.swing_lift
        if not (_finite(sl.weight) and 0 <= sl.weight <= 1):
            err("swing_lift.weight", f"must be a fraction in [0, 1], got {sl.weight!r}")
        if not (_finite(sl.height) and 0 <= sl.height <= 1):
            err("swing_lift.height", f"must be in [0, 1] m, got {sl.height!r}")
        if not (_finite(sl.phase_start) and _finite(sl.phase_end) and 0 <= sl.phase_start < sl.phase_end <= 1):
            err("swing_lift.phase_start/phase_end", "need 0 <= phase_start < phase_end <= 1, got "
                f"{sl.phase_start!r}, {sl.phase_end!r}")
        return self

    def gains_for(self, joint: str) -> Gains | None:
        """Gains of a model joint: an exact entry, else the entry of its side-less name (``hip`` for ``hip_l``)."""
        if joint in self.gains:
            return self.gains[joint]
        base = joint[:-2] if joint.endswith(("_l", "_r")) else None
        return self.gains.get(base) if base else None

    def state_index(self, name: str) -> int:
        return [s.name for s in self.states].index(name)

    # ---- I/O ------------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        def comp(c):
            d = {"axis": list(c.axis), "knots": [list(k) for k in c.knots]}
            if c.reverse_on:
                d["reverse_on"] = c.reverse_on
            if c.offset:
                d["offset"] = c.offset
            if c.scale != 1.0:
                d["scale"] = c.scale
            if c.feedback:
                d["feedback"] = dict(vars(c.feedback))
            return d

        out = {
            "format": "warpgait-controller", "version": 1, "name": self.name,
            "start_state": self.start_state, "start_stance": self.start_stance,
            "desired_heading": self.desired_heading, "fade_start": self.fade_start, "fade_end": self.fade_end,
            "termination": dict(vars(self.termination)),
            "gains": {k: dict(vars(g)) for k, g in self.gains.items()},
            "states": [{"name": s.name, "duration": s.duration, "stance": s.stance, "transition": s.transition,
                        "next_state": s.next_state, "min_phase": s.min_phase, "min_swing_force": s.min_swing_force,
                        "trajectories": [{"joint": t.joint, "frame": t.frame,
                                          "components": [comp(c) for c in t.components]} for t in s.trajectories]}
                       for s in self.states],
        }
        if self.swing_clearance.enabled:  # written only when on: files without it stay as they were
            out["swing_clearance"] = dict(vars(self.swing_clearance))
        if self.swing_lift.enabled:
            out["swing_lift"] = dict(vars(self.swing_lift))
        if self.gravity_compensation:
            out["gravity_compensation"] = self.gravity_compensation
        if self.speed_control.enabled:
            out["speed_control"] = dict(vars(self.speed_control))
        return out

    @staticmethod
    def from_dict(d: dict, source: str = "controller") -> "Controller":
        def err(where, msg):
            raise ControllerError(f"{source}: {where}: {msg}")

        def obj(x, where):
            if not isinstance(x, dict):
                err(where, "expected a table/object")
            return x

        def num(x, key, where, default=None):
            v = x.get(key, default)
            if v is None and default is None:
                err(f"{where}.{key}", "missing")
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                err(f"{where}.{key}", f"expected a number, got {v!r}")
            return float(v)

        def known(x, keys, where):
            extra = set(x) - set(keys)
            if extra:
                err(where, f"unknown field(s): {', '.join(sorted(extra))}")

        obj(d, "top level")
        known(d, {"format", "version", "name", "start_state", "start_stance", "desired_heading", "fade_start",
                  "fade_end", "termination", "swing_clearance", "swing_lift", "gravity_compensation",
                  "speed_control", "gains", "states"}, "top level")
        gains = {}
        for k, g in obj(d.get("gains", {}), "gains").items():
            w = f"gains.{k}"
            obj(g, w)
            known(g, {"kp", "kd", "max_torque", "torque_scale"}, w)
            gains[k] = Gains(kp=num(g, "kp", w), kd=num(g, "kd", w), max_torque=num(g, "max_torque", w, 10000.0),
                             torque_scale=list(g.get("torque_scale", [1.0, 1.0, 1.0])))
        states = []
        states_in = d.get("states")
        if not isinstance(states_in, list):
            err("states", "expected a list of states")
        for i, s in enumerate(states_in):
            w = f"states[{i}]"
            obj(s, w)
            known(s, {"name", "duration", "stance", "transition", "next_state", "min_phase", "min_swing_force",
                      "trajectories"}, w)
            trajs = []
            for k, t in enumerate(s.get("trajectories", [])):
                tw = f"{w}.trajectories[{k}]"
                obj(t, tw)
                known(t, {"joint", "frame", "components"}, tw)
                if not isinstance(t.get("joint"), str):
                    err(f"{tw}.joint", "expected a joint name")
                comps = []
                for c, cd in enumerate(t.get("components", [])):
                    cw = f"{tw}.components[{c}]"
                    obj(cd, cw)
                    known(cd, {"axis", "knots", "reverse_on", "feedback", "offset", "scale"}, cw)
                    fb = None
                    if cd.get("feedback") is not None:
                        f = obj(cd["feedback"], f"{cw}.feedback")
                        known(f, {"axis", "cd", "cv", "d_min", "d_max", "v_min", "v_max"}, f"{cw}.feedback")
                        fb = Feedback(axis=f.get("axis"), cd=num(f, "cd", f"{cw}.feedback", 0.0),
                                      cv=num(f, "cv", f"{cw}.feedback", 0.0),
                                      d_min=num(f, "d_min", f"{cw}.feedback", -1000.0),
                                      d_max=num(f, "d_max", f"{cw}.feedback", 1000.0),
                                      v_min=num(f, "v_min", f"{cw}.feedback", -1000.0),
                                      v_max=num(f, "v_max", f"{cw}.feedback", 1000.0))
                    knots = cd.get("knots")
                    comps.append(Component(axis=cd.get("axis"), knots=knots if isinstance(knots, list) else knots,
                                           reverse_on=cd.get("reverse_on"), feedback=fb,
                                           offset=num(cd, "offset", cw, 0.0), scale=num(cd, "scale", cw, 1.0)))
                trajs.append(Trajectory(joint=t["joint"], frame=t.get("frame", "parent"), components=comps))
            if not isinstance(s.get("name"), str):
                err(f"{w}.name", "expected a string")
            states.append(State(name=s["name"], duration=num(s, "duration", w), stance=s.get("stance", "reverse"),
                                transition=s.get("transition", "foot_contact"), next_state=s.get("next_state"),
                                min_phase=num(s, "min_phase", w, 0.5),
                                min_swing_force=num(s, "min_swing_force", w, 20.0), trajectories=trajs))
        term = Termination()
        if "termination" in d:
            t = obj(d["termination"], "termination")
            known(t, set(vars(term)), "termination")
            for k, v in t.items():
                setattr(term, k, v)
        def numeric_section(key: str, section):
            """``section`` (a dataclass of numbers) with the fields of ``d[key]``, when present."""
            if d.get(key) is not None:
                given = obj(d[key], key)
                known(given, set(vars(section)), key)
                for k in given:
                    setattr(section, k, num(given, k, key))
            return section

        clearance = numeric_section("swing_clearance", SwingClearance())
        lift = numeric_section("swing_lift", SwingLift())
        speed = numeric_section("speed_control", SpeedControl())
        c = Controller(name=str(d.get("name", "controller")), states=states, gains=gains,
                       start_state=d.get("start_state"), start_stance=d.get("start_stance", "left"),
                       desired_heading=num(d, "desired_heading", "top level", 0.0),
                       fade_start=num(d, "fade_start", "top level", 0.4), fade_end=num(d, "fade_end", "top level", 0.2),
                       termination=term, swing_clearance=clearance, swing_lift=lift,
                       gravity_compensation=num(d, "gravity_compensation", "top level", 0.0),
                       speed_control=speed)
        return c.validate(source=source)

    def save(self, path) -> Path:
        from .runfolder import atomic_write_text

        return atomic_write_text(path, json.dumps(self.to_dict(), indent=1) + "\n")

    @staticmethod
    def load(path) -> "Controller":
        """Read a controller from ``.json`` or ``.toml``."""
        from .textfiles import read_structured

        d = read_structured(path, ControllerError, "controller file")
        return Controller.from_dict(d, source=str(path))


def resolve_joint(name: str, stance: str, joint_names, where: str = "joint") -> str:
    """Model joint name of ``name`` for a ``stance`` ('left' or 'right'): roles SWING_x / STANCE_x map to x_l/x_r."""
    for prefix in ROLE_PREFIXES:
        if name.startswith(prefix):
            base = name[len(prefix):]
            side = ("r" if stance == "left" else "l") if prefix == "SWING_" else ("l" if stance == "left" else "r")
            resolved = f"{base}_{side}"
            if resolved not in joint_names:
                raise ControllerError(f"{where}: role {name!r} needs joints {base}_l and {base}_r in the model")
            return resolved
    if name not in joint_names and name != "root":
        raise ControllerError(f"{where}: unknown joint {name!r} (joints: {', '.join(joint_names)})")
    return name


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _check_axis(axis, where, err):
    if not (isinstance(axis, (list, tuple)) and len(axis) == 3 and all(_finite(a) for a in axis)):
        err(where, f"expected 3 numbers, got {axis!r}")
    if math.sqrt(sum(a * a for a in axis)) < 1e-9:
        err(where, "zero-length axis")
