"""The captured-vs-simulated stick-figure GIF (warpgait.animation): written, a valid GIF with the expected frames,
small; a failure to draw leaves the run's files (and an earlier GIF) as they were."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from warpgait import animation
from warpgait.animation import _frames, try_write_comparison_gif, write_comparison_gif
from warpgait.kinematics import forward_kinematics
from warpgait.standard import standard_human, standing_qpos


@pytest.fixture(scope="module")
def motion():
    """The standard model standing, carried forward along +Z at 1 m/s with a sway: (model, target, simulated)."""
    model = standard_human()
    pos0 = forward_kinematics(model, standing_qpos(model))[0]
    F, dt = 50, 0.04
    t = np.arange(F) * dt
    tgt = pos0[None] + np.stack([0.03 * np.sin(2 * np.pi * t), 0 * t, 1.0 * t], 1)[:, None]
    sim = tgt + np.array([0.05, 0.0, 0.02])
    return model, tgt, sim, dt


def test_gif_written_with_expected_frames(tmp_path, motion):
    model, tgt, sim, dt = motion
    info = write_comparison_gif(tmp_path / "compare.gif", model, tgt, sim[:45], dt, title="test")
    # every ceil(0.1 s / 0.04 s) = 3rd frame of the common 45 frames: 15 frames at 1 / 0.12 s
    assert list(_frames(45, dt)) == list(range(0, 45, 3)) and info["frames"] == 15
    assert info["fps"] == pytest.approx(1 / 0.12)
    with Image.open(tmp_path / "compare.gif") as im:
        assert im.format == "GIF" and im.n_frames == 15 and im.size[0] <= 600
    assert 0 < info["bytes"] == (tmp_path / "compare.gif").stat().st_size < 1_000_000
    assert not [p for p in tmp_path.iterdir() if p.name != "compare.gif"]  # no temporary file left
    # long motions are cut at MAX_SECONDS, fast ones sampled at ≤ MAX_FPS
    assert len(_frames(10_000, 1 / 120)) == int(animation.MAX_SECONDS * animation.MAX_FPS) + 1


def test_a_drawing_error_keeps_the_other_outputs(tmp_path, motion, monkeypatch, capsys):
    model, tgt, sim, dt = motion
    run = tmp_path / "run"
    run.mkdir()
    (run / "summary.json").write_text("{}\n")
    gif = run / "compare.gif"
    write_comparison_gif(gif, model, tgt, sim, dt)
    before = gif.read_bytes()
    # wrong shapes, and a writer that fails half-way: reported, not raised; the earlier GIF is untouched
    bad = try_write_comparison_gif(gif, model, tgt[:, :3], sim, dt)
    assert "error" in bad and "(F, 15, 3)" in bad["error"]

    def broken_save(self, *args, **kw):
        raise RuntimeError("disk full")

    monkeypatch.setattr(Image.Image, "save", broken_save)
    res = try_write_comparison_gif(gif, model, tgt, sim, dt)
    assert "disk full" in res["error"]
    assert "compare.gif not written" in capsys.readouterr().err
    assert gif.read_bytes() == before and (run / "summary.json").read_text() == "{}\n"
    assert sorted(p.name for p in run.iterdir()) == ["compare.gif", "summary.json"]


def test_report_names_the_animations(tmp_path):
    from warpgait.report import markdown_report

    s = {"command": "optimize", "mode": "pair", "fits": {}, "difference": [],
         "animations": {"healthy": {"path": "x/compare_healthy.gif", "frames": 3},
                        "pathological": {"path": "x/compare_pathological.gif", "error": "ValueError: boom"}}}
    markdown_report(s, tmp_path / "report.md")
    text = Path(tmp_path / "report.md").read_text()
    assert "`compare_healthy.gif`" in text and "pathological not written (ValueError: boom)" in text
