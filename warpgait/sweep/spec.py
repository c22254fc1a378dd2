"""The sweep file: a TOML table of fits (docs/sweep.md).

    [sweep]                  # how the sweep runs
    name = "noisy-twins"
    kind = "twin"            # twin | optimize | convert
    [base]                   # parameters every fit shares (the kind's, see FIT_PARAMETERS)
    noise_cm = 1.5
    [base.config]            # an IdentifyConfig table (twin, optimize), as `warpgait optimize --config`
    duration = 4.0
    [axes]                   # the fits are the product of the axes …
    case = ["shank", "trunk"]
    seed = [0, 1, 2]
    [[fits]]                 # … and/or an explicit list
    case = "all"
    seed = 7

Every error is one :class:`~warpgait.errors.OptionError` line naming the file and the field. Nothing here imports
Ray or Warp: a sweep file is checked completely before any work starts.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..arguments import merge_dicts
from ..errors import OptionError, WarpgaitError

KINDS = ("twin", "optimize", "convert")

#: [sweep] options: name → (default, description)
SWEEP_OPTIONS = {
    "name": (None, "the sweep's name (default: the file's stem)"),
    "kind": (None, "what every fit is: twin, optimize or convert (required)"),
    "out": (None, "sweep folder (default usd_out/sweep-<name>; relative to the working directory)"),
    "retries": (2, "times a fit whose worker died (killed, out of memory, node lost) is started again"),
    "retry_errors": (False, "also retry fits that raised an error (default: an error is final)"),
    "cpus_per_fit": (1, "CPU cores each fit asks Ray for"),
    "threads": (None, "CPU threads of each fit's batches (WARPGAIT_CPU_THREADS; default: cpus_per_fit)"),
    "device": ("cpu", "cpu or cuda (cuda: each fit asks Ray for gpus_per_fit GPUs)"),
    "gpus_per_fit": (1.0, "GPUs each fit asks for with device = cuda; a fraction packs several fits on a GPU"),
    "pack": (1, "fits per task, run in lockstep in one process (warpgait.lockstep: their batches share "
                "simulations; for filling a GPU); a task asks for one fit's CPUs and GPUs"),
    "metric": (None, "table column plotted per axis (default: the kind's, see DEFAULT_METRIC)"),
    "progress_interval": (10.0, "seconds between progress lines"),
}

#: per kind, the parameters a fit takes: name → (default, description)
FIT_PARAMETERS = {
    "twin": {
        "case": (None, "a named weight case (TWIN_CASES), or give add_mass"),
        "add_mass": (None, "the hidden truth: list of 'BODY=KG[@X,Y,Z]' (as --add-mass)"),
        "noise_cm": (0.0, "synthetic Kinect noise [cm] (0: exact targets)"),
        "seed": (0, "the twin's seed (its capture noise and the CMA-ES seed offset)"),
        "reference": (None, "healthy or start (default: healthy with noise, else start)"),
        "initial": (None, "capture or truth (default: capture with noise, else truth)"),
        "weighed": (True, "give the fits the weighed total masses"),
        "healthy_model": (None, "a healthy fit already made (model JSON) to explain the weighted walk from, instead "
                                "of fitting the healthy twin (reference = healthy)"),
        "height": (1.75, "standard model height [m]"),
        "mass": (70.0, "standard model body mass [kg]"),
        "config": ({}, "IdentifyConfig table (cma, parameters, loss sub-tables)"),
    },
    "optimize": {
        "healthy": (None, "healthy capture file (or list: sensors of one walk); none in single-capture mode"),
        "pathological": (None, "pathological capture file (or list), required"),
        "height": (None, "the person's height [m], required"),
        "mass": (None, "the person's body mass [kg], required"),
        "sex": ("male", "male or female (de Leva table)"),
        "mode": ("two-capture", "two-capture or single-capture"),
        "controller": (None, "walk, fwalk or a controller file (default: converted from the healthy capture)"),
        "weighed": (None, "table {healthy = kg, pathological = kg} of weighed total masses"),
        "config": ({}, "IdentifyConfig table (as warpgait optimize --config)"),
    },
    "convert": {
        "file": (None, "capture file (or list: sensors of one walk, fused), required"),
        "height": (None, "the person's height [m], required"),
        "mass": (None, "the person's body mass [kg], required"),
        "sex": ("male", "male or female"),
        "dt": (1 / 24, "resampling interval [s]"),
        "cutoff": (2.0, "low-pass of joint rotations [Hz]"),
        "iterations": (6, "iterative-learning iterations"),
        "calibration_generations": (20, "generations of the walk calibration (0: off)"),
        "extra_seconds": (10.0, "simulated beyond the capture's end [s]"),
        "denoise": (True, "the noise-adaptive filter of joint rotations"),
    },
}

#: the column each kind plots per axis when [sweep] metric is not given
DEFAULT_METRIC = {"twin": "max_error_kg", "optimize": "largest_abs_dmass_kg", "convert": "tracking_rms_mean_rad"}


@dataclass
class Fit:
    """One fit of a sweep: its id (its folder's name), its axis labels, its resolved parameters."""

    id: str
    labels: dict
    params: dict

    def digest(self, kind: str) -> str:
        """A hash of what defines the fit's result (kind and parameters): a fit folder made with another one is
        never taken for this fit's."""
        text = json.dumps({"kind": kind, "params": self.params}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass
class SweepSpec:
    name: str
    kind: str
    options: dict
    fits: list
    axes: dict = field(default_factory=dict)  # axis → [labels] in order (the product axes)
    source: str | None = None  # the file, or None for a dict
    raw: dict = field(default_factory=dict)

    @property
    def metric(self) -> str:
        return self.options["metric"] or DEFAULT_METRIC[self.kind]


def _where(src: str | None, key: str) -> str:
    return f"{src}: {key}" if src else key


def _number(v, where: str, low: float | None = None, whole: bool = False, low_open: bool = False):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise OptionError(f"{where}: expected a number, got {v!r}")
    if whole and int(v) != v:
        raise OptionError(f"{where}: expected a whole number, got {v!r}")
    if low is not None and (v <= low if low_open else v < low):
        raise OptionError(f"{where}: expected a number {'>' if low_open else '>='} {low:g}, got {v!r}")
    return int(v) if whole else v


def load_spec(spec, out=None) -> SweepSpec:
    """A checked :class:`SweepSpec` from a TOML file path or a dict (the file's tables)."""
    import tomllib

    src = None
    base_dir = Path.cwd()
    if isinstance(spec, (str, Path)):
        path = Path(spec)
        src = str(path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as e:
            raise OptionError(f"{path}: cannot read the sweep file ({e.strerror or e})") from None
        try:
            raw = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise OptionError(f"{path}: not valid TOML ({e})") from None
        base_dir = path.resolve().parent
        default_name = path.stem
    elif isinstance(spec, dict):
        raw = copy.deepcopy(spec)
        default_name = "sweep"
    else:
        raise OptionError(f"sweep spec: expected a TOML file path or a dict, got {type(spec).__name__}")
    unknown = [k for k in raw if k not in ("sweep", "base", "axes", "fits")]
    if unknown:
        raise OptionError(f"{_where(src, unknown[0])}: unknown table (tables: sweep, base, axes, fits)")
    sweep = raw.get("sweep")
    if not isinstance(sweep, dict):
        raise OptionError(f"{_where(src, '[sweep]')}: missing (it needs at least kind = \"twin\", \"optimize\" or "
                          "\"convert\")")
    options = {k: d for k, (d, _) in SWEEP_OPTIONS.items()}
    for k, v in sweep.items():
        w = _where(src, f"[sweep].{k}")
        if k not in SWEEP_OPTIONS:
            raise OptionError(f"{w}: unknown option (options: {', '.join(SWEEP_OPTIONS)})")
        if k in ("name", "out", "metric"):
            if not isinstance(v, str) or not v.strip():
                raise OptionError(f"{w}: expected a non-empty string, got {v!r}")
        elif k == "kind":
            if v not in KINDS:
                raise OptionError(f"{w}: expected one of {', '.join(KINDS)}, got {v!r}")
        elif k == "retries":
            v = _number(v, w, 0, whole=True)
        elif k == "retry_errors":
            if not isinstance(v, bool):
                raise OptionError(f"{w}: expected true or false, got {v!r}")
        elif k == "cpus_per_fit":
            v = _number(v, w, 0, low_open=True)
        elif k in ("threads", "pack"):
            v = _number(v, w, 1, whole=True)
        elif k == "device":
            v = check_device(v, w)
        elif k == "gpus_per_fit":
            v = check_gpus(v, w)
        elif k == "progress_interval":
            v = _number(v, w, 0, low_open=True)
        options[k] = v
    if options["kind"] is None:
        raise OptionError(f"{_where(src, '[sweep].kind')}: missing (twin, optimize or convert)")
    kind = options["kind"]
    name = options["name"] or default_name
    if not re.fullmatch(r"[A-Za-z0-9._-]+", name):
        raise OptionError(f"{_where(src, '[sweep].name')}: use letters, digits, '.', '_' and '-' only, got {name!r}")
    options["name"] = name
    if out is not None:
        options["out"] = str(out)
    base = raw.get("base", {})
    if not isinstance(base, dict):
        raise OptionError(f"{_where(src, '[base]')}: expected a table of fit parameters, got {base!r}")
    _check_keys(base, kind, _where(src, "[base]"))
    axes_raw = raw.get("axes", {})
    if not isinstance(axes_raw, dict):
        raise OptionError(f"{_where(src, '[axes]')}: expected a table axis = [values], got {axes_raw!r}")
    axes, axis_values = {}, []
    for axis, values in axes_raw.items():
        w = _where(src, f"[axes].{axis}")
        if not isinstance(values, list) or not values:
            raise OptionError(f"{w}: expected a non-empty list of values, got {values!r}")
        items = []
        for i, v in enumerate(values):
            if isinstance(v, dict):
                label = v.get("label", f"{axis}{i}")
                params = {k: x for k, x in v.items() if k != "label"}
                _check_keys(params, kind, f"{w}[{i}]")
            else:
                if axis.split(".")[0] not in FIT_PARAMETERS[kind]:
                    raise OptionError(f"{w}: not a parameter of a {kind} fit (parameters: "
                                      f"{', '.join(FIT_PARAMETERS[kind])}; a dotted name such as config.cma.popsize "
                                      "sets a field of one)")
                label, params = v, _dotted(axis, v)
            items.append((_label(label), params))
        labels = [lab for lab, _ in items]
        if len(set(labels)) != len(labels):
            dup = next(lab for lab in labels if labels.count(lab) > 1)
            raise OptionError(f"{w}: two values have the label {dup!r} (give each table value its own label)")
        axes[axis] = labels
        axis_values.append((axis, items))
    fits = []
    if axis_values:
        for combo in itertools.product(*(items for _, items in axis_values)):
            params = copy.deepcopy(base)
            labels = {}
            for (axis, _), (label, p) in zip(axis_values, combo):
                params = merge_dicts(params, p)
                labels[axis] = label
            fits.append(Fit(_fit_id(labels), labels, params))
    explicit = raw.get("fits", [])
    if not isinstance(explicit, list) or not all(isinstance(f, dict) for f in explicit):
        raise OptionError(f"{_where(src, '[[fits]]')}: expected an array of tables ([[fits]] entries)")
    for i, entry in enumerate(explicit):
        w = _where(src, f"[[fits]][{i}]")
        entry = dict(entry)
        fid = entry.pop("id", None)
        if fid is not None and (not isinstance(fid, str) or not re.fullmatch(r"[A-Za-z0-9._=,+-]+", fid)):
            raise OptionError(f"{w}.id: use letters, digits and . _ = , + - only, got {fid!r}")
        _check_keys(entry, kind, w)
        labels = {k: _label(v) for k, v in entry.items() if not isinstance(v, (dict, list))}
        fits.append(Fit(fid or _fit_id(labels) or f"fit{i}", labels, merge_dicts(copy.deepcopy(base), entry)))
    if not fits:
        raise OptionError(f"{src or 'sweep spec'}: no fits (give [axes] or [[fits]])")
    seen = {}
    for f in fits:
        if f.id in seen:
            raise OptionError(f"{src or 'sweep spec'}: two fits have the id {f.id!r} (give [[fits]] entries an id)")
        seen[f.id] = f
    for f in fits:
        f.params = resolve_params(kind, f.params, _where(src, f"fits[{f.id}]"), base_dir)
    return SweepSpec(name, kind, options, fits, axes, src, raw)


def check_device(v, where: str) -> str:
    if v not in ("cpu", "cuda"):
        raise OptionError(f"{where}: expected cpu or cuda, got {v!r}")
    return v


def check_gpus(v, where: str) -> float:
    v = _number(v, where, 0, low_open=True)
    if v > 1 and int(v) != v:
        raise OptionError(f"{where}: expected a fraction of one GPU in (0, 1] or a whole number of GPUs, got {v!r}")
    return float(v)


def _label(v) -> str:
    return v if isinstance(v, str) else json.dumps(v)


def _fit_id(labels: dict) -> str:
    return ",".join(f"{k}={re.sub(r'[^A-Za-z0-9._+-]+', '-', str(v))}" for k, v in labels.items())


def _dotted(key: str, value) -> dict:
    """'config.cma.popsize', 8 → {'config': {'cma': {'popsize': 8}}}."""
    out = value
    for part in reversed(key.split(".")):
        out = {part: out}
    return out


def _check_keys(params: dict, kind: str, where: str) -> None:
    known = FIT_PARAMETERS[kind]
    for k in params:
        if k not in known:
            raise OptionError(f"{where}.{k}: not a parameter of a {kind} fit (parameters: {', '.join(known)})")


def _files(v, where: str, base_dir: Path) -> list:
    vals = [v] if isinstance(v, str) else v
    if not isinstance(vals, list) or not vals or not all(isinstance(x, str) and x for x in vals):
        raise OptionError(f"{where}: expected a file name or a list of file names, got {v!r}")
    out = []
    for x in vals:
        p = Path(x) if Path(x).is_absolute() else base_dir / x
        if not p.is_file():
            raise OptionError(f"{where}: capture file not found: {p}")
        out.append(str(p.resolve()))
    return out


def resolve_params(kind: str, given: dict, where: str, base_dir: Path) -> dict:
    """The fit's parameters with defaults filled in and each one checked; file names made absolute (relative ones
    are relative to the sweep file's folder)."""
    from ..identify import IdentifyConfig

    p = {k: copy.deepcopy(d) for k, (d, _) in FIT_PARAMETERS[kind].items()}
    p.update(copy.deepcopy(given))
    if "config" in p:
        try:
            IdentifyConfig.from_dict(p["config"], f"{where}.config")
        except OptionError:
            raise
        if p["config"].get("device") is not None:
            raise OptionError(f"{where}.config.device: set the device for the whole sweep ([sweep].device or "
                              "--device), not per fit")
    if kind == "twin":
        from .fits import TWIN_CASES

        if (p["case"] is None) == (p["add_mass"] is None):
            raise OptionError(f"{where}: give exactly one of case (one of {', '.join(TWIN_CASES)}) and add_mass")
        if p["case"] is not None and p["case"] not in TWIN_CASES:
            raise OptionError(f"{where}.case: unknown case {p['case']!r} (cases: {', '.join(TWIN_CASES)})")
        if p["add_mass"] is not None:
            from ..arguments import parse_add_mass
            from ..standard import standard_human

            if not isinstance(p["add_mass"], list) or not p["add_mass"] or not all(
                    isinstance(a, str) for a in p["add_mass"]):
                raise OptionError(f"{where}.add_mass: expected a list of 'BODY=KG[@X,Y,Z]', got {p['add_mass']!r}")
            names = standard_human().body_names
            for a in p["add_mass"]:
                try:
                    body = parse_add_mass(a)[0]
                except OptionError as e:
                    raise OptionError(f"{where}.add_mass: {str(e).removeprefix('--add-mass: ')}") from None
                if body not in names:
                    raise OptionError(f"{where}.add_mass: unknown body {body!r} (bodies: {', '.join(names)})")
        n = _number(p["noise_cm"], f"{where}.noise_cm", 0)
        if n > 20:
            raise OptionError(f"{where}.noise_cm: expected a landmark noise in 0–20 cm, got {n!r}")
        p["seed"] = _number(p["seed"], f"{where}.seed", 0, whole=True)
        for k, choices in (("reference", ("healthy", "start")), ("initial", ("capture", "truth"))):
            if p[k] is not None and p[k] not in choices:
                raise OptionError(f"{where}.{k}: expected {' or '.join(choices)}, got {p[k]!r}")
        p["reference"] = p["reference"] or ("healthy" if p["noise_cm"] > 0 else "start")
        p["initial"] = p["initial"] or ("capture" if p["noise_cm"] > 0 else "truth")
        if not isinstance(p["weighed"], bool):
            raise OptionError(f"{where}.weighed: expected true or false, got {p['weighed']!r}")
        if p["healthy_model"] is not None:
            from ..model import Model

            if p["reference"] != "healthy":
                raise OptionError(f"{where}.healthy_model: needs reference = \"healthy\" (got {p['reference']!r})")
            if not isinstance(p["healthy_model"], str):
                raise OptionError(f"{where}.healthy_model: expected a model file name, got {p['healthy_model']!r}")
            f = Path(p["healthy_model"]) if Path(p["healthy_model"]).is_absolute() else base_dir / p["healthy_model"]
            if not f.is_file():
                raise OptionError(f"{where}.healthy_model: model file not found: {f}")
            try:
                Model.load_json(f)
            except WarpgaitError as e:
                raise OptionError(f"{where}.healthy_model: {e}") from None
            p["healthy_model"] = str(f.resolve())
        _range(p["height"], f"{where}.height", 0.5, 2.6, "m")
        _range(p["mass"], f"{where}.mass", 10, 300, "kg")
    elif kind == "optimize":
        if p["mode"] not in ("two-capture", "single-capture"):
            raise OptionError(f"{where}.mode: expected two-capture or single-capture, got {p['mode']!r}")
        for k in ("pathological",) + (("healthy",) if p["mode"] == "two-capture" else ()):
            if p[k] is None:
                raise OptionError(f"{where}.{k}: missing (a capture file)")
        for k in ("healthy", "pathological"):
            if p[k] is not None:
                files = _files(p[k], f"{where}.{k}", base_dir)
                p[k] = files[0] if len(files) == 1 else files
        _person(p, where)
        if p["controller"] is not None:
            if not isinstance(p["controller"], str):
                raise OptionError(f"{where}.controller: expected walk, fwalk or a file, got {p['controller']!r}")
            from ..walks import BUILTIN

            if p["controller"] not in BUILTIN:
                p["controller"] = _files(p["controller"], f"{where}.controller", base_dir)[0]
        if p["weighed"] is not None:
            from ..pipeline import _check_weighed

            p["weighed"] = _check_weighed(p["weighed"], p["mass"], where=f"{where}.weighed")
    else:  # convert
        p["file"] = _files(p["file"], f"{where}.file", base_dir)
        _person(p, where)
        p["dt"] = _number(p["dt"], f"{where}.dt", 0, low_open=True)
        if not 0.005 <= p["dt"] <= 0.5:
            raise OptionError(f"{where}.dt: {p['dt']} s is outside 0.005–0.5 s")
        p["cutoff"] = _number(p["cutoff"], f"{where}.cutoff", 0, low_open=True)
        p["iterations"] = _number(p["iterations"], f"{where}.iterations", 0, whole=True)
        p["calibration_generations"] = _number(p["calibration_generations"], f"{where}.calibration_generations", 0,
                                               whole=True)
        p["extra_seconds"] = _number(p["extra_seconds"], f"{where}.extra_seconds", 0)
        if not isinstance(p["denoise"], bool):
            raise OptionError(f"{where}.denoise: expected true or false, got {p['denoise']!r}")
    return p


def _range(v, where: str, lo: float, hi: float, unit: str) -> None:
    _number(v, where)
    if not lo < v < hi:
        raise OptionError(f"{where}: {v} {unit} is outside {lo:g}–{hi:g} {unit}")


def _person(p: dict, where: str) -> None:
    for k in ("height", "mass"):
        if p[k] is None:
            raise OptionError(f"{where}.{k}: missing (the person's {'height [m]' if k == 'height' else 'mass [kg]'})")
    _range(p["height"], f"{where}.height", 0.5, 2.6, "m")
    _range(p["mass"], f"{where}.mass", 10, 300, "kg")
    if p["sex"] not in ("male", "female"):
        raise OptionError(f"{where}.sex: expected male or female, got {p['sex']!r}")
