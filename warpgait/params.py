"""Body parameters for identification (founding report §3.5.1): per body, the mass and the three principal moments
of inertia, each normalized to [0, 1] between bounds.

Bounds (defaults as in the report):

* mass: [x0 − x0·2σ/(3x̄), x0 + x0·2σ/(3x̄) + w] with σ/x̄ = ``mass_cv`` (0.1: de Leva's tables give no spread;
  population studies of segment masses report coefficients of variation of about 10 %) and w the largest weight
  the fit may add to the body, its *allowance* (:func:`resolve_allowance`): by default ``"report"`` — the report's
  w, the weights the experiment hangs (9.5 kg on the trunk, 2.3 kg on each shank, 1.5 kg on each forearm:
  :data:`REPORT_ALLOWANCE`); a table BODY = KG states other hung weights the same way; ``"weighed"``: each load site
  (:data:`LOAD_SITES`: trunk, shanks, forearms) may carry the whole weighed mass difference (person + hung weights
  − person), or, without weighed masses, up to 15 % of the body mass — for weights whose size is not known
  (measured less accurate: docs/identification.md); ``"weighed-all"``: every segment so;
* inertia: each of the three principal moments varies within ±``inertia_fraction`` (0.1) of the start's, *scaled
  with the body's mass* (a heavier segment of the same shape: the bounds move with the mass). The three
  parameters act on the principal second moments of the mass distribution, S_x = ∫x² dm etc. (I_x = S_y + S_z,
  …): S_k = S0_k · (m / m0) · (1 + f·(2x_k − 1)). Any S ≥ 0 is a physical body, so every parameter vector inside
  the bounds gives principal inertias that satisfy the triangle inequality (independent ±10 % on the moments
  themselves would not: a slender segment's I1 ≈ I2 ≫ I3 breaks I1 ≤ I2 + I3 at I1 + 10 %, I2 − 10 %).
  Principal axes and COMs stay. With ``mass_only`` the inertias follow the masses (S = S0 · m / m0).

``total_mass`` (the person's weighed mass, optional): the masses are reparameterized to sum to it exactly — the raw
masses of x are shifted by a common fraction t of their ranges, m_i = clip(raw_i + t·(hi_i − lo_i), lo_i, hi_i),
with t solved (monotone, bisection to 1e-13 kg) so that Σ m_i = total_mass; every candidate CMA-ES samples then has
the weighed mass, nothing is traded against a penalty.

Options: ``mass_only``, ``symmetric`` (each ``_l``/``_r`` pair shares its parameters), ``bodies`` (a subset; the
others stay at x0), ``allowance`` (the added-weight headroom, above; a healthy fit passes {}).
A parameter vector ``x`` (n,) in [0, 1] maps to per-body masses (B,) [kg] and principal inertias (B, 3) [kg·m²] of
the model's bodies; :meth:`BodyParameters.x_of` inverts it.

:class:`AddedMassParameters` is the other form: a base model plus point masses, each with its mass and its position
along its segment's long axis (what a hung weight is: it moves the segment's COM and adds inertia about it by the
parallel-axis theorem, which the report's form, COMs fixed and inertias ±10 %, cannot represent).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import OptionError
from .model import Model

#: largest added weight [kg] per body: the report's w — 9.5 kg for the trunk (vest), 2.3 kg for the ankles and 1.5 kg
#: for the wrists, i.e. the segments that end there (a weight strapped at an ankle or wrist is on the shank or
#: forearm: a mass at a joint moves the body exactly as the same mass just beyond it does)
REPORT_ALLOWANCE = {"trunk": 9.5, "shank_l": 2.3, "shank_r": 2.3, "forearm_l": 1.5, "forearm_r": 1.5}
DEFAULT_ALLOWANCE = REPORT_ALLOWANCE  # the ParameterSpec default ("report")
#: where load-carriage weights are worn (vest, ankle and wrist weights): the "weighed" allowance's segments
LOAD_SITES = ("trunk", "shank_l", "shank_r", "forearm_l", "forearm_r")
#: without weighed masses, the "weighed" allowance of every segment as a fraction of the body mass
UNWEIGHED_ALLOWANCE_FRACTION = 0.15


def resolve_allowance(allowance, names, body_mass: float, total_added: float | None = None) -> dict:
    """The allowance table {body: kg} of ``allowance``: a table as given; ``"report"``: :data:`REPORT_ALLOWANCE`;
    ``"weighed"``: every load site (:data:`LOAD_SITES`) in ``names`` may carry ``total_added`` [kg] (the weighed
    difference), or, without it, :data:`UNWEIGHED_ALLOWANCE_FRACTION` × ``body_mass`` — no site is capped below
    the weight that was hung on it; ``"weighed-all"``: every body in ``names`` so."""
    if isinstance(allowance, dict):
        return dict(allowance)
    if allowance == "report":
        return dict(REPORT_ALLOWANCE)
    if allowance in ("weighed", "weighed-all"):
        cap = float(total_added) if total_added and total_added > 0 else UNWEIGHED_ALLOWANCE_FRACTION * body_mass
        return {n: cap for n in names if allowance == "weighed-all" or n in LOAD_SITES}
    raise OptionError(f"[parameters].allowance: expected \"weighed\", \"weighed-all\", \"report\" or a table "
                      f"BODY = KG, got {allowance!r}")


@dataclass
class ParameterSpec:
    """What is fitted, and within which bounds."""

    bodies: tuple | None = None  # None = every body
    mass_only: bool = False
    symmetric: bool = False
    mass_cv: float = 0.1
    inertia_fraction: float = 0.1
    allowance: dict | str = "report"  # see resolve_allowance
    mass_bounds: dict = field(default_factory=dict)  # body → (lower, upper) [kg], replacing the default range

    def to_dict(self) -> dict:
        return {"bodies": list(self.bodies) if self.bodies else None, "mass_only": self.mass_only,
                "symmetric": self.symmetric, "mass_cv": self.mass_cv, "inertia_fraction": self.inertia_fraction,
                "allowance": dict(self.allowance) if isinstance(self.allowance, dict) else self.allowance,
                "mass_bounds": {k: list(v) for k, v in self.mass_bounds.items()}}

    @staticmethod
    def from_dict(d: dict, where: str = "[parameters]") -> "ParameterSpec":
        if not isinstance(d, dict):
            raise OptionError(f"{where}: expected a table (e.g. [parameters] mass_only = true), got {d!r}")
        spec = ParameterSpec()
        for k, v in d.items():
            if k == "bodies":
                if v is not None and (not isinstance(v, (list, tuple)) or not all(isinstance(b, str) for b in v)):
                    raise OptionError(f"{where}.bodies: expected a list of body names")
                if v is not None and not v:
                    raise OptionError(f"{where}.bodies: empty; name at least one body (or leave it out: all)")
                spec.bodies = tuple(v) if v else None
            elif k in ("mass_only", "symmetric"):
                if not isinstance(v, bool):
                    raise OptionError(f"{where}.{k}: expected true or false, got {v!r}")
                setattr(spec, k, v)
            elif k in ("mass_cv", "inertia_fraction"):
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v < 1:
                    raise OptionError(f"{where}.{k}: expected a number in [0, 1), got {v!r}")
                setattr(spec, k, float(v))
            elif k == "allowance" and v in ("weighed", "weighed-all", "report"):
                spec.allowance = v
            elif k == "allowance":
                if not isinstance(v, dict):
                    raise OptionError(f"{where}.allowance: expected \"weighed\", \"weighed-all\", \"report\" or a "
                                      f"table BODY = KG, got {v!r}")
                for b, kg in v.items():
                    if isinstance(kg, bool) or not isinstance(kg, (int, float)) or kg < 0 or not np.isfinite(kg):
                        raise OptionError(f"{where}.allowance.{b}: expected a mass >= 0 kg, got {kg!r}")
                spec.allowance = {b: float(kg) for b, kg in v.items()}
            elif k == "mass_bounds":
                if not isinstance(v, dict):
                    raise OptionError(f"{where}.mass_bounds: expected a table BODY = [LOWER, UPPER]")
                out = {}
                for b, lohi in v.items():
                    if (not isinstance(lohi, (list, tuple)) or len(lohi) != 2
                            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x)
                                       for x in lohi)):
                        raise OptionError(f"{where}.mass_bounds.{b}: expected [LOWER, UPPER] in kg, got {lohi!r}")
                    if not 0 < lohi[0] < lohi[1]:
                        raise OptionError(f"{where}.mass_bounds.{b}: need 0 < LOWER < UPPER, got {list(lohi)} "
                                          "(inverted or empty bounds)")
                    out[b] = (float(lohi[0]), float(lohi[1]))
                spec.mass_bounds = out
            else:
                raise OptionError(f"{where}.{k}: unknown option (options: bodies, mass_only, symmetric, mass_cv, "
                                  "inertia_fraction, allowance, mass_bounds)")
        return spec


def model_inertials(model: Model) -> tuple:
    """A model's bodies as (mass (B,) [kg], COM (B, 3) [m, body frames], inertia about the COM (B, 3, 3) [kg·m²,
    body frames])."""
    return (np.array([b.mass for b in model.bodies]), np.array([np.asarray(b.com, float) for b in model.bodies]),
            np.array([b.inertia_matrix() for b in model.bodies]))


def second_moments(inertia: np.ndarray) -> np.ndarray:
    """Principal second moments of the mass distribution (…, 3) [kg·m²], S_x = (I_y + I_z − I_x) / 2 etc., of
    principal moments of inertia (…, 3). S ≥ 0 componentwise ⇔ the moments satisfy the triangle inequality."""
    inertia = np.asarray(inertia, float)
    return 0.5 * (inertia.sum(-1, keepdims=True) - 2.0 * inertia)


def principal_from_moments(moments: np.ndarray) -> np.ndarray:
    """Principal moments of inertia (…, 3) of second moments (…, 3): I_x = S_y + S_z etc."""
    moments = np.asarray(moments, float)
    return moments.sum(-1, keepdims=True) - moments


def _mirror(name: str) -> str | None:
    if name.endswith("_l"):
        return name[:-2] + "_r"
    if name.endswith("_r"):
        return name[:-2] + "_l"
    return None


class BodyParameters:
    """The map between normalized parameter vectors and the inertial parameters of ``model``'s bodies."""

    def __init__(self, model: Model, spec: ParameterSpec | None = None, total_mass: float | None = None):
        self.model = model
        self.spec = spec = spec or ParameterSpec()
        names = model.body_names
        chosen = list(spec.bodies) if spec.bodies else list(names)
        allowance = resolve_allowance(spec.allowance, chosen, model.total_mass,
                                      None if total_mass is None else total_mass - model.total_mass)
        for b in chosen + list(allowance) + list(spec.mass_bounds):
            if b not in names:
                raise OptionError(f"unknown body {b!r} (bodies: {', '.join(names)})")
        self.mass0 = np.array([b.mass for b in model.bodies])
        self.inertia0 = np.array([b.inertia for b in model.bodies])
        cv = spec.mass_cv
        allow = np.array([allowance.get(n, 0.0) for n in names])
        self.mass_lower = self.mass0 * (1 - 2 * cv / 3)
        self.mass_upper = self.mass0 * (1 + 2 * cv / 3) + allow
        for b, (lo, hi) in spec.mass_bounds.items():
            i = names.index(b)
            if not lo <= self.mass0[i] <= hi:
                raise OptionError(f"mass_bounds.{b}: [{lo}, {hi}] kg does not contain the start model's "
                                  f"{self.mass0[i]:.3f} kg")
            self.mass_lower[i], self.mass_upper[i] = lo, hi
        self.inertia_lower = self.inertia0 * (1 - spec.inertia_fraction)  # at the start mass (describe())
        self.inertia_upper = self.inertia0 * (1 + spec.inertia_fraction)
        self.moment0 = second_moments(self.inertia0)
        if np.any(self.mass_upper <= self.mass_lower) or np.any(self.mass_lower <= 0):
            raise OptionError("parameter bounds: every mass range must be non-empty and positive "
                              f"(mass_cv = {cv}); got lower {self.mass_lower.round(3).tolist()}")
        # groups: bodies that share a parameter (a left/right pair when symmetric)
        groups, seen = [], set()
        for n in chosen:
            if n in seen:
                continue
            g = [n]
            m = _mirror(n)
            if spec.symmetric and m in names:
                g.append(m)
            seen.update(g)
            groups.append(tuple(names.index(x) for x in g))
        self.groups = groups
        self.total_mass = None
        if total_mass is not None:
            fitted = sorted({i for g in groups for i in g})
            fixed = self.mass0.sum() - self.mass0[fitted].sum()
            lo, hi = self.mass_lower[fitted].sum() + fixed, self.mass_upper[fitted].sum() + fixed
            if not (isinstance(total_mass, (int, float)) and np.isfinite(total_mass)) or not lo <= total_mass <= hi:
                raise OptionError(f"weighed total mass {total_mass!r} kg cannot be reached within the mass bounds of "
                                  f"the fitted segments ({lo:.2f}–{hi:.2f} kg)")
            self.total_mass = float(total_mass)
        kinds = ("mass",) if spec.mass_only else ("mass", "I1", "I2", "I3")
        # one parameter per (group, kind); entry k of self.slots: (group index, kind index 0 = mass, 1..3 = I_k)
        self.slots = [(g, k) for g in range(len(groups)) for k in range(len(kinds))]
        self.names = [f"{'+'.join(names[i] for i in groups[g])}:{kinds[k]}" for g, k in self.slots]
        if spec.symmetric:
            for g in groups:
                if len(g) == 2:
                    a, b = g
                    if not (np.isclose(self.mass0[a], self.mass0[b]) and np.allclose(self.inertia0[a], self.inertia0[b])):
                        raise OptionError(f"symmetric: {names[a]} and {names[b]} differ in the start model; "
                                          "symmetrize the model or fit without --symmetric")

    @property
    def dim(self) -> int:
        return len(self.slots)

    def _lohi(self, g: int, k: int) -> tuple:
        i = self.groups[g][0]
        if k == 0:
            return self.mass_lower[i], self.mass_upper[i]
        return self.inertia_lower[i, k - 1], self.inertia_upper[i, k - 1]

    def physical(self, X) -> tuple:
        """Masses (N, B) [kg] and principal inertias (N, B, 3) [kg·m²] of parameter vectors X (N, dim), clipped
        to [0, 1]; unfitted values stay at the start model's (module docstring: mass sum, inertia scaling)."""
        X = np.clip(np.atleast_2d(np.asarray(X, float)), 0.0, 1.0)
        if X.shape[1] != self.dim:
            raise OptionError(f"parameter vector of length {X.shape[1]}, expected {self.dim}")
        N = len(X)
        mass = np.broadcast_to(self.mass0, (N, len(self.mass0))).copy()
        factor = np.ones((N,) + self.inertia0.shape)  # (1 + f (2x − 1)) per second moment
        f = self.spec.inertia_fraction
        for s, (g, k) in enumerate(self.slots):
            for i in self.groups[g]:
                if k == 0:
                    mass[:, i] = self.mass_lower[i] + X[:, s] * (self.mass_upper[i] - self.mass_lower[i])
                else:
                    factor[:, i, k - 1] = 1.0 + f * (2.0 * X[:, s] - 1.0)
        if self.total_mass is not None:
            mass = self._with_total_mass(mass)
        moments = self.moment0[None] * (mass / self.mass0)[..., None] * factor
        return mass, principal_from_moments(moments)

    def _with_total_mass(self, mass: np.ndarray) -> np.ndarray:
        """Shift the fitted masses by t·(upper − lower), clipped to the bounds, with t such that each row sums to
        ``total_mass`` (Σ is continuous and non-decreasing in t; bisection)."""
        fitted = np.array(sorted({i for g in self.groups for i in g}))
        lo, hi = self.mass_lower[fitted], self.mass_upper[fitted]
        span = hi - lo
        target = self.total_mass - (self.mass0.sum() - self.mass0[fitted].sum())
        raw = mass[:, fitted]
        a = np.full(len(mass), -1.0)
        b = np.full(len(mass), 1.0)
        for _ in range(200):
            t = 0.5 * (a + b)
            s = np.clip(raw + t[:, None] * span, lo, hi).sum(1)
            low = s < target
            a = np.where(low, t, a)
            b = np.where(low, b, t)
            if np.all(b - a < 1e-15):
                break
        out = mass.copy()
        shifted = np.clip(raw + (0.5 * (a + b))[:, None] * span, lo, hi)
        # the last ulp: spread the remaining residual over the segments that are not at a bound
        resid = target - shifted.sum(1)
        free = (shifted > lo + 1e-12) & (shifted < hi - 1e-12)
        n_free = np.maximum(free.sum(1), 1)
        shifted = shifted + free * (resid / n_free)[:, None]
        out[:, fitted] = shifted
        return out

    def x_of(self, mass=None, inertia=None) -> np.ndarray:
        """The normalized vector of given masses (B,) and principal inertias (B, 3) (default the start model's)."""
        mass = self.mass0 if mass is None else np.asarray(mass, float)
        inertia = self.inertia0 if inertia is None else np.asarray(inertia, float)
        x = np.empty(self.dim)
        moments = second_moments(inertia)
        f = self.spec.inertia_fraction
        for s, (g, k) in enumerate(self.slots):
            i = self.groups[g][0]
            if k == 0:
                lo, hi = self._lohi(g, k)
                x[s] = (mass[i] - lo) / (hi - lo)
            else:
                ref = self.moment0[i, k - 1] * mass[i] / self.mass0[i]
                x[s] = 0.5 if ref <= 1e-15 * max(self.moment0[i].sum(), 1e-300) or f == 0 else \
                    0.5 + (moments[i, k - 1] / ref - 1.0) / (2.0 * f)
        return x

    @property
    def x0(self) -> np.ndarray:
        return self.x_of()

    def models(self, X) -> list:
        """One :class:`Model` per parameter vector (copies of the start model with the fitted values)."""
        mass, inertia = self.physical(X)
        out = []
        for n in range(len(mass)):
            m = self.model.copy()
            for i, b in enumerate(m.bodies):
                b.mass = float(mass[n, i])
                b.inertia = inertia[n, i].copy()
            out.append(m)
        return out

    def engine_inertials(self, X) -> tuple:
        """(mass (N, B), com (N, B, 3), inertia matrices (N, B, 3, 3)) for :meth:`Engine.set_inertial`."""
        from .model import quat_to_matrix

        mass, inertia = self.physical(X)
        R = np.array([quat_to_matrix(b.inertia_quat) for b in self.model.bodies])  # (B, 3, 3)
        I = np.einsum("bij,nbj,bkj->nbik", R, inertia, R)
        com = np.broadcast_to(np.array([b.com for b in self.model.bodies]), (len(mass), len(R), 3))
        return mass, com, I

    def describe(self) -> list:
        """One dict per parameter: name, lower, upper, start value (physical units)."""
        x0 = self.x0
        out = []
        for s, (g, k) in enumerate(self.slots):
            lo, hi = self._lohi(g, k)
            out.append({"name": self.names[s], "lower": float(lo), "upper": float(hi),
                        "start": float(lo + x0[s] * (hi - lo)), "unit": "kg" if k == 0 else "kg·m²"})
        return out


def segment_end(model: Model, i: int) -> np.ndarray:
    """The distal end of body ``i``'s long axis in its body frame [m]: the child joint whose direction from the
    body origin (its own joint) lines up best with the COM, or, for a body without children (hand, foot, head),
    twice the COM (a uniform segment's far end)."""
    b = model.bodies[i]
    com = np.asarray(b.com, float)
    best, score = None, -np.inf
    for c in model.bodies:
        if c.parent == b.name:
            p = np.asarray(c.joint.pos_parent, float)
            n = np.linalg.norm(p)
            if n > 1e-9:
                s = float(np.dot(p, com)) / n if np.linalg.norm(com) > 1e-9 else n
                if s > score:
                    best, score = p, s
    return best.copy() if best is not None else 2.0 * com


def add_point_masses(mass, com, inertia, dm, pos):
    """Rigidly add point masses: base ``mass`` (B,), ``com`` (B, 3), ``inertia`` (B, 3, 3) about the COM (body
    frames); ``dm`` (N, B) [kg] at ``pos`` (N, B, 3) [m, body frame]. Returns (N, B), (N, B, 3), (N, B, 3, 3): the
    new mass, COM and inertia about the new COM (parallel-axis theorem)."""
    dm = np.asarray(dm, float)
    m_new = mass[None] + dm
    com_new = (mass[None, :, None] * com[None] + dm[..., None] * pos) / m_new[..., None]

    def shifted(m, d):
        dd = np.einsum("nbi,nbi->nb", d, d)
        return m[..., None, None] * (dd[..., None, None] * np.eye(3) - np.einsum("nbi,nbj->nbij", d, d))

    I = inertia[None] + shifted(np.broadcast_to(mass, dm.shape), com[None] - com_new) + shifted(dm, pos - com_new)
    return m_new, com_new, I


def _water_fill(raw: np.ndarray, cap: np.ndarray, total: float) -> np.ndarray:
    """min(t · raw, cap) per row with t ≥ 0 such that each row sums to ``total`` (Σ cap ≥ total; bisection on t,
    then the last rounding spread over the entries below their caps)."""
    lo = np.zeros(len(raw))
    hi = np.full(len(raw), total / np.min(raw, axis=1))  # t at which every entry reaches at least ``total``
    for _ in range(200):
        t = 0.5 * (lo + hi)
        low = np.minimum(t[:, None] * raw, cap).sum(1) < total
        lo, hi = np.where(low, t, lo), np.where(low, hi, t)
        if np.all(hi - lo <= 1e-15 * hi):
            break
    out = np.minimum(hi[:, None] * raw, cap)
    free = out < cap - 1e-12
    resid = total - out.sum(1)
    return out + free * (resid / np.maximum(free.sum(1), 1))[:, None]


#: lowest position of an added mass along its segment (fraction from the joint; see AddedMassParameters)
POSITION_MIN = 0.1


class AddedMassParameters:
    """A base model (e.g. the healthy fit) plus one point mass per body in ``bodies``: its mass Δm and its position
    s ∈ [:data:`POSITION_MIN`, 1] along the segment's long axis, from the body's joint (0) to :func:`segment_end`
    (1). A mass at a joint moves the body exactly as the same mass at the parent's far end does, so positions
    start a little past the joint: a weight at a joint is attributed to the proximal segment (an ankle weight to
    the shank, a wrist weight to the forearm), never to the foot or hand beyond it.

    Without ``total_added`` each Δm ranges over [0, allowance[body]] [kg]. With it (the weighed mass difference,
    pathological − healthy) every candidate adds exactly that: Δm_b = min(t · x_b · a_b, a_b) with a_b the body's
    allowance and t ≥ 0 solved so that Σ Δm = total_added (water-filling: no segment carries more than the largest
    weight the experiment hangs on it); when the allowances of the chosen bodies cannot hold the difference, or a
    body has none, the Δm are plain shares, total_added · x_b / Σ x (all zero: equal shares). ``positions=False``
    keeps each mass at the body's COM. Names: ``BODY:dm``, ``BODY:pos``.
    """

    def __init__(self, base: Model, bodies, allowance: dict | None = None, total_added: float | None = None,
                 positions: bool = True):
        self.model = base
        names = base.body_names
        self.bodies = list(bodies)
        if not self.bodies:
            raise OptionError("added-mass parameters: no bodies given")
        for b in self.bodies:
            if b not in names:
                raise OptionError(f"unknown body {b!r} (bodies: {', '.join(names)})")
        self.index = [names.index(b) for b in self.bodies]
        allowance = DEFAULT_ALLOWANCE if allowance is None else allowance
        self.allowance = np.array([float(allowance.get(b, 0.0)) for b in self.bodies])
        self.capped = total_added is not None and np.all(self.allowance > 0) and self.allowance.sum() >= total_added
        if total_added is None and np.any(self.allowance <= 0):
            bad = [b for b, a in zip(self.bodies, self.allowance) if a <= 0]
            raise OptionError(f"added-mass parameters: no allowance for {', '.join(bad)} (give [parameters].allowance "
                              "or the weighed masses)")
        if total_added is not None and not (np.isfinite(total_added) and total_added > 0):
            raise OptionError(f"weighed mass difference must be > 0 kg, got {total_added!r}")
        self.total_added = None if total_added is None else float(total_added)
        self.positions = positions
        self.mass0, self.com0, self.inertia_mat0 = model_inertials(base)
        self.ends = np.array([segment_end(base, i) for i in self.index])
        self.names = [f"{b}:dm" for b in self.bodies] + ([f"{b}:pos" for b in self.bodies] if positions else [])
        # start: no added mass (or equal shares of the weighed difference), each mass at its segment's COM
        k = len(self.bodies)
        along = np.array([np.dot(self.com0[i], e) / max(np.dot(e, e), 1e-12) for i, e in zip(self.index, self.ends)])
        self._x0 = np.concatenate([np.full(k, 0.5 if self.total_added else 0.0),
                                   np.clip((along - POSITION_MIN) / (1 - POSITION_MIN), 0.0, 1.0) if positions else []])

    @property
    def dim(self) -> int:
        return len(self.names)

    @property
    def x0(self) -> np.ndarray:
        return self._x0.copy()

    def added(self, X) -> tuple:
        """(Δm (N, k) [kg], positions (N, k, 3) [m, body frames]) of parameter vectors X (N, dim)."""
        X = np.clip(np.atleast_2d(np.asarray(X, float)), 0.0, 1.0)
        if X.shape[1] != self.dim:
            raise OptionError(f"parameter vector of length {X.shape[1]}, expected {self.dim}")
        k = len(self.bodies)
        share = X[:, :k]
        if self.total_added is None:
            dm = share * self.allowance
        elif self.capped:
            dm = _water_fill(np.maximum(share, 1e-12) * self.allowance, self.allowance, self.total_added)
        else:
            tot = share.sum(1, keepdims=True)
            dm = self.total_added * np.where(tot > 1e-12, share / np.maximum(tot, 1e-300), 1.0 / k)
        if self.positions:
            pos = (POSITION_MIN + (1 - POSITION_MIN) * X[:, k:, None]) * self.ends[None]
        else:
            pos = np.broadcast_to(self.com0[self.index][None], (len(X), k, 3)).copy()
        return dm, pos

    def engine_inertials(self, X) -> tuple:
        dm_k, pos_k = self.added(X)
        N, B = len(dm_k), len(self.mass0)
        dm = np.zeros((N, B))
        pos = np.broadcast_to(self.com0, (N, B, 3)).copy()
        dm[:, self.index] = dm_k
        pos[:, self.index] = pos_k
        return add_point_masses(self.mass0, self.com0, self.inertia_mat0, dm, pos)

    def physical(self, X) -> tuple:
        """Masses (N, B) [kg] and principal inertias (N, B, 3) [kg·m²] (eigenvalues about the new COMs)."""
        mass, _com, I = self.engine_inertials(X)
        return mass, np.linalg.eigvalsh(I)

    def models(self, X) -> list:
        out = []
        dm, pos = self.added(X)
        for n in range(len(dm)):
            m = self.model
            for j, b in enumerate(self.bodies):
                if dm[n, j] > 1e-12:
                    m = m.with_added_mass(b, float(dm[n, j]), pos[n, j])
            out.append(m.copy() if m is self.model else m)
        return out

    def describe(self) -> list:
        x0 = self.x0
        out = []
        for s, name in enumerate(self.names):
            j = s % len(self.bodies)
            if s < len(self.bodies):
                hi = self.total_added if self.total_added else self.allowance[j]
                start = float(self.added(x0[None])[0][0, j])
                out.append({"name": name, "lower": 0.0, "upper": float(hi), "start": start, "unit": "kg"})
            else:
                out.append({"name": name, "lower": POSITION_MIN, "upper": 1.0,
                            "start": float(POSITION_MIN + (1 - POSITION_MIN) * x0[s]),
                            "unit": "fraction of the segment from its joint"})
        return out


class CombinedParameters:
    """A body parameterization and an initial-state parameterization fitted as one vector [body | state]:
    ``engine_inertials`` and ``models`` from the first part, ``initial_state`` from the second."""

    def __init__(self, body, state):
        self.body, self.state = body, state
        self.model = body.model
        self.names = list(body.names) + [f"initial:{n}" for n in state.names]
        self.split = body.dim

    @property
    def dim(self) -> int:
        return self.body.dim + self.state.dim

    @property
    def x0(self) -> np.ndarray:
        return np.concatenate([self.body.x0, self.state.x0])

    def parts(self, X) -> tuple:
        X = np.atleast_2d(np.asarray(X, float))
        if X.shape[1] != self.dim:
            raise OptionError(f"parameter vector of length {X.shape[1]}, expected {self.dim}")
        return X[:, :self.split], X[:, self.split:]

    def engine_inertials(self, X):
        return self.body.engine_inertials(self.parts(X)[0])

    def initial_state(self, X):
        return self.state.initial_state(self.parts(X)[1])

    def models(self, X):
        return self.body.models(self.parts(X)[0])

    def describe(self) -> list:
        return self.body.describe() + [dict(d, name=f"initial:{d['name']}") for d in self.state.describe()]
