"""Gait-lab sample trials through warpgait's capture stage: every C3D of ``shared/data/c3d-gaitlab`` and the two
OpenSim walks of ``shared/data/opensim-walk``.

Per trial: read (markers → landmarks), the subject's mass/height from the file, calibrate (``prepare_capture``:
clean, calibrate, personal model) — the measured stature (posture-independent segment lengths, before scaling)
against the file's height, the personal model's mass against the file's — the force-plate body-weight check
(:func:`warpgait.capture.forceplates.body_weight_check`), and, for the walks, whether ``warpgait capture FILE``
(height/mass from the file, ``--extra-seconds 0``) converts it to a controller that walks the capture's duration
(run once per trial; its wall time is reported).

    python bench/gaitlab_data.py [--data ../shared/data] [--no-convert]

Writes bench/results/gaitlab_data.json and .md.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OPENSIM = (("gait2354_subject01/subject01_walk1.trc", "gait2354_subject01/subject01_walk1_grf.mot"),
           ("gait2354_subject01/subject01_static.trc", None),
           ("rajagopal2016_walk/motion_capture_walk.trc", "rajagopal2016_walk/grf_walk.mot"),
           ("rajagopal2016_walk/static_walk_1.trc", None))


def one(path: Path, mot: Path | None, convert: bool) -> dict:
    from warpgait.capture.forceplates import body_weight_check, c3d_force_plates, read_grf_mot
    from warpgait.capture.gaitlab import c3d_point, open_c3d, read_c3d, read_trc
    from warpgait.prepare import prepare_capture

    r = {"file": f"{path.parent.name}/{path.name}", "static": "static" in path.name.lower()
         or "calibration" in path.name.lower()}
    try:
        cap = read_c3d(path) if path.suffix.lower() == ".c3d" else read_trc(path)
    except Exception as e:  # noqa: BLE001 - the bench reports every failure
        r["read_error"] = str(e)
        return r
    subj = cap.report["subject"]
    lm = cap.report["landmarks"]
    r.update(frames=cap.num_frames, duration_s=float(cap.time[-1] - cap.time[0]), frame=cap.frame,
             marker_set=lm["marker_set"], mass_kg=subj["mass_kg"], height_m=subj["height_m"],
             subject_from=subj["from"], landmarks_missing=lm["landmarks_missing"],
             static_markers_added=lm["static_markers_added"],
             inferred=[k for k, v in lm["methods"].items() if str(v).startswith("inferred")])
    # force plates
    try:
        is_c3d = path.suffix.lower() == ".c3d"
        c3d = open_c3d(path) if is_c3d else None  # read once: the plates with and without their zero offsets
        fp = c3d_force_plates(c3d, str(path)) if is_c3d else (read_grf_mot(mot) if mot else None)
        if fp is not None and fp.plates:
            com = c3d_point(path, "CentreOfMass") if is_c3d else None
            r["body_weight"] = body_weight_check(fp, cap, subj["mass_kg"], com=com)
            r["plates"] = len(fp.plates)
            r["feet"] = [p.foot for p in fp.plates]
            if is_c3d:  # the zero offsets removed, and the check without removing them
                r["zero_offset_n"] = fp.report.get("zero_offset_n")
                r["body_weight_not_zeroed"] = body_weight_check(c3d_force_plates(c3d, str(path), zero=False), cap,
                                                                subj["mass_kg"], com=com)
    except Exception as e:  # noqa: BLE001
        r["plates_error"] = str(e)
    # calibration and personal model
    if subj["height_m"] and subj["mass_kg"]:
        try:
            prep = prepare_capture(path, subj["height_m"], subj["mass_kg"], min_contacts=0 if r["static"] else 2,
                                   grf="auto" if mot is None else mot)
            cal = prep.calibration
            r["calibration"] = {"measured_stature_m": cal.measured_height, "file_height_m": subj["height_m"],
                                "stature_rel_error": cal.measured_height / subj["height_m"] - 1,
                                "scale": cal.scale, "up_axis": cal.up_axis, "forward_axis": cal.forward_axis,
                                "model_mass_kg": prep.model.total_mass,
                                "treadmill_speed_m_s": cal.treadmill_speed * cal.scale,
                                "upper_body_synthesized": bool(lm.get("upper_body", {}).get("synthesized"))}
            gf = prep.report.get("ground_forces")
            if gf:  # the loss's grf term: per foot, the share of the capture's frames with a known ground force
                r["ground_forces_measured_fraction"] = gf["measured_fraction"]
        except Exception as e:  # noqa: BLE001
            r["calibration_error"] = str(e)
    if convert and not r["static"] and "calibration" in r:
        out = Path(tempfile.mkdtemp(prefix="gaitlab-"))
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, "-m", "warpgait.cli", "capture", str(path), "--extra-seconds", "0",
                            "--out", str(out / "run")], capture_output=True, text=True, cwd=ROOT)
        conv = {"exit_code": p.returncode, "wall_s": time.perf_counter() - t0,
                "last_line": (p.stdout.strip().splitlines() or p.stderr.strip().splitlines() or [""])[-1]}
        s = out / "run" / "summary.json"
        if s.exists():
            summ = json.loads(s.read_text())
            sim = summ.get("simulation", {})
            kept = summ.get("cleaning", {}).get("kept") or [0, 0]
            conv.update(capture_duration_s=kept[1] - kept[0], simulated_s=sim.get("duration_s"),
                        terminated=sim.get("terminated"), termination_reason=sim.get("termination_reason"),
                        distance_m=sim.get("forward_distance_m"), mean_speed_m_s=sim.get("mean_speed_m_s"),
                        steps=sim.get("steps"), heading_drift_deg=sim.get("heading_drift_deg"),
                        walks_capture_duration=bool(sim and not sim.get("terminated")))
        r["conversion"] = conv
    return r


def _fractions(f) -> str:
    return "—" if not f else f"{100 * f[0]:.0f} % / {100 * f[1]:.0f} %"


def _setup(cal: dict, static: bool) -> str:
    if not cal:
        return "—"
    belt = cal.get("treadmill_speed_m_s") or 0.0
    return (f"treadmill {belt:.2f} m/s" if belt else "standing" if static else "overground") + (
        ", upper body synthesized" if cal.get("upper_body_synthesized") else "")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data"))
    ap.add_argument("--no-convert", action="store_true")
    ap.add_argument("--from-json", action="store_true", help="rewrite the Markdown table from the JSON results")
    args = ap.parse_args(argv)
    data = Path(args.data)
    trials = [(p, None) for p in sorted((data / "c3d-gaitlab").glob("*.c3d"))]
    trials += [(data / "opensim-walk" / a, data / "opensim-walk" / b if b else None) for a, b in OPENSIM]
    if args.from_json:  # only the tables again, from the committed results
        write_tables(json.loads((ROOT / "bench" / "results" / "gaitlab_data.json").read_text())["trials"])
        return 0
    rows = []
    for path, mot in trials:
        if not path.exists():
            continue
        t0 = time.perf_counter()
        r = one(path, mot, not args.no_convert)
        r["bench_wall_s"] = time.perf_counter() - t0
        print(json.dumps({k: r.get(k) for k in ("file", "calibration", "body_weight", "conversion")}, default=str),
              flush=True)
        rows.append(r)
    res = ROOT / "bench" / "results"
    res.mkdir(parents=True, exist_ok=True)
    (res / "gaitlab_data.json").write_text(json.dumps({"trials": rows}, indent=1, default=str) + "\n")
    write_tables(rows)
    return 0


def _subject_key(r: dict) -> tuple:
    """A trial's subject as the files give it: (folder, mass, height)."""
    return r["file"].split("/")[0], r.get("mass_kg"), r.get("height_m")


def static_plate_weights(rows: list) -> dict:
    """The subject's weight as the plates read it standing: {(folder, file mass, file height): (static trial, mass
    [kg])} from the static trials whose plates carried them throughout (method ``standing``). A lab's stated mass is
    typed in; the same plates' static reading is the weighing a walk's vertical impulse is checked against."""
    out = {}
    for r in rows:
        bw = r.get("body_weight") or {}
        if r.get("static") and bw.get("ok") and bw.get("method") == "standing":
            out[_subject_key(r)] = (r["file"], bw["mass_from_grf_kg"])
    return out


def write_tables(rows: list) -> None:
    res = ROOT / "bench" / "results"
    md = ["# Gait-lab sample trials (bench/gaitlab_data.py)", "",
          "Stature from markers: legs + trunk measured, the head by de Leva's proportion (capture.calibrate); the "
          "markers are not rescaled (their units are exact): the personal model keeps their lengths and takes the "
          "file's height, its head the rest. The plates' zero offsets are removed (median over their unloaded "
          "stretches, capture.forceplates.zero_offset); the GRF error without that in parentheses. A walk's plate mass "
          "is also compared with the same subject's static trial on the same plates (same folder, mass and height "
          "in the file), where there is one: the file's mass is typed in, the static reading is a weighing.", "",
          "| trial | markers | mass (file) | height (file) | stature from markers | model mass | plates: method | "
          "mass from GRF | GRF error (plates not zeroed) | against the static trial's plates | ground force known "
          "(L / R frames) | treadmill / upper body | `warpgait capture` |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    statics = static_plate_weights(rows)
    for r in rows:
        cal, bw, conv = r.get("calibration") or {}, r.get("body_weight") or {}, r.get("conversion")
        stat = (f"{cal['measured_stature_m']:.3f} m ({cal['stature_rel_error']:+.1%})" if cal
                else ("— " + (r.get("calibration_error") or r.get("read_error") or ""))[:90])
        bws = (f"{bw['mass_from_grf_kg']:.1f} kg" if bw.get("ok") else (bw.get("reason") or r.get("plates_error") or "—"))
        err = f"{bw['rel_error']:+.1%}" if bw.get("ok") and "rel_error" in bw else "—"
        raw = r.get("body_weight_not_zeroed") or {}
        if err != "—" and raw.get("ok") and "rel_error" in raw:
            err += f" ({raw['rel_error']:+.1%})"
        ref = statics.get(_subject_key(r))
        vs_static = (f"{bw['mass_from_grf_kg'] / ref[1] - 1:+.1%} ({ref[0].split('/')[-1]}: {ref[1]:.1f} kg)"
                     if ref and bw.get("ok") and ref[0] != r["file"] else "—")
        if conv is None:
            cv = "—"
        elif "simulated_s" in conv:
            cv = (f"{'walks' if conv['walks_capture_duration'] else 'falls'} {conv['simulated_s']:.2f} s of "
                  f"{conv['capture_duration_s']:.2f} s, {conv['distance_m']:.2f} m, {conv['steps']} steps "
                  f"({conv['wall_s']:.0f} s wall)")
        else:
            cv = f"exit {conv['exit_code']}: {conv['last_line'][-120:]}"
        md.append(f"| {r['file']} | {r.get('marker_set', '—')} | {r.get('mass_kg')} | {r.get('height_m')} | {stat} | "
                  f"{cal.get('model_mass_kg', '—') if cal else '—'} | {r.get('plates', 0)}: {bw.get('method', '—')} | "
                  f"{bws} | {err} | {vs_static} | {_fractions(r.get('ground_forces_measured_fraction'))} | {_setup(cal, r['static'])} | {cv} |")
    (res / "gaitlab_data.md").write_text("\n".join(md) + "\n")


if __name__ == "__main__":
    raise SystemExit(main())
