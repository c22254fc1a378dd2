"""Force plates: ground reaction forces from C3D analog channels or OpenSim ``.mot`` GRF files, the plates'
loads assigned to the feet, and the body-weight check.

**C3D** (FORCE_PLATFORM group, C3D user guide ch. "Force platforms"): ``TYPE`` 2 (six channels Fx Fy Fz Mx My
Mz, forces [N] and moments about the transducer origin in the plate frame) or 4 (the same six channels
multiplied by the 6×6 ``CAL_MATRIX``); ``CHANNEL`` (6, P) 1-based analog channels; ``CORNERS`` (3, 4, P) in the
lab frame (POINT:UNITS); ``ORIGIN`` (3, P): the transducer origin ↔ surface centre offset in the plate frame.
The analog values come from ezc3d with ANALOG:SCALE, OFFSET and GEN_SCALE already applied. Conventions follow
ezc3d's ForcePlatform module (checked against it in the tests): plate axes X = c₁ − c₂, Y = c₁ − c₄ (made
orthogonal), Z = X × Y; an ORIGIN with z > 0 is negated (manufacturers differ in its sign; the transducer origin
lies below the surface); the moment is moved to the surface centre, M_s = M + F × origin; the centre of
pressure on the surface is (−M_s,y / F_z, M_s,x / F_z, 0) in the plate frame, placed at the corners' mean in the
lab; the free moment is about the plate normal. Moments in the file's units (N·mm for mm files) are converted to
N·m. **Zero offsets** (an amplifier's drift; ``zero=True``, the default): a plate's six channels have their median
over its unloaded stretches subtracted — samples whose vertical channel stays below :data:`LOAD_THRESHOLD` for at
least :data:`ZERO_RUN_S` — when they add up to :data:`ZERO_MIN_S`; a plate never unloaded that long (a standing
trial) is left as it is. The report gives each plate's removed vertical-channel offset [N], in the plate's frame
(``zero_offset_n``; None: not zeroed). The result is the **ground reaction on the subject** (vertical component positive under load): when the
lab-frame vertical force is mostly negative under load the whole wrench is negated, and the report says so.

**OpenSim .mot** GRF storage: per foot the columns ``<prefix>_vx/vy/vz`` (force [N]), ``_px/py/pz`` (COP [m],
or mm when the header says so) and ``<torque prefix>_x/y/z`` (free moment [N·m]) in the ground frame (Y up).
Both naming schemes of the OpenSim examples are recognized: ``ground_force_*``/``1_ground_force_*`` (subject01;
the first is the right foot per its ExternalLoads XML) and ``ground_force_r_*``/``ground_force_l_*``
(Rajagopal).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .recording import Capture, CaptureError

G = 9.81  # m/s²
LOAD_THRESHOLD = 20.0  # N, vertical force above which a plate counts as loaded
UNIT_SCALE = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}
ZERO_RUN_S = 0.1  # s, shortest unloaded stretch that counts towards a plate's zero offset (loading edges do not)
ZERO_MIN_S = 0.2  # s, unloaded time a plate needs before its zero offset is estimated


@dataclass
class PlateLoad:
    """One plate's (or one foot's) ground reaction on the subject, sampled at ``time``.

    ``force`` (T, 3) [N]; ``cop`` (T, 3) [m] (NaN where unloaded); ``free_moment`` (T,) [N·m] about the
    vertical; ``moment`` (T, 3) [N·m] about the surface centre (None for a .mot file); ``corners`` (4, 3) [m]
    or None; all in the file's lab frame. ``foot``: 'left' / 'right' when the file says (a .mot column) or
    after :func:`assign_feet`."""

    name: str
    time: np.ndarray
    force: np.ndarray
    cop: np.ndarray
    free_moment: np.ndarray
    moment: np.ndarray | None = None
    corners: np.ndarray | None = None
    foot: str | None = None

    def loaded(self, threshold: float = LOAD_THRESHOLD, up: int = 2) -> np.ndarray:
        return self.force[:, up] > threshold

    def resampled(self, time: np.ndarray) -> "PlateLoad":
        """Linearly interpolated at ``time`` [s] (the point rate); the COP stays NaN where the load is below
        :data:`LOAD_THRESHOLD` (zero outside the recording)."""
        def lerp(a):
            if a is None:
                return None
            a = np.asarray(a, float)
            flat = a.reshape(len(self.time), -1)
            out = np.stack([np.interp(time, self.time, np.nan_to_num(c), left=0.0, right=0.0) for c in flat.T], 1)
            return out.reshape((len(time),) + a.shape[1:])
        f = lerp(self.force)
        cop = lerp(self.cop)
        up = int(np.argmax(np.abs(np.nanmean(self.force, axis=0))))
        cop[f[:, up] <= LOAD_THRESHOLD] = np.nan
        return PlateLoad(self.name, np.asarray(time, float), f, cop, lerp(self.free_moment), lerp(self.moment),
                         self.corners, self.foot)

    def transformed(self, rotation: np.ndarray, origin: np.ndarray, scale: float = 1.0) -> "PlateLoad":
        """Into another frame, ``p' = scale · R (p − origin)`` for points (the calibration's transform,
        :class:`warpgait.capture.calibrate.Calibration`); forces and moments are rotated only."""
        R = np.asarray(rotation, float)
        pt = (lambda p: None if p is None else scale * (np.asarray(p) - origin) @ R.T)
        vec = (lambda v: None if v is None else np.asarray(v) @ R.T)
        return PlateLoad(self.name, self.time, vec(self.force), pt(self.cop), self.free_moment, vec(self.moment),
                         pt(self.corners), self.foot)


@dataclass
class ForcePlates:
    """All plates of a trial. ``up``: index of the vertical axis of the lab frame; ``report``: what was read."""

    plates: list
    source: str
    up: int = 2
    report: dict = field(default_factory=dict)

    def total_vertical(self) -> np.ndarray:
        """(T,) summed vertical force [N] (the plates share one clock)."""
        return np.sum([p.force[:, self.up] for p in self.plates], axis=0)


def interval_mean(time: np.ndarray, values: np.ndarray, at: np.ndarray, width: float) -> np.ndarray:
    """The mean of a sampled signal over each interval (t − ``width``, t] for t in ``at`` [s]: ``values`` (T, ...)
    at ``time`` (T,) taken as piecewise constant, each sample holding over the interval since the previous one
    (a force plate's samples; a simulation's interval-mean frames). This is the force a simulation records per
    frame (its impulse over the frame / the frame's time), so plates and simulation compare like for like. NaN
    where an interval reaches outside (time[0], time[-1]] or holds a NaN sample."""
    time = np.asarray(time, float)
    at = np.asarray(at, float)
    v = np.asarray(values, float).reshape(len(time), -1)
    dt = np.diff(time)
    cum = np.concatenate([np.zeros((1, v.shape[1])), np.cumsum(np.nan_to_num(v[1:]) * dt[:, None], axis=0)])
    bad = np.concatenate([np.zeros((1, v.shape[1]), int), np.cumsum(~np.isfinite(v[1:]), axis=0)])  # per column
    lo, hi = at - width, at
    out = np.stack([np.interp(hi, time, cum[:, k]) - np.interp(lo, time, cum[:, k]) for k in range(v.shape[1])], 1)
    out /= width
    i_lo = np.clip(np.searchsorted(time, lo + 1e-9, side="right"), 1, len(time) - 1)  # the first sample inside
    i_hi = np.clip(np.searchsorted(time, hi - 1e-9, side="left"), 0, len(time) - 1)  # the sample that covers t
    out[(lo < time[0] - 1e-9) | (hi > time[-1] + 1e-9)] = np.nan
    out[bad[i_hi] > bad[i_lo - 1]] = np.nan
    return out.reshape((len(at),) + np.asarray(values).shape[1:])


def _param(group, name, default=None):
    v = group.get(name)
    return default if v is None else v["value"]


def zero_offset(raw: np.ndarray, rate: float) -> np.ndarray | None:
    """A plate's zero offset: the median of its channels ``raw`` (T, 6; vertical force third) over the stretches
    where the vertical channel stays below :data:`LOAD_THRESHOLD` for :data:`ZERO_RUN_S` or longer; None when
    those add up to less than :data:`ZERO_MIN_S` at ``rate`` [Hz]."""
    unloaded = np.abs(raw[:, 2]) < LOAD_THRESHOLD
    keep = np.zeros(len(raw), bool)
    for a, b in _runs(unloaded):
        if b - a >= ZERO_RUN_S * rate:
            keep[a:b] = True
    if keep.sum() < ZERO_MIN_S * rate:
        return None
    return np.median(raw[keep], axis=0)


def c3d_force_plates(c3d, source: str = "", zero: bool = True) -> ForcePlates:
    """The force plates of an ezc3d ``c3d`` object (or a path), on the analog clock; ``zero``: remove each plate's
    zero offset (:func:`zero_offset`). A plate whose parameters are missing or unusable → one
    :class:`CaptureError` naming the file and plate."""
    if isinstance(c3d, (str, Path)):
        from .gaitlab import open_c3d

        source = str(c3d)
        c3d = open_c3d(c3d)
    params = c3d["parameters"]
    fp = params.get("FORCE_PLATFORM")
    used = int(np.ravel(_param(fp, "USED", [0]))[0]) if fp else 0
    if used == 0:
        return ForcePlates([], source, 2, {"plates": 0})
    analogs = np.asarray(c3d["data"]["analogs"])[0]  # (channels, samples)
    rate = float(c3d["header"]["analogs"]["frame_rate"])
    first = int(c3d["header"]["points"]["first_frame"])
    point_rate = float(c3d["header"]["points"]["frame_rate"])
    t = first / point_rate + np.arange(analogs.shape[1]) / rate
    units = str((_param(params["POINT"], "UNITS", ["mm"]) or ["mm"])[0]).strip().lower()
    if units not in UNIT_SCALE:
        raise CaptureError(f"{source}: POINT:UNITS {units!r} is not mm, cm or m")
    u = UNIT_SCALE[units]
    types = np.ravel(_param(fp, "TYPE", []))
    corners = np.asarray(_param(fp, "CORNERS", np.zeros((3, 4, 0))), float)
    origins = np.asarray(_param(fp, "ORIGIN", np.zeros((3, 0))), float)
    channels = np.rint(np.asarray(_param(fp, "CHANNEL", np.zeros((6, 0))), float)).astype(int)
    cal = np.asarray(_param(fp, "CAL_MATRIX", np.zeros((6, 6, 0))), float)
    alabels = [str(x).strip() for x in (_param(params.get("ANALOG", {}), "LABELS", []) or [])]
    aunits = [str(x).strip().lower() for x in (_param(params.get("ANALOG", {}), "UNITS", []) or [])]
    plates, flipped, offsets = [], [], []
    for p in range(used):
        where = f"{source}: force plate {p + 1}"
        if p >= len(types):
            raise CaptureError(f"{where}: FORCE_PLATFORM:TYPE has no entry for it")
        kind = int(types[p])
        if kind not in (2, 4):
            raise CaptureError(f"{where}: FORCE_PLATFORM:TYPE {kind} is not supported (2 or 4)")
        if corners.ndim != 3 or corners.shape[2] <= p or origins.ndim != 2 or origins.shape[1] <= p:
            raise CaptureError(f"{where}: FORCE_PLATFORM:CORNERS/ORIGIN have no entry for it")
        if channels.ndim != 2 or channels.shape[1] <= p or channels.shape[0] < 6:
            raise CaptureError(f"{where}: FORCE_PLATFORM:CHANNEL has no 6 channels for it")
        ch = channels[:6, p] - 1
        if np.any(ch < 0) or np.any(ch >= analogs.shape[0]):
            raise CaptureError(f"{where}: FORCE_PLATFORM:CHANNEL {list(ch + 1)} outside the "
                               f"{analogs.shape[0]} analog channels")
        raw = analogs[ch].T.astype(float)  # (T, 6)
        if kind == 4:
            if cal.ndim != 3 or cal.shape[:2] != (6, 6) or cal.shape[2] <= p or not np.any(cal[:, :, p]):
                raise CaptureError(f"{where}: TYPE 4 needs a 6×6 FORCE_PLATFORM:CAL_MATRIX, none given for it")
            raw = raw @ cal[:, :, p].T  # ezc3d reads CAL_MATRIX[i, j, p] as row i, column j
        off = zero_offset(raw, rate) if zero else None
        if off is not None:
            raw = raw - off
        offsets.append(None if off is None else float(off[2]))
        c = corners[:, :, p].T * u  # (4, 3) m
        ax = c[0] - c[1]
        ay = c[0] - c[3]
        az = np.cross(ax, ay)
        if np.linalg.norm(az) < 1e-6:
            raise CaptureError(f"{where}: FORCE_PLATFORM:CORNERS are degenerate (zero area)")
        ay = np.cross(az, ax)
        R = np.stack([ax / np.linalg.norm(ax), ay / np.linalg.norm(ay), az / np.linalg.norm(az)], axis=1)
        o = origins[:, p] * u
        if o[2] > 0:
            o = -o
        f_plate = raw[:, :3]
        m_unit = u
        labs = [aunits[i] if i < len(aunits) else "" for i in ch[3:]]
        if labs and all(x in ("nm", "n.m", "n·m") for x in labs):
            m_unit = 1.0
        m_plate = raw[:, 3:] * m_unit + np.cross(f_plate, o)
        with np.errstate(invalid="ignore", divide="ignore"):
            cop_p = np.stack([-m_plate[:, 1] / f_plate[:, 2], m_plate[:, 0] / f_plate[:, 2],
                              np.zeros(len(raw))], axis=1)
        cop_p[~np.isfinite(cop_p)] = 0.0  # unloaded (F_z = 0): masked below
        free = m_plate[:, 2] - (cop_p[:, 0] * f_plate[:, 1] - cop_p[:, 1] * f_plate[:, 0])
        force = f_plate @ R.T
        moment = m_plate @ R.T
        cop = cop_p @ R.T + c.mean(0)
        up = int(np.argmax(np.abs(az)))
        loaded = np.abs(force[:, up]) > LOAD_THRESHOLD
        if loaded.any() and np.median(force[loaded, up]) < 0:
            force, moment, free = -force, -moment, -free
            flipped.append(p + 1)
        cop[~(force[:, up] > LOAD_THRESHOLD)] = np.nan
        name = alabels[ch[2]] if ch[2] < len(alabels) else f"plate {p + 1}"
        plates.append(PlateLoad(f"plate {p + 1} ({name})", t, force, cop, free * np.sign(az[up]), moment, c))
    up = int(np.argmax(np.abs(np.cross(plates[0].corners[0] - plates[0].corners[1],
                                       plates[0].corners[0] - plates[0].corners[3]))))
    return ForcePlates(plates, source, up, {"plates": used, "types": [int(x) for x in types[:used]],
                                            "analog_rate_hz": rate, "negated_to_reaction": flipped,
                                            "zero_offset_n": offsets})


def read_grf_mot(path) -> ForcePlates:
    """Ground reaction forces of an OpenSim ``.mot`` storage file (format in the module docstring), one
    :class:`PlateLoad` per foot (``foot`` set from the column names), Y up."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8", errors="strict").splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise CaptureError(f"{path}: cannot read ({e})") from None
    end = next((i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader"), None)
    if end is None or end + 1 >= len(lines):
        raise CaptureError(f"{path}: no 'endheader' line followed by column names (not an OpenSim .mot file)")
    header = {k.strip().lower(): v.strip() for k, _, v in (ln.partition("=") for ln in lines[:end]) if _}
    cols = lines[end + 1].split()
    rows = []
    for k, ln in enumerate(lines[end + 2:], end + 3):
        if not ln.strip():
            continue
        parts = ln.split()
        if len(parts) != len(cols):
            raise CaptureError(f"{path}: line {k}: expected {len(cols)} columns, got {len(parts)}")
        try:
            rows.append([float(x) for x in parts])
        except ValueError:
            bad = next(x for x in parts if not _is_float(x))
            raise CaptureError(f"{path}: line {k}: {bad!r} is not a number") from None
    if not rows:
        raise CaptureError(f"{path}: no data rows after the column names")
    data = np.array(rows)
    col = {c: i for i, c in enumerate(cols)}
    if "time" not in col:
        raise CaptureError(f"{path}: line {end + 2}: no 'time' column")
    n_rows = header.get("nrows")
    if n_rows and n_rows.isdigit() and int(n_rows) != len(data):
        raise CaptureError(f"{path}: {len(data)} data rows, the header says nRows={n_rows} (truncated?)")
    t = data[:, col["time"]]
    cop_scale = 1e-3 if header.get("units", "").lower().startswith("mm") else 1.0
    feet = []
    for fc in cols:
        if fc.endswith("_vx") and "force" in fc:
            prefix = fc[:-3]
            feet.append(prefix)
    plates = []
    for i, prefix in enumerate(feet):
        need = [f"{prefix}_{a}" for a in ("vx", "vy", "vz", "px", "py", "pz")]
        missing = [n for n in need if n not in col]
        if missing:
            raise CaptureError(f"{path}: columns missing for {prefix}: {', '.join(missing)}")
        tq = prefix.replace("force", "torque")
        tq_cols = [f"{tq}_{a}" for a in "xyz"]
        if not all(c in col for c in tq_cols):  # subject01 style: '1_ground_force' ↔ '1_ground_torque'
            tq_cols = [c for c in tq_cols if c in col]
        force = data[:, [col[n] for n in need[:3]]]
        cop = data[:, [col[n] for n in need[3:]]] * cop_scale
        free = data[:, col[tq_cols[1]]] if len(tq_cols) == 3 else np.zeros(len(t))
        if "_r" in prefix[-2:] or prefix.endswith("_r"):
            foot = "right"
        elif prefix.endswith("_l"):
            foot = "left"
        else:  # subject01: 'ground_force' = right (calcn_r), '1_ground_force' = left (calcn_l)
            foot = "right" if not prefix[0].isdigit() else "left"
        loaded = force[:, 1] > LOAD_THRESHOLD
        cop = cop.copy()
        cop[~loaded] = np.nan
        # a COP written in mm despite the header: the loaded COP lies metres away from the lab origin
        if cop_scale == 1.0 and loaded.any() and np.nanmedian(np.abs(cop[loaded])) > 20:
            cop *= 1e-3
        plates.append(PlateLoad(f"{prefix}", t, force, cop, free, None, None, foot))
    if not plates:
        raise CaptureError(f"{path}: no '<name>_vx' force columns (not a ground-reaction .mot file)")
    return ForcePlates(plates, str(path), 1, {"plates": len(plates), "feet_from_columns": True,
                                              "rate_hz": float(1.0 / np.median(np.diff(t)))})


def _is_float(s):
    try:
        float(s)
        return True
    except ValueError:
        return False


def _runs(mask):
    """(start, stop) index runs of True."""
    d = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return list(zip(np.nonzero(d == 1)[0], np.nonzero(d == -1)[0]))


def assign_feet(plates: ForcePlates, capture: Capture) -> list:
    """Assign each loading of each plate to the nearer foot: the foot whose mid-foot landmark (mean of
    Ankle and Foot) is closest, horizontally, to the COP over the loading (median). ``capture`` must be in
    the plates' lab frame and clock (a raw gait-lab capture). Sets ``PlateLoad.foot`` to the foot of its
    longest loading. Returns one dict per loading: plate, t0, t1 [s], foot, distance_m (to that foot),
    other_m (to the other foot)."""
    up = plates.up
    horiz = [i for i in range(3) if i != up]
    feet = {s.lower(): 0.5 * (capture.joint(f"Ankle{s}") + capture.joint(f"Foot{s}")) for s in ("Left", "Right")}
    out = []
    for pl in plates.plates:
        best_len = 0
        for a, b in _runs(pl.loaded(up=up)):
            if b - a < 3:
                continue
            tt = pl.time[a:b]
            cop = pl.cop[a:b][:, horiz]
            d = {}
            for foot, xyz in feet.items():
                fx = np.stack([np.interp(tt, capture.time, xyz[:, k]) for k in horiz], axis=1)
                d[foot] = float(np.nanmedian(np.linalg.norm(fx - cop, axis=1)))
            if not all(np.isfinite(v) for v in d.values()):
                continue
            foot = min(d, key=d.get)
            other = "left" if foot == "right" else "right"
            out.append({"plate": pl.name, "t0": float(tt[0]), "t1": float(tt[-1]), "foot": foot,
                        "distance_m": d[foot], "other_m": d[other]})
            if b - a > best_len:
                best_len = b - a
                pl.foot = foot
    return out


def kinematic_stance(capture: Capture, speed: float = 0.8) -> dict:
    """{'left', 'right'}: (F,) bool, a foot in stance where its slower landmark (Ankle or Foot) moves slower
    than ``speed`` [m/s] (heel rocker: the ankle is still; toe rocker: the toe is) — on the raw lab capture."""
    out = {}
    t = capture.time
    for s in ("Left", "Right"):
        v = []
        for j in (f"Ankle{s}", f"Foot{s}"):
            p = capture.joint(j)
            v.append(np.linalg.norm(np.gradient(p, t, axis=0), axis=1))
        out[s.lower()] = np.nan_to_num(np.minimum(*v), nan=np.inf) < speed
    return out


def _com_dv(capture, com, up, t0, t1):
    com = capture.joint("SpineBase") if com is None else np.asarray(com)
    vz = np.gradient(com[:, up], capture.time)
    ok = np.isfinite(vz)
    return float(np.interp(t1, capture.time[ok], vz[ok]) - np.interp(t0, capture.time[ok], vz[ok]))


def step_windows(plates: ForcePlates) -> list:
    """Heel-strike-to-heel-strike windows in which all support is on plates: a loading onset on plate k
    while the previous loading (the other foot, another plate) still bears weight, up to the next onset
    (the other foot again, on a third plate or the next loading of a per-foot channel) while plate k still
    does. Returns (i0, i1) sample index pairs."""
    up = plates.up
    events = []
    for k, pl in enumerate(plates.plates):
        for a, b in _runs(pl.loaded(up=up)):
            if b - a > 3:
                events.append((a, b, k, pl.foot))
    events.sort()
    out = []
    for j in range(1, len(events) - 1):
        (_, b0, k0, f0), (a1, b1, k1, f1), (a2, _, k2, f2) = events[j - 1], events[j], events[j + 1]
        if k0 == k1 or k1 == k2 or (f0 and f1 and f0 == f1) or (f1 and f2 and f1 == f2):
            continue
        if b0 > a1 and b1 > a2:
            out.append((a1, a2))
    return out


def two_plate_step_windows(plates: ForcePlates, capture: Capture | None = None, n: int = 11,
                           min_step: float = 0.2) -> list:
    """One-step windows for a walk over two plates (one loading of each foot): loading A (plate k) and the
    other foot's loading B (another plate) that starts while A still bears weight and outlasts it. The step
    T = B_on − A_on (heel strike to heel strike); a window [t0, t0 + T] with A_off − T ≤ t0 ≤ B_on lies
    between the off-plate foot's toe-off before A_off (one step before A's toe-off) and A's next heel
    strike (one step after B's) — by the gait's periodicity all support is on the plates throughout — and
    starts and ends at the same gait phase (Δv ≈ 0, corrected). No kinematic stance edges are used. Returns
    ``n`` such windows per pair, t0 evenly spaced (within the capture's time when given), as (i0, i1)
    sample index pairs."""
    up = plates.up
    t = plates.plates[0].time
    events = sorted((a, b, k, pl.foot) for k, pl in enumerate(plates.plates)
                    for a, b in _runs(pl.loaded(up=up)) if b - a > 3)
    out = []
    for (a0, b0, k0, f0), (a1, b1, k1, f1) in zip(events, events[1:]):
        if k0 == k1 or (f0 and f1 and f0 == f1) or not (a0 < a1 < b0 < b1):
            continue
        T = t[a1] - t[a0]
        if T < min_step:
            continue
        lo, hi = max(t[b0 - 1] - T, t[a0]), min(t[a1], t[b1 - 1] - T)
        if capture is not None:
            lo, hi = max(lo, capture.time[0]), min(hi, capture.time[-1] - T)
        if hi < lo:
            continue
        for t0 in np.linspace(lo, hi, n):
            i0 = int(np.searchsorted(t, t0))
            out.append((i0, int(np.searchsorted(t, t[i0] + T)) + 1))
    return out


def body_weight_check(plates: ForcePlates, capture: Capture | None = None, mass: float | None = None,
                      com=None) -> dict:
    """Body mass from the ground reaction by impulse–momentum, ``m = ∫F_v dt / (g T + Δv)``, Δv the vertical
    velocity change of the centre of mass over the window (``com`` (F, 3) on the capture's clock, e.g. a file's
    CentreOfMass; default the SpineBase landmark; 0 without a capture). The window, best first:

    * ``steps``: the heel-strike-to-heel-strike windows in which every foot on the ground is on a plate
      (:func:`step_windows`; three alternating plates, or per-foot channels), pooled — a step starts and ends
      at the same gait phase, so Δv is small and corrected;
    * ``two-plate steps``: else, over two plates, one-step windows between consecutive opposite-foot
      loadings (:func:`two_plate_step_windows`), pooled;
    * ``standing``: a static trial (loaded throughout, the total varying < 10 %): its mean;
    * ``kinematic``: else the longest window in which each foot the kinematics put in stance
      (:func:`kinematic_stance`) is on a plate — approximate, its edges depend on the stance threshold.

    Returns method, windows [s], mean vertical force [N], mass [kg] and, given ``mass``, the relative error."""
    up = plates.up
    if capture is not None:
        assign_feet(plates, capture)
    t = plates.plates[0].time
    fv = plates.total_vertical()
    windows = step_windows(plates)
    method = "steps"
    if not windows:
        windows, method = two_plate_step_windows(plates, capture), "two-plate steps"
    if not windows:
        loaded = fv > 10 * LOAD_THRESHOLD
        if loaded.mean() > 0.95 and np.std(fv[loaded]) < 0.1 * np.mean(fv[loaded]):
            method, windows = "standing", [(int(np.argmax(loaded)), len(t))]
    if not windows and capture is not None:
        method = "kinematic"
        stance_k = kinematic_stance(capture)
        measured = np.ones(len(t), bool)
        for foot in ("left", "right"):
            on_plate = np.zeros(len(t), bool)
            for pl in plates.plates:
                if pl.foot == foot:
                    on_plate |= pl.loaded(up=up)
            kin = np.interp(t, capture.time, stance_k[foot].astype(float)) > 0.5
            for a, b in _runs(kin):  # a kinematic stance that loads a plate is that plate's stance throughout
                if on_plate[a:b].any():
                    kin[a:b] = False
            measured &= ~(kin & ~on_plate)
        inside = (t >= capture.time[0]) & (t <= capture.time[-1])
        runs = [(a, b) for a, b in _runs(measured & inside & (fv > LOAD_THRESHOLD)) if b - a > 2]
        windows = [max(runs, key=lambda r: r[1] - r[0])] if runs else []
    if not windows:
        return {"ok": False, "reason": "no window in which every foot on the ground is on a plate"}
    impulse = T = dv = 0.0
    for a, b in windows:
        impulse += float(np.trapezoid(fv[a:b], t[a:b]))
        T += float(t[b - 1] - t[a])
        if capture is not None and method != "standing":
            dv += _com_dv(capture, com, up, t[a], t[b - 1])
    m = impulse / (G * T + dv)
    res = {"ok": True, "method": method, "windows_s": [[float(t[a]), float(t[b - 1])] for a, b in windows],
           "duration_s": T, "mean_vertical_force_n": impulse / T, "com_dv_m_s": dv, "mass_from_grf_kg": float(m),
           "mass_uncorrected_kg": float(impulse / T / G)}
    if mass:
        res["mass_kg"] = float(mass)
        res["rel_error"] = float(m / mass - 1)
        res["rel_error_uncorrected"] = float(impulse / T / G / mass - 1)
    return res


def foot_ground_forces(plates: ForcePlates, capture: Capture, frame_time: np.ndarray, width: float,
                       rotation: np.ndarray | None = None, time_offset: float = 0.0) -> tuple:
    """The ground reaction on each foot, measured, on a capture's frame grid: (F, 2, 3) [N] (left, right) and a
    report. ``capture``: the raw trial in the plates' lab frame and clock; ``frame_time`` (F,) [s] the frames'
    times on that clock minus ``time_offset`` (a cleaned capture's time starts at its first kept frame:
    ``time_offset`` = that frame's raw time); each frame gets the plates' mean over (t − ``width``, t] (what the
    simulation records, :func:`interval_mean`); ``rotation``: the lab → calibrated frame rotation (the
    calibration's ``R``; forces are not scaled).

    Per foot and plate sample: a foot in kinematic stance (:func:`kinematic_stance`) whose stance loads a plate
    assigned to it (:func:`assign_feet`, per loading) carries that plate's force throughout the stance; a foot in
    swing carries zero (a measurement too: it touches nothing); a foot on the ground off the plates is unknown,
    NaN — so is every frame outside the plates' recording."""
    frame_time = np.asarray(frame_time, float)
    if not plates.plates:
        return np.full((len(frame_time), 2, 3), np.nan), {"plates": 0, "measured_fraction": [0.0, 0.0]}
    t = plates.plates[0].time
    loadings = assign_feet(plates, capture)
    stance_k = kinematic_stance(capture)
    by_name = {p.name: p for p in plates.plates}
    per_foot = np.zeros((len(t), 2, 3))
    known = np.zeros((len(t), 2), bool)
    for i, foot in enumerate(("left", "right")):
        kin = np.interp(t, capture.time, stance_k[foot].astype(float), left=np.nan, right=np.nan) > 0.5
        on_plate = np.zeros(len(t), bool)
        for ld in loadings:
            if ld["foot"] != foot:
                continue
            pl = by_name[ld["plate"]]
            run = (t >= ld["t0"]) & (t <= ld["t1"])
            on_plate |= run
            per_foot[run, i] += pl.force[run]
        known[:, i] = ~kin  # swing: zero force, known
        for a, b in _runs(kin):  # a kinematic stance that loads a plate is that plate's stance throughout
            if on_plate[a:b].any():
                known[a:b, i] = True
                edge = np.zeros(len(t), bool)  # its low-load edges (below the loading threshold) too
                edge[a:b] = ~on_plate[a:b]
                for name in {ld["plate"] for ld in loadings
                             if ld["foot"] == foot and ld["t1"] >= t[a] and ld["t0"] <= t[b - 1]}:
                    per_foot[edge, i] += by_name[name].force[edge]
        known[:, i] &= np.isfinite(per_foot[:, i]).all(1)
    per_foot[~known] = np.nan
    if rotation is not None:
        per_foot = per_foot @ np.asarray(rotation, float).T
    out = interval_mean(t, per_foot.reshape(len(t), 6), frame_time + time_offset, width).reshape(-1, 2, 3)
    measured = np.isfinite(out).all(-1)
    report = {"plates": len(plates.plates), "source": plates.source, "loadings": loadings,
              "measured_fraction": [float(measured[:, 0].mean()), float(measured[:, 1].mean())],
              "frames": int(len(frame_time)), "width_s": float(width)}
    return out, report
