"""Parsing of command-line values shared by the commands (``warpgait.cli``, ``warpgait.twin``): each helper
returns plain values or raises :class:`~warpgait.errors.OptionError` naming the option."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from .errors import OptionError


class OneLineParser(argparse.ArgumentParser):
    """An argparse parser whose errors are one line (``prog: error: message``, exit code 2), no usage dump."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def as_float_list(text: str, n: int, option: str) -> list:
    parts = text.split(",")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise OptionError(f"{option}: expected {n} comma-separated numbers, got {text!r}") from None
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise OptionError(f"{option}: expected {n} comma-separated finite numbers, got {text!r}")
    return vals


def parse_positive(text: str, option: str, what: str = "a number of seconds") -> float:
    """A finite number > 0 from ``text``, or an OptionError naming ``option``."""
    try:
        v = float(text)
    except (TypeError, ValueError):
        v = float("nan")
    if not (v > 0 and math.isfinite(v)):
        raise OptionError(f"{option}: expected {what} > 0, got {text!r}")
    return v


def parse_seconds_list(text: str, option: str) -> list:
    """'2,3' → [2.0, 3.0] (seconds > 0), or an OptionError naming ``option``."""
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise OptionError(f"{option}: expected comma-separated seconds, got {text!r}") from None
    if not values or any(not v > 0 for v in values):
        raise OptionError(f"{option}: expected comma-separated seconds > 0, got {text!r}")
    return values


def parse_add_mass(text: str) -> tuple:
    """``BODY=KG[@X,Y,Z]`` → (body, kg, position or None)."""
    if "=" not in text:
        raise OptionError(f"--add-mass: expected BODY=KG[@X,Y,Z], got {text!r}")
    body, rest = text.split("=", 1)
    pos = None
    if "@" in rest:
        rest, p = rest.split("@", 1)
        pos = np.array(as_float_list(p, 3, "--add-mass position"))
    try:
        kg = float(rest)
    except ValueError:
        raise OptionError(f"--add-mass: mass {rest!r} in {text!r} is not a number") from None
    if not (kg > 0 and math.isfinite(kg)):
        raise OptionError(f"--add-mass: mass must be > 0 kg, got {rest!r}")
    return body.strip(), kg, pos


def _pair(text: str, mode: str, option: str, expected: str) -> list:
    """The two comma-separated entries (healthy, pathological) of a per-capture option; in single-capture mode
    one entry is the pathological capture's."""
    parts = [p.strip() for p in str(text).split(",")]
    if mode == "single-capture" and len(parts) == 1:
        parts = ["", parts[0]]
    if len(parts) != 2:
        raise OptionError(f"{option}: expected {expected}, got {text!r}")
    return parts


def parse_weighed(text: str | None, mode: str = "two-capture") -> dict | None:
    """``--weighed HEALTHY,PATHOLOGICAL`` (kg; either may be empty) → {"healthy": kg, "pathological": kg}; in
    single-capture mode one number is the pathological capture's."""
    if not text:
        return None
    out = {}
    for key, p in zip(("healthy", "pathological"), _pair(text, mode, "--weighed", "HEALTHY_KG,PATHOLOGICAL_KG")):
        if p:
            try:
                out[key] = float(p)
            except ValueError:
                raise OptionError(f"--weighed: {key} mass {p!r} is not a number") from None
    return out or None


def parse_grf(text: str | None, no_plates: bool = False, mode: str = "two-capture") -> dict:
    """``--grf HEALTHY.mot,PATHOLOGICAL.mot`` (either may be empty; single-capture: one file) and ``--no-plates`` →
    {"healthy": path | "auto" | None, "pathological": …}: a file is read as the capture's ground forces, "auto"
    reads a C3D capture's own plates, None reads none."""
    default = None if no_plates else "auto"
    out = {"healthy": default, "pathological": default}
    if not text:
        return out
    for key, p in zip(("healthy", "pathological"),
                      _pair(text, mode, "--grf", "HEALTHY.mot,PATHOLOGICAL.mot (either may be empty)")):
        if p:
            if not Path(p).is_file():
                raise OptionError(f"--grf: {key} ground-force file not found: {p}")
            out[key] = p
    return out


def merge_dicts(a: dict, b: dict) -> dict:
    """``b`` merged into ``a``, tables recursively."""
    out = dict(a)
    for k, v in b.items():
        out[k] = merge_dicts(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def record_substeps(record_dt: float, dt: float, option: str = "--record-dt", dt_name: str = "--dt") -> int:
    """Simulation steps per recorded frame: ``record_dt`` [s] must be a positive multiple of ``dt`` [s]."""
    try:
        ratio = float(record_dt) / float(dt)
    except (TypeError, ValueError, ZeroDivisionError):
        raise OptionError(f"{option}: {record_dt!r} s is not a positive multiple of {dt_name} = {dt!r} s") from None
    if not (math.isfinite(ratio) and record_dt > 0 and round(ratio) >= 1
            and abs(ratio - round(ratio)) <= 1e-6 * max(ratio, 1.0)):
        raise OptionError(f"{option}: {record_dt} s is not a positive multiple of {dt_name} = {dt} s")
    return int(round(ratio))
