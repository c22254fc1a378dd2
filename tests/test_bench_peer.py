"""The benchmarks' MuJoCo peer: it must run the benchmark's physics (no warnings, no reset, sane final state),
and a peer that does not is detected and fails the bench. Small and short runs; no timing is asserted."""

import json
import os

import pytest

pytest.importorskip("mujoco")

from warpgait import bench


def _assert_valid(row):
    assert row["mujoco_valid"], row["mujoco_problems"]
    assert row["mujoco_problems"] == []
    assert set(row["mujoco_warnings"]) >= {"BADQACC", "BADQVEL", "BADQPOS", "CONTACTFULL", "CNSTRFULL"}
    assert all(v == 0 for v in row["mujoco_warnings"].values())
    assert row["mujoco_warning_messages"] == []
    assert row["mujoco_reset_worlds"] == 0
    assert row["mujoco_final_time_s"] == pytest.approx(row["mujoco_expected_time_s"], abs=1e-6)
    y0 = row["mujoco_initial_pelvis_y"]
    assert 0.7 * y0 <= row["mujoco_final_pelvis_y_min"] <= row["mujoco_final_pelvis_y_max"] <= 1.3 * y0
    assert row["mujoco_min_contacts_required"] <= row["mujoco_contacts_min"]
    assert row["mujoco_contacts_max"] <= row["mujoco_contact_points"] == 8
    assert row["mujoco_world_steps_per_s"] > 0 and row["ratio"] > 0


def test_engine_and_walk_peers_are_valid(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # MuJoCo's default warning handler would write MUJOCO_LOG.TXT here
    out = tmp_path / "engine.json"
    assert bench.main(["engine", "--worlds", "1,3", "--seconds", "0.05", "--repeat", "2", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert text.count("MuJoCo peer valid: warnings 0") == 2 and "resets 0" in text and "contacts 8–8 of 8" in text
    rows = json.loads(out.read_text())
    assert [r["worlds"] for r in rows] == [1, 3]
    for r in rows:
        _assert_valid(r)
        assert len(r["warpgait_runs"]) == len(r["mujoco_runs"]) == 2
        assert r["mujoco_world_steps_per_s"] == max(r["mujoco_runs"])
        assert r["mujoco_contacts_min"] == 8  # standing: every contact point touches the ground
        assert r["warpgait_finite"] and r["warpgait_contacts_min"] == 8
        assert (r["precision"], r["fast_math"]) == ("float64", False)  # how its kernels were built (environment)

    out = tmp_path / "walk.json"
    assert bench.main(["walk", "--worlds", "2", "--seconds", "0.1", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "MuJoCo peer valid: warnings 0" in text and "resets 0" in text
    (row,) = json.loads(out.read_text())
    _assert_valid(row)
    assert 240 <= row["mujoco_steps"] <= bench.WALK_PEER_MAX_STEPS and row["mujoco_contacts_min"] >= 1
    assert row["warpgait_terminated"] == 0
    assert not os.path.exists(tmp_path / "MUJOCO_LOG.TXT")


def test_diverging_walk_peer_is_detected():
    """The former walk peer (damping computed explicitly in Python) blows up at the light feet: MuJoCo warns
    and resets the world, and the bench raises."""
    with pytest.raises(bench.PeerInvalid) as err:
        bench.bench_walk((1,), seconds=0.1, peer_explicit_damping=True)
    row = err.value.rows[-1]
    assert not row["mujoco_valid"]
    assert row["mujoco_warnings"]["BADQACC"] >= 1 and row["mujoco_reset_worlds"] == 1
    assert "BADQACC" in str(err.value) and "reset" in str(err.value)


def test_broken_engine_peer_is_detected_and_fails_the_cli(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    # a huge stiffness: MuJoCo's explicit joint springs diverge, the worlds are reset
    with pytest.raises(bench.PeerInvalid) as err:
        bench.bench_engine((2,), seconds_per_case=0.02, kp=1e7)
    row = err.value.rows[-1]
    assert row["mujoco_warnings"]["BADQACC"] >= 1 and row["mujoco_reset_worlds"] == 2
    assert row["warpgait_finite"]  # warpgait's implicit PD holds it
    # a huge step: no warning, but the model sinks through the ground
    with pytest.raises(bench.PeerInvalid, match="pelvis height"):
        bench.bench_engine((1,), seconds_per_case=0.02, peer_dt=0.02)
    assert not os.path.exists(tmp_path / "MUJOCO_LOG.TXT")

    # the CLI: the table, the JSON with the invalid row, one error line, exit status 1
    orig = bench._mujoco_rate
    monkeypatch.setattr(bench, "_mujoco_rate", lambda *a, **k: orig(*a, **{**k, "dt": 0.02}))
    out = tmp_path / "bad.json"
    assert bench.main(["engine", "--worlds", "1", "--seconds", "0.02", "--json", str(out)]) == 1
    cap = capsys.readouterr()
    assert "INVALID" in cap.out and "problem: final pelvis height" in cap.out
    assert cap.err.count("\n") == 1 and cap.err.startswith("warpgait bench: error: bench engine: MuJoCo peer invalid")
    (row,) = json.loads(out.read_text())
    assert row["mujoco_valid"] is False


@pytest.mark.parametrize("args, option", [(["engine", "--worlds", "0"], "--worlds"),
                                          (["engine", "--worlds", "abc"], "--worlds"),
                                          (["generation", "--worlds", "0"], "--worlds"),
                                          (["walk", "--seconds", "0"], "--seconds"),
                                          (["walk", "--repeat", "0"], "--repeat")])
def test_bad_bench_options_are_one_line_and_exit_2(args, option, capsys):
    from warpgait.cli import main

    assert main(["bench", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and option in err and "Traceback" not in err


def test_mjwarp_peer_runs_the_same_standing_workload():
    """MJWarp (optional, `pip install warpgait[bench]`) on the CPU backend: a tiny engine bench with it as the
    second peer reports a valid run (clock, pelvis height, contacts per world) and a ratio."""
    pytest.importorskip("mujoco_warp")
    from warpgait.bench import bench_engine

    rows = bench_engine(worlds=(2,), device="cpu", seconds_per_case=0.01, peer=False, mjwarp=True, mjwarp_steps=20)
    r = rows[0]
    assert r["mjwarp_valid"], r["mjwarp_problems"]
    assert r["mjwarp_contacts_per_world"] == 8 and r["ratio_mjwarp"] > 0
    assert abs(r["mjwarp_final_pelvis_y_min"] - r["warpgait_min_pelvis_y"]) < 0.01


def test_generation_bench_times_mjwarp_on_the_same_worlds_and_steps():
    pytest.importorskip("mujoco_warp")
    from warpgait.bench import bench_generation

    rows = bench_generation(worlds=(2,), duration=0.05, single_max=1, mjwarp=True, mjwarp_steps=10)
    r = rows[0]
    assert r["mjwarp_valid"], r["mjwarp_problems"]
    assert r["mjwarp_s_per_generation"] > 0 and r["ratio_mjwarp"] > 0


def test_mjwarp_clock_check_counts_float32_steps():
    """MJWarp's clock is float32 (``time += timestep``): on an H200 its 2,410 steps of 1/2400 s (10 warm-up, 2,400 timed)
    read 1.0042012 s, which the bench took for a missing step because it also counted the graph capture (a capture
    records a step without running it) and expected 2,411. The check now counts only run steps and accumulates the
    clock in its dtype (3.5e-5 s of float32 drift here), so one missed or extra step still shows."""
    import numpy as np

    from warpgait.bench_mjwarp import accumulated_clock

    dt = 1 / 2400
    assert accumulated_clock(2410, dt, np.dtype(np.float32)) == pytest.approx(1.0042012, abs=1e-7)
    assert abs(accumulated_clock(2410, dt, np.dtype(np.float32)) - 2410 * dt) > 3e-5
    assert accumulated_clock(2410, dt, np.dtype(np.float64)) == pytest.approx(2410 * dt, abs=1e-12)
    for n in (2409, 2411):
        assert abs(accumulated_clock(n, dt, np.dtype(np.float32)) - 1.0042012) > 0.9 * dt
