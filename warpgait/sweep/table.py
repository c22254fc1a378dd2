"""The sweep's results table (one row per fit) as CSV and Markdown, and one plot per axis."""

from __future__ import annotations

import csv
import io
import math
import re
from pathlib import Path

from ..runfolder import atomic_write_bytes, atomic_write_text


class Table:
    """Rows (dicts, one per fit, in the sweep's order) over ``columns``; what :func:`warpgait.sweep.run` returns.

    ``table.rows``, ``table.columns``, ``table.column("max_error_kg")``, ``table.row("case=shank,seed=0")``,
    ``table.to_csv()``, ``table.to_markdown()``; ``len(table)``, iteration over rows."""

    def __init__(self, rows: list, columns: list | None = None):
        self.rows = list(rows)
        if columns is None:
            columns = []
            for r in self.rows:
                columns += [k for k in r if k not in columns]
        self.columns = list(columns)

    def __len__(self):
        return len(self.rows)

    def __iter__(self):
        return iter(self.rows)

    def __repr__(self):
        return f"Table({len(self.rows)} rows × {len(self.columns)} columns)"

    def column(self, name: str) -> list:
        return [r.get(name) for r in self.rows]

    def row(self, fit: str) -> dict:
        for r in self.rows:
            if r.get("fit") == fit:
                return r
        raise KeyError(fit)

    def to_csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(self.columns)
        for r in self.rows:
            w.writerow(["" if r.get(c) is None else _csv_value(r.get(c)) for c in self.columns])
        return buf.getvalue()

    def to_markdown(self) -> str:
        """The table without columns that are empty or zero in every row (e.g. Δ of segments nothing moved)."""
        cols = [c for c in self.columns if any(r.get(c) not in (None, "", 0, 0.0) for r in self.rows)
                or c in ("fit", "state")]
        lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        for r in self.rows:
            lines.append("| " + " | ".join(_md_value(r.get(c)) for c in cols) + " |")
        return "\n".join(lines) + "\n"


def _csv_value(v):
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, bool):
        return str(v).lower()
    return v


def _md_value(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}" if math.isfinite(v) else str(v)
    return str(v).replace("|", "\\|")


def write_table(table: Table, folder: Path) -> dict:
    folder = Path(folder)
    atomic_write_text(folder / "results.csv", table.to_csv())
    atomic_write_text(folder / "results.md", table.to_markdown())
    return {"csv": str(folder / "results.csv"), "markdown": str(folder / "results.md")}


def _numeric(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def plot_axes(table: Table, axes: dict, metric: str, folder: Path) -> dict:
    """One PNG per axis: ``metric`` of each finished fit against the axis's values (in the axis's order), with
    the mean per value. Returns {axis: path} (an axis without a numeric ``metric`` is left out)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = {}
    for axis, labels in axes.items():
        pts = [(labels.index(r[axis]), r[metric]) for r in table.rows
               if r.get(axis) in labels and _numeric(r.get(metric))]
        if not pts:
            continue
        fig, ax = plt.subplots(figsize=(max(4.0, 0.6 * len(labels) + 2), 3.4))
        xs = [x for x, _ in pts]
        ax.scatter(xs, [y for _, y in pts], s=18, alpha=0.6, label="fits")
        means = [(i, sum(y for x, y in pts if x == i) / sum(1 for x, _ in pts if x == i))
                 for i in range(len(labels)) if any(x == i for x, _ in pts)]
        ax.plot([i for i, _ in means], [m for _, m in means], "o-", color="tab:red", ms=4, lw=1, label="mean")
        ax.set_xticks(range(len(labels)))
        ax.set_xticklabels(labels, rotation=30 if len(labels) > 6 else 0, ha="right" if len(labels) > 6 else "center")
        ax.set_xlabel(axis)
        ax.set_ylabel(metric)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(f"{metric} by {axis} ({len(pts)} fits)")
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
        plt.close(fig)
        path = folder / f"plot_{re.sub(r'[^A-Za-z0-9._-]+', '_', axis)}.png"
        atomic_write_bytes(path, buf.getvalue())
        out[axis] = str(path)
    return out
