"""Body parameters for identification (founding report §3.5.1): per body, the mass and the three principal moments
of inertia, each normalized to [0, 1] between bounds.

Bounds (defaults as in the report):

* mass: [x0 − x0·2σ/(3x̄), x0 + x0·2σ/(3x̄) + w] with σ/x̄ = ``mass_cv`` (0.1: de Leva's tables give no spread;
  population studies of segment masses report coefficients of variation of about 10 %) and w the largest weight
  the experiment may hang on the body — 9.5 kg on the trunk, 2.3 kg on each shank and foot, 1.5 kg on each forearm
  and hand, else 0 (:data:`DEFAULT_ALLOWANCE`);
* inertia: each principal moment in x0 · (1 ± ``inertia_fraction``) (0.1); principal axes and COMs stay.

Options: ``mass_only`` (inertias fixed at x0), ``symmetric`` (each ``_l``/``_r`` pair shares its parameters),
``bodies`` (a subset; the others stay at x0). A parameter vector ``x`` (n,) in [0, 1] maps to per-body masses
(B,) [kg] and principal inertias (B, 3) [kg·m²] of the model's bodies; :meth:`BodyParameters.x_of` inverts it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import OptionError
from .model import Model

#: largest added weight [kg] per body (the experiment's vest, ankle and wrist weights)
DEFAULT_ALLOWANCE = {"trunk": 9.5, "shank_l": 2.3, "shank_r": 2.3, "foot_l": 2.3, "foot_r": 2.3,
                     "forearm_l": 1.5, "forearm_r": 1.5, "hand_l": 1.5, "hand_r": 1.5}


@dataclass
class ParameterSpec:
    """What is fitted, and within which bounds."""

    bodies: tuple | None = None  # None = every body
    mass_only: bool = False
    symmetric: bool = False
    mass_cv: float = 0.1
    inertia_fraction: float = 0.1
    allowance: dict = field(default_factory=lambda: dict(DEFAULT_ALLOWANCE))
    mass_bounds: dict = field(default_factory=dict)  # body → (lower, upper) [kg], replacing the default range

    def to_dict(self) -> dict:
        return {"bodies": list(self.bodies) if self.bodies else None, "mass_only": self.mass_only,
                "symmetric": self.symmetric, "mass_cv": self.mass_cv, "inertia_fraction": self.inertia_fraction,
                "allowance": dict(self.allowance), "mass_bounds": {k: list(v) for k, v in self.mass_bounds.items()}}

    @staticmethod
    def from_dict(d: dict, where: str = "[parameters]") -> "ParameterSpec":
        spec = ParameterSpec()
        for k, v in d.items():
            if k == "bodies":
                if v is not None and (not isinstance(v, (list, tuple)) or not all(isinstance(b, str) for b in v)):
                    raise OptionError(f"{where}.bodies: expected a list of body names")
                spec.bodies = tuple(v) if v else None
            elif k in ("mass_only", "symmetric"):
                if not isinstance(v, bool):
                    raise OptionError(f"{where}.{k}: expected true or false, got {v!r}")
                setattr(spec, k, v)
            elif k in ("mass_cv", "inertia_fraction"):
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v < 1:
                    raise OptionError(f"{where}.{k}: expected a number in [0, 1), got {v!r}")
                setattr(spec, k, float(v))
            elif k == "allowance":
                if not isinstance(v, dict):
                    raise OptionError(f"{where}.allowance: expected a table BODY = KG")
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


def _mirror(name: str) -> str | None:
    if name.endswith("_l"):
        return name[:-2] + "_r"
    if name.endswith("_r"):
        return name[:-2] + "_l"
    return None


class BodyParameters:
    """The map between normalized parameter vectors and the inertial parameters of ``model``'s bodies."""

    def __init__(self, model: Model, spec: ParameterSpec | None = None):
        self.model = model
        self.spec = spec = spec or ParameterSpec()
        names = model.body_names
        chosen = list(spec.bodies) if spec.bodies else list(names)
        for b in chosen + list(spec.allowance) + list(spec.mass_bounds):
            if b not in names:
                raise OptionError(f"unknown body {b!r} (bodies: {', '.join(names)})")
        self.mass0 = np.array([b.mass for b in model.bodies])
        self.inertia0 = np.array([b.inertia for b in model.bodies])
        cv = spec.mass_cv
        allow = np.array([spec.allowance.get(n, 0.0) for n in names])
        self.mass_lower = self.mass0 * (1 - 2 * cv / 3)
        self.mass_upper = self.mass0 * (1 + 2 * cv / 3) + allow
        for b, (lo, hi) in spec.mass_bounds.items():
            i = names.index(b)
            if not lo <= self.mass0[i] <= hi:
                raise OptionError(f"mass_bounds.{b}: [{lo}, {hi}] kg does not contain the start model's "
                                  f"{self.mass0[i]:.3f} kg")
            self.mass_lower[i], self.mass_upper[i] = lo, hi
        self.inertia_lower = self.inertia0 * (1 - spec.inertia_fraction)
        self.inertia_upper = self.inertia0 * (1 + spec.inertia_fraction)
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
        to [0, 1]; unfitted values stay at the start model's."""
        X = np.clip(np.atleast_2d(np.asarray(X, float)), 0.0, 1.0)
        if X.shape[1] != self.dim:
            raise OptionError(f"parameter vector of length {X.shape[1]}, expected {self.dim}")
        N = len(X)
        mass = np.broadcast_to(self.mass0, (N, len(self.mass0))).copy()
        inertia = np.broadcast_to(self.inertia0, (N,) + self.inertia0.shape).copy()
        for s, (g, k) in enumerate(self.slots):
            lo, hi = self._lohi(g, k)
            v = lo + X[:, s] * (hi - lo)
            for i in self.groups[g]:
                if k == 0:
                    mass[:, i] = v
                else:
                    inertia[:, i, k - 1] = v
        return mass, inertia

    def x_of(self, mass=None, inertia=None) -> np.ndarray:
        """The normalized vector of given masses (B,) and principal inertias (B, 3) (default the start model's)."""
        mass = self.mass0 if mass is None else np.asarray(mass, float)
        inertia = self.inertia0 if inertia is None else np.asarray(inertia, float)
        x = np.empty(self.dim)
        for s, (g, k) in enumerate(self.slots):
            lo, hi = self._lohi(g, k)
            i = self.groups[g][0]
            v = mass[i] if k == 0 else inertia[i, k - 1]
            x[s] = (v - lo) / (hi - lo)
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
