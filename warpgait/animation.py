"""A motion you can watch: captured (target) and simulated stick figures overlaid, as an animated GIF.

Two panels in the world frame (Y up; the character walks along +Z, X to its left): a **side view** (Z
horizontal, Y up) and a **front view** (X horizontal, Y up), each following the captured pelvis so the figure
stays in view over a walk of several metres; the captured motion in grey, the simulated one in colour, a
segment a line from each body's origin to its child's, every body origin a dot, the floor (Y = 0) a line.
Frames are taken every ≥ 0.1 s (≤ 10 fps) over at most :data:`MAX_SECONDS`, in a small figure, so a GIF stays
well under 1 MB and takes a few seconds to write (each frame rendered once by matplotlib's Agg canvas, the GIF
written by Pillow). The file is written
atomically (a temporary file, then one rename), so a failed drawing leaves no partial GIF behind;
:func:`try_write_comparison_gif` turns any failure into a returned message, so a run's other outputs are
never lost to it.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .runfolder import atomic_write_bytes

MAX_FPS = 10.0
MAX_SECONDS = 6.0
FIGSIZE = (6.0, 3.2)  # inches
DPI = 80
CAPTURED_COLOUR, SIMULATED_COLOUR = "0.55", "tab:red"


def _frames(n: int, dt: float) -> np.ndarray:
    """Indices of the frames to draw: every ``ceil(0.1 s / dt)``-th frame within the first MAX_SECONDS."""
    step = max(1, int(np.ceil(1.0 / (MAX_FPS * dt) - 1e-9)))
    last = min(n, int(round(MAX_SECONDS / dt)) + 1)
    return np.arange(0, last, step)


def write_comparison_gif(path, model, target_body_pos: np.ndarray, simulated_body_pos: np.ndarray, dt: float,
                         title: str = "") -> dict:
    """Write the side-by-side animation of ``target_body_pos`` and ``simulated_body_pos`` (F, B, 3) [m], world
    frame, sampled every ``dt`` [s], bodies in ``model``'s order (segments parent → child). The two motions are
    drawn over their common length (the shorter). Returns {"path", "frames", "fps", "seconds", "bytes", "wall_s"}."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t0 = time.perf_counter()
    path = Path(path)
    tgt = np.asarray(target_body_pos, float)
    sim = np.asarray(simulated_body_pos, float)
    B = len(model.bodies)
    if tgt.ndim != 3 or sim.ndim != 3 or tgt.shape[1:] != (B, 3) or sim.shape[1:] != (B, 3):
        raise ValueError(f"body positions must be (F, {B}, 3), got {tgt.shape} and {sim.shape}")
    if not (dt > 0):
        raise ValueError(f"dt must be > 0 s, got {dt!r}")
    n = min(len(tgt), len(sim))
    if n < 1:
        raise ValueError("no frames to draw")
    idx = _frames(n, dt)
    names = model.body_names
    segs = [(names.index(b.parent), i) for i, b in enumerate(model.bodies) if b.parent is not None]
    root = tgt[idx, 0]
    fps = 1.0 / (dt * (idx[1] - idx[0])) if len(idx) > 1 else MAX_FPS
    height = float(np.nanmax(np.concatenate([tgt[idx, :, 1].ravel(), sim[idx, :, 1].ravel()])))
    top = max(1.0, height + 0.1) if np.isfinite(height) else 2.0

    fig, axes = plt.subplots(1, 2, figsize=FIGSIZE, dpi=DPI)
    views = (("side", 2, 1.0), ("front", 0, 1.0))  # (title, horizontal world axis, half width [m])
    artists = []
    for ax, (name, h, half) in zip(axes, views):
        ax.set_aspect("equal")
        ax.set_ylim(-0.05, top)
        ax.set_xlim(-half, half)
        ax.set_title(f"{name} ({'Z' if h == 2 else 'X'}–Y)", fontsize=8)
        ax.tick_params(labelsize=6)
        ax.axhline(0.0, color="0.3", lw=0.8)
        per = {}
        for key, colour in (("captured", CAPTURED_COLOUR), ("simulated", SIMULATED_COLOUR)):
            lines = [ax.plot([], [], color=colour, lw=2.0, solid_capstyle="round")[0] for _ in segs]
            dots = ax.plot([], [], "o", color=colour, ms=2.5)[0]
            per[key] = (lines, dots)
        artists.append((ax, h, half, per))
    axes[0].plot([], [], color=CAPTURED_COLOUR, lw=2, label="captured")
    axes[0].plot([], [], color=SIMULATED_COLOUR, lw=2, label="simulated")
    axes[0].legend(loc="upper left", fontsize=6, frameon=False)
    text = fig.suptitle("", fontsize=8)
    fig.tight_layout()

    def draw(k):
        f = idx[k]
        text.set_text(f"{title}  t = {f * dt:.1f} s".strip())
        for ax, h, half, per in artists:
            c = root[k, h] if np.isfinite(root[k, h]) else 0.0
            ax.set_xlim(c - half, c + half)
            for key, P in (("captured", tgt[f]), ("simulated", sim[f])):
                lines, dots = per[key]
                for (a, b), ln in zip(segs, lines):
                    ln.set_data([P[a, h], P[b, h]], [P[a, 1], P[b, 1]])
                dots.set_data(P[:, h], P[:, 1])

    try:
        # each frame rendered once (matplotlib's FuncAnimation + PillowWriter render it twice), then one GIF
        from PIL import Image

        images = []
        for k in range(len(idx)):
            draw(k)
            fig.canvas.draw()
            images.append(Image.fromarray(np.array(fig.canvas.buffer_rgba())))
        with tempfile.TemporaryDirectory(prefix=".warpgait-gif-") as tmp:
            out = Path(tmp) / "anim.gif"
            images[0].save(out, save_all=True, append_images=images[1:], duration=int(1000.0 / fps), loop=0)
            data = out.read_bytes()
    finally:
        plt.close(fig)
    atomic_write_bytes(path, data)
    return {"path": str(path), "frames": int(len(idx)), "fps": float(fps), "seconds": float(len(idx) / fps),
            "bytes": len(data), "wall_s": time.perf_counter() - t0}


def try_write_comparison_gif(path, model, target_body_pos, simulated_body_pos, dt, title: str = "") -> dict:
    """:func:`write_comparison_gif`, but a failure is reported (``{"path", "error"}``, and one line on stderr)
    instead of raised: the animation is never worth a run's other outputs."""
    try:
        return write_comparison_gif(path, model, target_body_pos, simulated_body_pos, dt, title)
    except Exception as e:  # noqa: BLE001 - any drawing failure
        msg = f"{type(e).__name__}: {e}".splitlines()[0]
        print(f"warpgait: warning: {Path(path).name} not written ({msg})", file=sys.stderr, flush=True)
        return {"path": str(path), "error": msg}
