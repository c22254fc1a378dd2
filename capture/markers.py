"""Gait-lab markers → warpgait's landmarks (the Kinect v2 25 joints): joint centres by standard regressions.

Input: marker trajectories ``{label: (F, 3)}`` in metres (NaN where a marker is occluded) plus the subject's
joint widths when the file gives them. Output: (F, 25, 3) landmark positions in the same frame and (F, 25)
tracking states: 2 where the landmark is computed from markers, 1 (*inferred*) where it is placed by a fixed
geometric rule from other landmarks (the hands' tips and thumbs, a head without head markers), 0 / NaN where
the markers cannot give it (e.g. the arms of a lower-body Plug-in-Gait trial).

Recognized marker sets (labels matched case-insensitively through the aliases in :data:`ALIASES`; the mapping
table is in docs/capture.md):

* **Plug-in Gait** (Vicon) full body and lower body: LASI RASI LPSI RPSI (or SACR), LKNE LANK LHEE LTOE (+ the
  medial LKNEin/LANKin of the "functional" variant), LFHD RFHD LBHD RBHD C7 T10 CLAV STRN LSHO LELB LWRA
  LWRB LFIN (and R…); knee/ankle widths from PROCESSING (LKneeWidth, LAnkleWidth, Marker Diameter).
* **OpenSim gait2354** (subject01): R.ASIS L.ASIS V.Sacral, thigh/shank clusters, R.Knee.Lat/Med and
  R.Ankle.Lat/Med (static trial only), R.Heel R.Toe.Tip, Sternum R.Acromium R.Elbow R.Wrist.Med/Lat, R.Temple
  Top.Head.
* **OpenSim Rajagopal 2016**: R.ASIS L.ASIS R.PSIS L.PSIS S2, R.TH1-4 R.Knee (R.MKnee static only), R.SH1-4
  R.Ankle (R.MAnkle static only), R.Heel R.MT5 R.Toe, R.Shoulder R.Clavicle R.Elbow (R.MElbow static only)
  R.Forearm R.Wrist; no head markers.

Markers a walking trial lacks but its static trial has (the medial knee and ankle markers of both OpenSim sets)
are reconstructed from the static trial by the calibrated anatomical system technique (CAST, Cappozzo et al.
1995): each is fixed in the least-squares rigid frame of its segment's cluster markers (thigh for the knee,
shank for the ankle, forearm for the elbow) and carried along with that cluster.

Joint centres:

* **hip** — Harrington et al. 2007 (J Biomech 40:595) regression in the pelvis frame (origin mid-ASIS, Z to
  the right ASIS, X anterior from mid-PSIS (or the sacral marker) toward mid-ASIS, Y up): x = −0.24 PD −
  9.9 mm, y = −0.30 PW − 10.9 mm, z = ±(0.33 PW + 7.3) mm, PW the inter-ASIS width and PD the mid-ASIS–mid-PSIS
  depth (medians over frames). Harrington predicts the functional/MRI hip centre better than Davis 1991 and
  needs no leg length;
* **knee, ankle, elbow, wrist** — the midpoint of the lateral and medial markers where both exist; else the
  lateral marker moved medially by half the joint width plus the marker radius (Plug-in Gait's
  ``(width + marker diameter) / 2``), the medial direction being the pelvis's right→left axis (toward the
  midline) made orthogonal to the segment's long axis;
* **shoulder** — the acromion marker moved 50 mm down the thorax (C7/CLAV → T10/STRN direction; Plug-in
  Gait's default shoulder offset ~ 40–50 mm plus the marker radius);
* **SpineBase** — the mid-point of the hip centres (the model's pelvis origin is mid-hip); **SpineShoulder** —
  mid C7/CLAV (Plug-in Gait), mid-clavicle markers (Rajagopal) or mid-acromions (gait2354); **SpineMid** — mid
  T10/STRN where present, else midway SpineBase–SpineShoulder; **Head** — the mean of the head markers (PiG's
  four head markers; the two temples); **Neck** — midway SpineShoulder–Head;
* **Foot** — the toe marker (2nd metatarsal head / toe tip); **Hand** — the finger marker (PiG LFIN), else the
  wrist + 0.08 m along the forearm (inferred); HandTip and Thumb: inferred from wrist and hand.
"""

from __future__ import annotations

import numpy as np

from .kinect import INFERRED, JOINTS, NOT_TRACKED, TRACKED
from .recording import CaptureError

#: anatomical marker → accepted labels (case-insensitive); '{S}' = L/R, '{side}' = Left/Right
ALIASES = {
    "ASI": ("{S}ASI", "{S}.ASIS", "{S}ASIS"),
    "PSI": ("{S}PSI", "{S}.PSIS", "{S}PSIS"),
    "KNE": ("{S}KNE", "{S}.Knee.Lat", "{S}.Knee", "{S}.LKnee"),
    "KNM": ("{S}KNEin", "{S}KNM", "{S}MKNE", "{S}.Knee.Med", "{S}.MKnee"),
    "ANK": ("{S}ANK", "{S}.Ankle.Lat", "{S}.Ankle", "{S}.LAnkle"),
    "ANM": ("{S}ANKin", "{S}MED", "{S}MMA", "{S}.Ankle.Med", "{S}.MAnkle"),
    "HEE": ("{S}HEE", "{S}.Heel"),
    "TOE": ("{S}TOE", "{S}.Toe.Tip", "{S}.Toe"),
    "SHO": ("{S}SHO", "{S}.Acromium", "{S}.Acromion", "{S}.Shoulder"),
    "ELB": ("{S}ELB", "{S}.Elbow", "{S}.Elbow.Lat"),
    "ELM": ("{S}ELBin", "{S}MELB", "{S}.MElbow", "{S}.Elbow.Med"),
    "WRA": ("{S}WRA", "{S}.Wrist.Lat", "{S}.Wrist"),
    "WRB": ("{S}WRB", "{S}.Wrist.Med"),
    "FIN": ("{S}FIN",),
    "FHD": ("{S}FHD",),
    "BHD": ("{S}BHD",),
    "TEMPLE": ("{S}.Temple",),
    "CLAVICLE": ("{S}.Clavicle",),
}
CENTRAL = {
    "SACR": ("SACR", "V.Sacral", "S2", "Sacrum"),
    "C7": ("C7",),
    "T10": ("T10",),
    "CLAV": ("CLAV",),
    "STRN": ("STRN", "Sternum"),
}
#: segment clusters used to carry a static-trial-only marker into the walk (CAST)
CLUSTERS = {
    "KNE": ("{S}.Thigh.Upper", "{S}.Thigh.Front", "{S}.Thigh.Rear", "{S}.TH1", "{S}.TH2", "{S}.TH3", "{S}.TH4",
            "{S}THI", "{S}KNE", "{S}.Knee"),
    "KNM": ("{S}.Thigh.Upper", "{S}.Thigh.Front", "{S}.Thigh.Rear", "{S}.TH1", "{S}.TH2", "{S}.TH3", "{S}.TH4",
            "{S}THI", "{S}KNE", "{S}.Knee"),
    "ANK": ("{S}.Shank.Upper", "{S}.Shank.Front", "{S}.Shank.Rear", "{S}.SH1", "{S}.SH2", "{S}.SH3", "{S}.SH4",
            "{S}TIB", "{S}ANK", "{S}.Ankle"),
    "ANM": ("{S}.Shank.Upper", "{S}.Shank.Front", "{S}.Shank.Rear", "{S}.SH1", "{S}.SH2", "{S}.SH3", "{S}.SH4",
            "{S}TIB", "{S}ANK", "{S}.Ankle"),
    "ELM": ("{S}.Elbow", "{S}.Forearm", "{S}.Wrist", "{S}ELB", "{S}FRA", "{S}WRA", "{S}WRB"),
}
SHOULDER_OFFSET = 0.05  # m, acromion marker → shoulder centre, down the thorax
HAND_LENGTH = 0.08  # m, wrist → hand landmark when there is no finger marker (inferred)
DEFAULT_MARKER_DIAMETER = 0.014  # m


class MarkerSet:
    """Case-insensitive access to a trial's markers: ``{label: (F, 3)}`` [m]."""

    def __init__(self, markers: dict, source: str = ""):
        self.markers = {k.strip(): np.asarray(v, float) for k, v in markers.items()}
        self.lower = {k.lower(): k for k in self.markers}
        self.source = source
        self.used = {}

    def get(self, names, key=None):
        """(F, 3) of the first present label among ``names`` (None if none), recording which was used."""
        for n in names:
            k = self.lower.get(n.lower())
            if k is not None and np.isfinite(self.markers[k]).any():
                if key:
                    self.used[key] = k
                return self.markers[k]
        return None

    def side(self, what: str, S: str):
        return self.get([a.format(S=S) for a in ALIASES[what]], f"{S}{what}")

    def central(self, what: str):
        return self.get(CENTRAL[what], what)


def landmark_table(frames: int, methods: dict) -> tuple:
    """(positions (F, 25, 3) NaN, tracking (F, 25) untracked, ``put(name, value (F, 3) | None, state, method)``)
    for building the 25 landmarks joint by joint: ``put`` writes a landmark, tracked where it is finite, and
    records how it was found in ``methods``."""
    P = np.full((frames, len(JOINTS), 3), np.nan)
    st = np.full((frames, len(JOINTS)), NOT_TRACKED, np.int8)
    idx = {n: i for i, n in enumerate(JOINTS)}

    def put(name, value, state=TRACKED, method=None):
        if value is None:
            return
        P[:, idx[name]] = value
        st[:, idx[name]] = np.where(np.all(np.isfinite(value), axis=1), state, NOT_TRACKED)
        if method:
            methods[name] = method

    return P, st, put


def detect_marker_set(labels) -> str:
    """'plug-in-gait', 'opensim-gait2354', 'opensim-rajagopal' or 'unknown' from the labels present."""
    low = {str(x).strip().lower() for x in labels}
    if {"lasi", "rasi"} <= low:
        return "plug-in-gait"
    if {"r.asis", "l.asis"} <= low:
        if "r.th1" in low or "r.sh1" in low or "s2" in low:
            return "opensim-rajagopal"
        return "opensim-gait2354"
    return "unknown"


def _rigid_fit(A: np.ndarray, B: np.ndarray):
    """(R, t) minimizing Σ|R a + t − b|² over points A, B (N, 3) (Kabsch, proper rotation)."""
    ca, cb = A.mean(0), B.mean(0)
    H = (A - ca).T @ (B - cb)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, cb - R @ ca


def add_static_markers(dynamic: MarkerSet, static: MarkerSet) -> list:
    """Reconstruct in ``dynamic`` the anatomical markers (:data:`CLUSTERS` keys) that only ``static`` has,
    each carried by ≥ 3 cluster markers of its segment present in both (CAST). Returns the labels added."""
    added = []
    for what, cluster in CLUSTERS.items():
        for S in ("L", "R"):
            if dynamic.side(what, S) is not None:
                continue
            target = static.side(what, S)
            if target is None:
                continue
            label = static.used[f"{S}{what}"]
            names = []
            for c in cluster:
                k_s, k_d = static.lower.get(c.format(S=S).lower()), dynamic.lower.get(c.format(S=S).lower())
                if k_s and k_d and k_s != label and k_d not in names:
                    names.append(k_d)
            if len(names) < 3:
                continue
            ref = np.stack([np.nanmedian(static.markers[static.lower[n.lower()]], axis=0) for n in names])
            tgt = np.nanmedian(target, axis=0)
            if not (np.all(np.isfinite(ref)) and np.all(np.isfinite(tgt))):
                continue
            cur = np.stack([dynamic.markers[n] for n in names], axis=1)  # (F, N, 3)
            out = np.full((cur.shape[0], 3), np.nan)
            for f in range(cur.shape[0]):
                ok = np.all(np.isfinite(cur[f]), axis=1)
                if ok.sum() >= 3:
                    R, t = _rigid_fit(ref[ok], cur[f, ok])
                    out[f] = R @ tgt + t
            dynamic.markers[label] = out
            dynamic.lower[label.lower()] = label
            added.append(label)
    return added


def _unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return v / n


def _pelvis(ms: MarkerSet, where: str):
    """(origin, X anterior, Y up, Z right) (F, 3) each, and (PW, PD) [m]; raises naming missing markers."""
    la, ra = ms.side("ASI", "L"), ms.side("ASI", "R")
    lp, rp = ms.side("PSI", "L"), ms.side("PSI", "R")
    back = 0.5 * (lp + rp) if lp is not None and rp is not None else ms.central("SACR")
    missing = [n for n, v in (("LASI/L.ASIS", la), ("RASI/R.ASIS", ra), ("LPSI+RPSI or SACR/V.Sacral/S2", back))
               if v is None]
    if missing:
        raise CaptureError(f"{where}: pelvis markers missing: {', '.join(missing)} (needed for the hip centres)")
    o = 0.5 * (la + ra)
    Z = _unit(ra - la)
    X = o - back
    X = _unit(X - np.sum(X * Z, -1, keepdims=True) * Z)
    Y = np.cross(Z, X)
    pw = float(np.nanmedian(np.linalg.norm(ra - la, axis=-1)))
    pd = float(np.nanmedian(np.linalg.norm(o - back, axis=-1)))
    return o, X, Y, Z, pw, pd


def _midpoint_or_offset(lat, med, width, marker_d, medial_dir):
    """(F, 3) joint centre and the method used ('midpoint' | 'width-offset' | None)."""
    if lat is None:
        return None, None
    if med is not None:
        return 0.5 * (lat + med), "midpoint"
    if width is None:
        return None, None
    if callable(medial_dir):  # the medial axis is orthogonal to proximal → centre: two fixed-point passes
        centre = lat
        for _ in range(3):
            centre = lat + 0.5 * (width + marker_d) * medial_dir(centre)
        return centre, "width-offset"
    return lat + 0.5 * (width + marker_d) * medial_dir, "width-offset"


def _medial(ml_left: np.ndarray, axis: np.ndarray, S: str) -> np.ndarray:
    """Unit medial direction (F, 3) of a side-S segment with long ``axis`` (F, 3): the pelvis's right→left
    axis ``ml_left`` toward the midline, orthogonal to the segment."""
    d = ml_left if S == "R" else -ml_left
    a = _unit(axis)
    return _unit(d - np.sum(d * a, -1, keepdims=True) * a)


def landmarks_from_markers(markers: dict, source: str = "", widths: dict | None = None,
                           static: dict | None = None) -> tuple:
    """(positions (F, 25, 3) [m], tracking (F, 25) int8, report) from ``markers`` ``{label: (F, 3)}`` [m].

    ``widths``: optional subject measurements [m]: ``{"LKneeWidth", "RKneeWidth", "LAnkleWidth", "RAnkleWidth",
    "LElbowWidth", "RElbowWidth", "LWristWidth", "RWristWidth", "MarkerDiameter"}``. ``static``: markers of a
    static trial of the same subject (for the markers only it has; module docstring). Raises
    :class:`CaptureError` naming the missing markers when the pelvis or the legs cannot be placed."""
    widths = widths or {}
    ms = MarkerSet(markers, source)
    F = next(iter(ms.markers.values())).shape[0] if ms.markers else 0
    if F == 0:
        raise CaptureError(f"{source}: no marker trajectories")
    report = {"marker_set": detect_marker_set(ms.markers), "static_markers_added": [], "methods": {}}
    if static is not None:
        report["static_markers_added"] = add_static_markers(ms, MarkerSet(static, source))
    marker_d = widths.get("MarkerDiameter", DEFAULT_MARKER_DIAMETER)
    P, st, put = landmark_table(F, report["methods"])
    idx = {n: i for i, n in enumerate(JOINTS)}

    o, X, Y, Z, pw, pd = _pelvis(ms, source)
    report["pelvis_width_m"], report["pelvis_depth_m"] = pw, pd
    hip = {}
    for S, sign in (("L", -1.0), ("R", 1.0)):
        x, y, z = -0.24 * pd - 0.0099, -0.30 * pw - 0.0109, sign * (0.33 * pw + 0.0073)
        hip[S] = o + x * X + y * Y + z * Z
    ml_left = -Z
    side_name = {"L": "Left", "R": "Right"}
    missing = []
    for S in ("L", "R"):
        s = side_name[S]
        put(f"Hip{s}", hip[S], method="Harrington 2007")
        kl, km = ms.side("KNE", S), ms.side("KNM", S)
        knee, how = _midpoint_or_offset(kl, km, widths.get(f"{S}KneeWidth"), marker_d,
                                        lambda c, S=S: _medial(ml_left, c - hip[S], S))
        if knee is None:
            missing.append(f"{S}KNE (+{S}KNEin or {S}KneeWidth)" if kl is None else f"{S}KNEin or {S}KneeWidth")
        put(f"Knee{s}", knee, method=how)
        al, am = ms.side("ANK", S), ms.side("ANM", S)
        ankle, how = (None, None) if knee is None else _midpoint_or_offset(
            al, am, widths.get(f"{S}AnkleWidth"), marker_d, lambda c, k=knee, S=S: _medial(ml_left, c - k, S))
        if ankle is None and knee is not None:
            missing.append(f"{S}ANK (+{S}ANKin or {S}AnkleWidth)" if al is None else f"{S}ANKin or {S}AnkleWidth")
        put(f"Ankle{s}", ankle, method=how)
        toe = ms.side("TOE", S)
        if toe is None:
            missing.append(f"{S}TOE")
        put(f"Foot{s}", toe, method="toe marker")
    if missing:
        raise CaptureError(f"{source}: leg markers missing: {', '.join(missing)}")
    put("SpineBase", 0.5 * (hip["L"] + hip["R"]), method="mid hip centres")
    # trunk and head
    c7, clav, t10, strn = ms.central("C7"), ms.central("CLAV"), ms.central("T10"), ms.central("STRN")
    lsho, rsho = ms.side("SHO", "L"), ms.side("SHO", "R")
    lcl, rcl = ms.side("CLAVICLE", "L"), ms.side("CLAVICLE", "R")
    if c7 is not None and clav is not None:
        sps, how = 0.5 * (c7 + clav), "mid C7-CLAV"
    elif lcl is not None and rcl is not None:
        sps, how = 0.5 * (lcl + rcl), "mid clavicle markers"
    elif lsho is not None and rsho is not None:
        sps, how = 0.5 * (lsho + rsho), "mid acromions"
    else:
        sps, how = None, None
    put("SpineShoulder", sps, method=how)
    base = P[:, idx["SpineBase"]]
    if t10 is not None and strn is not None:
        put("SpineMid", 0.5 * (t10 + strn), method="mid T10-STRN")
    elif sps is not None:
        put("SpineMid", 0.5 * (base + sps), method="midway SpineBase-SpineShoulder")
    heads = [ms.side(w, S) for w in ("FHD", "BHD") for S in ("L", "R")]
    heads = [h for h in heads if h is not None]
    temples = [t for t in (ms.side("TEMPLE", "L"), ms.side("TEMPLE", "R")) if t is not None]
    head = None
    if len(heads) >= 3:
        head, how, state = np.mean(heads, axis=0), "mean of head markers", TRACKED
    elif len(temples) == 2:
        head, how, state = 0.5 * (temples[0] + temples[1]), "mid temples", TRACKED
    elif sps is not None:
        # no head markers: 0.45 trunk lengths above SpineShoulder along the trunk (de Leva proportions)
        head, how, state = sps + 0.45 * (sps - base), "inferred along the trunk", INFERRED
    if head is not None:
        put("Head", head, state, how)
        put("Neck", 0.5 * (sps + head), state, "midway SpineShoulder-Head")
    down = None
    if sps is not None:
        lower = 0.5 * (t10 + strn) if t10 is not None and strn is not None else base
        down = _unit(lower - sps)
    for S in ("L", "R"):
        s = side_name[S]
        sho = ms.side("SHO", S)
        if sho is None or down is None:
            continue
        put(f"Shoulder{s}", sho + SHOULDER_OFFSET * down, method="acromion marker 50 mm down the thorax")
        el, em = ms.side("ELB", S), ms.side("ELM", S)
        elbow, how = _midpoint_or_offset(el, em, widths.get(f"{S}ElbowWidth"), marker_d,
                                         lambda c, sho=sho, S=S: _medial(ml_left, c - sho, S))
        if elbow is None:
            elbow, how = el, "lateral elbow marker"
        put(f"Elbow{s}", elbow, method=how)
        wa, wb = ms.side("WRA", S), ms.side("WRB", S)
        wrist = 0.5 * (wa + wb) if wa is not None and wb is not None else wa
        put(f"Wrist{s}", wrist, method="mid wrist markers" if wb is not None else "wrist marker")
        if wrist is None or elbow is None:
            continue
        fin = ms.side("FIN", S)
        along = _unit(wrist - elbow)
        if fin is not None:
            hand, state, how = fin, TRACKED, "finger marker"
        else:
            hand, state, how = wrist + HAND_LENGTH * along, INFERRED, "inferred: wrist + 0.08 m along the forearm"
        put(f"Hand{s}", hand, state, how)
        put(f"HandTip{s}", wrist + 1.6 * (hand - wrist), INFERRED, "inferred")
        side_dir = _medial(ml_left, hand - wrist, S)
        put(f"Thumb{s}", wrist + 0.6 * (hand - wrist) + 0.04 * side_dir, INFERRED, "inferred")
    if not (st[:, idx["SpineShoulder"]] > 0).any():  # a lower-body marker set: no trunk, head or arm markers
        report["upper_body"] = synthesize_upper_body(P, st, put, idx)
    report["markers_used"] = dict(ms.used)
    report["landmarks_missing"] = [n for n in JOINTS if not (st[:, idx[n]] > 0).any()]
    return P, st, report


#: de Leva (1996, male) lengths [mm] of the segments a synthesized upper body is built from, and the thigh + shank
#: it is scaled by: trunk MIDH→CERV, head+neck CERV→VERT, upper arm, forearm; the biacromial half-width (~0.115 ×
#: stature, anthropometric surveys) and the Kinect hand landmark's distance from the wrist (mid-hand)
UPPER_BODY_MM = {"legs": 422.2 + 434.0, "trunk": 531.9, "head_neck": 242.9, "upper_arm": 281.7, "forearm": 268.9,
                 "shoulder_half_width": 200.0, "hand": 43.1}


def synthesize_upper_body(P: np.ndarray, st: np.ndarray, put, idx: dict) -> dict:
    """Place the trunk, head and arms of a trial that has leg and pelvis markers only (Plug-in Gait lower body):
    a rigid upright trunk on SpineBase, the head above it and the arms hanging at its sides, turning with the
    pelvis's heading about the vertical; lengths are de Leva's proportions (:data:`UPPER_BODY_MM`) scaled by the
    trial's own thigh + shank length. Every such landmark is *inferred* (tracking state 1); the walk's upper body
    is then a passive rider, which is what the trial can tell. The vertical is the legs' mean direction (ankle
    → hip, medians over the trial: legs swing symmetrically about it); the heading is the hip axis's horizontal
    direction per frame. Returns the report entry."""
    def joint(n):
        return P[:, idx[n]]

    legs = []
    for s in ("Left", "Right"):
        legs.append(np.nanmedian(np.linalg.norm(joint(f"Hip{s}") - joint(f"Knee{s}"), axis=-1))
                    + np.nanmedian(np.linalg.norm(joint(f"Knee{s}") - joint(f"Ankle{s}"), axis=-1)))
    unit_m = float(np.nanmean(legs)) / UPPER_BODY_MM["legs"]  # metres per de Leva millimetre
    up = np.nanmedian(0.5 * (joint("HipLeft") + joint("HipRight")) - 0.5 * (joint("AnkleLeft") + joint("AnkleRight")),
                      axis=0)
    if not np.all(np.isfinite(up)) or not np.isfinite(unit_m):
        return {"synthesized": False, "reason": "the legs give no vertical or length"}
    up = up / np.linalg.norm(up)
    right = joint("HipRight") - joint("HipLeft")
    right = right - (right @ up)[:, None] * up
    right /= np.linalg.norm(right, axis=-1, keepdims=True)
    L = {k: v * unit_m for k, v in UPPER_BODY_MM.items()}
    base = joint("SpineBase")
    how = "synthesized: lower-body marker set (de Leva proportions on the pelvis)"
    sps = base + L["trunk"] * up
    head = sps + 0.5 * L["head_neck"] * up
    put("SpineShoulder", sps, INFERRED, how)
    put("SpineMid", base + 0.5 * L["trunk"] * up, INFERRED, how)
    put("Head", head, INFERRED, how)
    put("Neck", 0.5 * (sps + head), INFERRED, how)
    for s, sign in (("Left", -1.0), ("Right", 1.0)):
        shoulder = sps + sign * L["shoulder_half_width"] * right
        elbow = shoulder - L["upper_arm"] * up
        wrist = elbow - L["forearm"] * up
        hand = wrist - L["hand"] * up
        put(f"Shoulder{s}", shoulder, INFERRED, how)
        put(f"Elbow{s}", elbow, INFERRED, how)
        put(f"Wrist{s}", wrist, INFERRED, how)
        put(f"Hand{s}", hand, INFERRED, how)
        put(f"HandTip{s}", wrist + 1.6 * (hand - wrist), INFERRED, how)
        put(f"Thumb{s}", wrist + 0.6 * (hand - wrist) - sign * 0.04 * right, INFERRED, how)
    return {"synthesized": True, "method": how, "scale_m_per_de_leva_mm": unit_m,
            "trunk_m": L["trunk"], "vertical": up.tolist()}
