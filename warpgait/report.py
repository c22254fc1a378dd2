"""Plots and the Markdown report of an identification run (matplotlib, Agg backend; files written atomically)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from .runfolder import atomic_write_bytes, atomic_write_text


def _figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    _figure().close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def plot_loss(histories: dict, path) -> Path:
    """Best-so-far and generation-best loss per generation, one line per fit."""
    plt = _figure()
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, hist in histories.items():
        if not hist:
            continue
        g = np.arange(1, len(hist) + 1)
        ax.plot(g, [h["best_so_far"] for h in hist], label=f"{label} (best so far)")
        ax.plot(g, [h["best"] for h in hist], alpha=0.35, lw=0.8, label=f"{label} (generation best)")
    ax.set_xlabel("generation")
    ax.set_ylabel("loss")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("CMA-ES loss")
    return _save(fig, path)


def plot_dmass(rows: list, path, truth: dict | None = None) -> Path:
    """Bar chart of Δmass per segment (pathological − healthy) with 1-σ error bars; the truth as markers."""
    plt = _figure()
    fig, ax = plt.subplots(figsize=(8, 4))
    names = [r["body"] for r in rows]
    d = [r["dmass_kg"] for r in rows]
    err = [r["dmass_sd_kg"] or 0.0 for r in rows]
    ax.bar(names, d, yerr=err, capsize=3, color="tab:blue", label="fitted Δmass")
    if truth:
        ax.scatter([n for n in names if n in truth], [truth[n] for n in names if n in truth], color="tab:red",
                   zorder=3, label="truth")
    ax.axhline(0, color="k", lw=0.6)
    ax.set_ylabel("Δmass [kg]")
    ax.tick_params(axis="x", rotation=60)
    ax.legend(fontsize=8)
    ax.set_title("Δmass per segment (pathological − healthy)")
    return _save(fig, path)


def plot_angle_overlays(model, target, recording, path, joints=("hip_l", "hip_r", "knee_l", "knee_r",
                                                                "ankle_l", "ankle_r")) -> Path:
    """Sagittal joint angles [deg] (rotation about the left axis X of child relative to parent) of the captured
    target and the simulated best fit."""
    from .model import quat_to_matrix

    plt = _figure()
    names = model.body_names
    parents = model.parent_indices
    jn = model.joint_names
    fig, axes = plt.subplots(len(joints) // 2, 2, figsize=(9, 2.2 * (len(joints) // 2)), sharex=True)
    F = min(target.num_frames, recording.num_frames)
    t = target.time[:F]

    def flexion(quats, i):
        p = parents[i]
        out = np.empty(F)
        for f in range(F):
            R = quat_to_matrix(quats[f, p]).T @ quat_to_matrix(quats[f, i])
            out[f] = np.degrees(np.arctan2(R[2, 1], R[1, 1]))
        return out

    for ax, j in zip(axes.ravel(), joints):
        if j not in jn:
            continue
        i = jn.index(j)
        ax.plot(t, flexion(target.body_quat, i), label="captured", color="k")
        ax.plot(t, flexion(recording.body_quat[0], i), label="simulated", color="tab:orange")
        ax.set_title(f"{j} ({names[i]})", fontsize=9)
        ax.set_ylabel("deg")
        ax.grid(alpha=0.3)
    axes.ravel()[0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    return _save(fig, path)


def markdown_report(summary: dict, path) -> Path:
    """A short Markdown report of an optimize run."""
    lines = ["# warpgait optimize", ""]
    inp = summary.get("inputs", {})
    lines += [f"- healthy: `{inp.get('healthy')}`", f"- pathological: `{inp.get('pathological')}`",
              f"- person: {inp.get('height_m')} m, {inp.get('mass_kg')} kg; mode {summary.get('mode')}", ""]
    for key in ("healthy", "pathological"):
        f = summary.get("fits", {}).get(key)
        if f:
            status = "fell" if f["fell"] else "walked"
            lines.append(f"- {key} fit: loss {f['loss']:.4g} ({status}), {f['evaluations']} evaluations, "
                         f"{f['wall_s']:.1f} s")
    lines += ["", "## Δ per segment (pathological − healthy)", "",
              "| body | mass healthy [kg] | mass pathological [kg] | Δmass [kg] | ± 1 SD [kg] | ≠ 0? | "
              "position on segment | ΔIxx ΔIyy ΔIzz [kg·m²] |", "|---|---:|---:|---:|---:|---|---:|---|"]
    for r in summary.get("difference", []):
        sd = "" if r.get("dmass_sd_kg") is None else f"{r['dmass_sd_kg']:.3f}"
        dist = "" if r.get("distinguishable") is None else ("yes" if r["distinguishable"] else "no")
        pos = "" if r.get("position_fraction") is None else f"{r['position_fraction']:.2f}"
        di = " ".join(f"{v:+.4f}" for v in r["dinertia_kgm2"])
        lines.append(f"| {r['body']} | {r['mass_healthy_kg']:.3f} | {r['mass_pathological_kg']:.3f} | "
                     f"{r['dmass_kg']:+.3f} | {sd} | {dist} | {pos} | {di} |")
    top = max(summary.get("difference", []), key=lambda r: abs(r["dmass_kg"]), default=None)
    if top:
        lines += ["", f"Largest change: **{top['body']}**, {top['dmass_kg']:+.2f} kg."]
    ch = summary.get("change")
    if ch:
        lines += ["", f"Change search: {ch['method']}. Segments kept: {', '.join(ch['selected'])}. Best single-segment "
                  "hypotheses (loss removed against no change):", ""]
        for h in [h for h in ch["hypotheses"] if h["body"]][:6]:
            lines.append(f"- {h['body']} at {h['position']:.2f} of its length, {h['kg']:.2f} kg: loss {h['loss']:.4g} "
                         f"({h['loss_removed']:+.4g})")
        sets = [r for r in (ch.get("segment_sets") or []) if r.get("bodies")]
        if sets:
            lines += ["", "No single segment can hold the weighed difference: the sets of segments that can (each "
                      "member needed) ranked instead:", ""]
            for r in sets[:6]:
                parts = ", ".join(f"{b} {kg:.2f} kg at {s:.2f}" for b, kg, s in zip(r["bodies"], r["kg"], r["position"]))
                lines.append(f"- {parts}: loss {r['loss']:.4g} ({r['loss_removed']:+.4g})")
        sel = ch.get("selection") or {}
        if "loss_sparse" in sel:
            alone = "; ".join(f"{'+'.join(c)} alone {l:.4g}" for c, l in zip(sel["sparse_candidates"], sel["loss_sparse"]))
            starts = f" (mean losses over {sel['starts']} indistinguishable starts)" if sel.get("starts") else ""
            lines += ["", f"Model choice{starts}: {alone}; {', '.join(sel['joint_segments'])} jointly "
                      f"{sel['loss_joint']:.4g}. "
                      f"The joint model is kept only when it beats the best single model by more than "
                      f"{sel['threshold']:.3g} ({sel['margin']:g} × the loss's chaotic SD {sel['chaos_sd']:.3g}): "
                      f"**{sel['chosen']}**. Bootstrap replicas' choices: "
                      + ", ".join(f"{n} {c}" for n, c in sel["replica_choices"].items()) + f" (of {sel['replicas']})"
                      + (f"; kept: the most frequent choice, the unweighted fit's included (its own: "
                         f"{sel['unweighted_choice']})." if sel.get("vote") else ".")]
    drift = summary.get("sideways_drift")
    if drift:
        lines += ["", "Sideways drift of the best simulated walk against its capture [m/s]: " + ", ".join(
            f"{k} {d['difference_mps']:+.4f}" for k, d in drift.items())]
    forces = {k: g for k, g in (summary.get("ground_forces") or {}).items() if g}
    if forces:
        lines += ["", "Measured ground forces in the loss (the `grf` term), frames with a known force per foot "
                  "(left / right of all): " + ", ".join(
                      f"{k} {g['measured_frames']['left']} / {g['measured_frames']['right']} of {g['frames']}"
                      for k, g in forces.items())]
    anims = summary.get("animations") or {}
    failed = [f"{k} not written ({a['error']})" for k, a in anims.items() if a.get("error")]
    lines += ["", f"Uncertainty: {summary.get('uncertainty', '')}.", "", "Plots: `loss.png`, `dmass.png`, "
              "`angles_healthy.png`, `angles_pathological.png`. USD: `compare_healthy.usda`, "
              "`compare_pathological.usda`. Animations (captured grey, simulated red): "
              + (", ".join(f"`compare_{k}.gif`" for k, a in anims.items() if not a.get("error")) or "none")
              + (f" — {'; '.join(failed)}" if failed else "") + ".", ""]
    return atomic_write_text(path, "\n".join(lines))
