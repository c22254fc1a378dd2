"""Reliability beyond the command line's bad-input corpus: damaged run folders refused on --resume, run-folder
states, the API's refusals, a world that flies away, memory, and the capture package's import boundary."""

from __future__ import annotations

import ast
import contextlib
import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from warpgait.cli import main
from warpgait.errors import OptionError, WarpgaitError
from warpgait.pipeline import SAMPLE_HEALTHY, SAMPLE_PATHOLOGICAL

ROOT = Path(__file__).resolve().parents[1]


def run(argv):
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(argv)
    return rc, err.getvalue().strip()


# ---- optimize --resume on damaged run folders ------------------------------------------------------------------

@pytest.fixture(scope="module")
def prepared_run(tmp_path_factory):
    """A prepared (not yet fitted) optimize run folder of the bundled pair, made by the pipeline's own stages."""
    from warpgait.identify import IdentifyConfig
    from warpgait.pipeline import _save_preparation, check_inputs, create_run, prepare_run, sample_config

    out = tmp_path_factory.mktemp("resume") / "run"
    cfg = IdentifyConfig.from_dict(sample_config())
    inputs, cfg = check_inputs(SAMPLE_HEALTHY, SAMPLE_PATHOLOGICAL, 1.75, 70.0, "male", cfg, out, "walk",
                               "two-capture", {"healthy": 70.0, "pathological": 72.3})
    prepared = prepare_run(None, inputs, cfg, log=lambda *a: None)
    run_dir = create_run(inputs, cfg, out, log=lambda *a: None)
    _save_preparation(run_dir, *prepared)
    return run_dir


def damage(path: Path, how: str):
    data = path.read_bytes()
    if how == "flip":
        b = bytearray(data)
        b[len(b) // 2] ^= 0x10
        path.write_bytes(bytes(b))
    elif how == "truncate":
        path.write_bytes(data[: len(data) // 3])
    elif how == "binary":
        path.write_bytes(bytes(range(256)))
    elif how == "empty":
        path.write_bytes(b"")
    elif how == "lines":  # cut at a line end: a TOML file that still parses, with fields missing
        lines = data.splitlines(keepends=True)
        path.write_bytes(b"".join(lines[: len(lines) // 2]))


@pytest.mark.parametrize("name,how,needle", [
    ("inputs.json", "truncate", "inputs.json"),
    ("inputs.json", "binary", "inputs.json"),
    ("inputs.json", "empty", "inputs.json"),
    ("config.toml", "truncate", "config.toml"),
    ("config.toml", "binary", "config.toml"),
    ("config.toml", "lines", "config.toml: damaged or edited"),
    ("controller.json", "truncate", "controller.json"),
    ("controller.json", "binary", "controller.json"),
    ("start_model.json", "truncate", "start_model.json"),
    ("target_healthy.npz", "truncate", "target_healthy.npz"),
    ("target_healthy.npz", "flip", "target_healthy.npz"),
    ("target_pathological.npz", "binary", "target_pathological.npz"),
    ("target_pathological.npz", "empty", "target_pathological.npz"),
    ("controller_source.json", "binary", "controller_source.json"),
])
def test_resume_refuses_a_damaged_run_folder(prepared_run, tmp_path, name, how, needle):
    folder = tmp_path / "copy"
    shutil.copytree(prepared_run, folder)
    damage(folder / name, how)
    rc, err = run(["optimize", "--resume", str(folder), "--no-progress"])
    assert rc == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert needle in err, err
    assert not (folder / "summary.json").exists()
    assert json.loads((folder / ".warpgait-run.json").read_text())["state"] == "failed"


def test_resume_refuses_wrong_field_types(prepared_run, tmp_path):
    folder = tmp_path / "copy"
    shutil.copytree(prepared_run, folder)
    inputs = json.loads((folder / "inputs.json").read_text())
    for key, value in (("height_m", "tall"), ("mode", "three-capture"), ("weighed_kg", {"healthy": -5})):
        (folder / "inputs.json").write_text(json.dumps(dict(inputs, **{key: value})))
        rc, err = run(["optimize", "--resume", str(folder), "--no-progress"])
        assert rc == 2 and "inputs.json" in err, err


def test_resume_refuses_a_damaged_checkpoint(prepared_run, tmp_path):
    """A checkpoint with one flipped bit stops the resumed run with one line naming it; nothing is fitted."""
    folder = tmp_path / "copy"
    shutil.copytree(prepared_run, folder)
    from warpgait.runfolder import atomic_write_sealed

    ck = folder / "checkpoints"
    ck.mkdir(exist_ok=True)
    path = atomic_write_sealed(ck / "healthy-initial-state.ckpt", b'{"kind": "minimize"}', b"warpgait-checkpoint 1")
    damage(path, "flip")
    rc, err = run(["optimize", "--resume", str(folder), "--no-progress"])
    assert rc == 2 and "healthy-initial-state.ckpt" in err and len(err.splitlines()) == 1, err
    assert not (folder / "summary.json").exists()


def test_resume_says_which_options_it_ignores(prepared_run, tmp_path, capsys):
    folder = tmp_path / "copy"
    shutil.copytree(prepared_run, folder)
    (folder / "inputs.json").write_text("{")  # stop right after the notice
    rc = main(["optimize", "--resume", str(folder), "--generations", "3", "--popsize", "8", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "ignoring --popsize, --generations" in err


# ---- run folders ---------------------------------------------------------------------------------------------------

def test_a_finished_run_is_marked_done_and_cannot_be_overwritten(tmp_path):
    out = tmp_path / "m"
    assert main(["export-model", "--out", str(out)]) == 0
    assert json.loads((out / ".warpgait-run.json").read_text())["state"] == "done"
    rc, err = run(["export-model", "--out", str(out)])
    assert rc == 2 and "earlier warpgait run" in err


def test_a_failed_run_folder_is_marked_failed(tmp_path):
    out = tmp_path / "sim"
    rc, err = run(["simulate", "--seconds", "0.05", "--model", str(tmp_path / "missing.json"), "--out", str(out)])
    assert rc == 2
    assert not out.exists()  # refused before a folder was made
    # a capture whose conversion fails after the folder exists: the folder says failed, no summary.json
    short = tmp_path / "short.csv"
    lines = Path(SAMPLE_HEALTHY).read_text().splitlines()
    short.write_text("\n".join(lines[:3 + 14]) + "\n")  # 0.6 s: no step (one foot's contact to the other's)
    out2 = tmp_path / "cap"
    rc, err = run(["capture", str(short), "--height", "1.75", "--mass", "70", "--iterations", "0",
                   "--extra-seconds", "0", "--out", str(out2)])
    assert rc == 2 and str(short) in err and len(err.splitlines()) == 1, err
    assert not (out2 / "summary.json").exists()
    if out2.exists():
        assert json.loads((out2 / ".warpgait-run.json").read_text())["state"] == "failed"


# ---- the API's refusals ----------------------------------------------------------------------------------------------

def test_engine_refuses_what_makes_no_sense():
    from warpgait import Engine, SimOptions, standard_human

    m = standard_human()
    for worlds in (0, -1, 2.5):
        with pytest.raises(OptionError, match="worlds"):
            Engine(m, SimOptions(), worlds=worlds, device="cpu")
    with pytest.raises(OptionError, match="no models"):
        Engine([], SimOptions(), device="cpu")
    e = Engine(m, SimOptions(), worlds=2, device="cpu")
    with pytest.raises(OptionError, match="kp"):
        e.set_pd(-1.0, 10.0)
    with pytest.raises(OptionError, match="kd"):
        e.set_pd(100.0, -10.0)
    with pytest.raises(OptionError, match="finite"):
        e.set_body_wrench(np.full((2, len(m.bodies), 3), np.nan))
    with pytest.raises(OptionError, match="finite"):
        e.set_body_wrench(0.0, torque=np.inf)
    with pytest.raises(OptionError, match="GiB"):
        e.simulate(1e9, record_dt=1 / 24)  # ~10⁹ frames: the recording cannot fit; says how much it needs
    assert e.record_bytes(10) > 0


# ---- a world that flies away --------------------------------------------------------------------------------------------

def test_a_world_thrown_off_the_ground_is_terminated_and_costs_the_fall_loss():
    """One of two walking worlds starts with a 6 m/s upward root velocity: the controller terminates it
    ('flight': the COM rises above 1.5× its start) and the loss gives it the fall loss, while its neighbour walks
    on with a loss far below that."""
    from warpgait import Engine, SimOptions, standard_human
    from warpgait.loss import DeviceLoss, LossConfig, Target
    from warpgait.walks import canonical_walk, walk_initial_state

    m = standard_human()
    c = canonical_walk()
    opts = SimOptions(dt=1 / 1200)
    q0, v0 = walk_initial_state(m, c, options=opts)
    e = Engine(m, opts, worlds=2, controller=c, device="cpu")
    qvel = np.stack([v0, v0])
    qvel[0, 1] += 6.0  # the free root joint's world-frame linear velocity, y up
    e.reset(q0, qvel)
    d = e.simulate_on_device(1.5, 1 / 24)
    status = e.controller_status()
    assert status["terminated"] == ["flight", None], status
    assert status["termination_time"][0] < 0.5
    target = Target.from_recording(e.to_recording(d, 1 / 24).world(1))
    cfg = LossConfig()
    total, _terms, fell = DeviceLoss(e, [target, target], cfg, 1 / 24)(d)
    assert fell.tolist() == [True, False]
    assert total[0] > 10 * total[1]


def test_flight_termination_settings_are_validated():
    from warpgait.controller import ControllerError
    from warpgait.walks import canonical_walk

    c = canonical_walk()
    c.termination.max_airborne = -1.0
    with pytest.raises(ControllerError, match="max_airborne"):
        c.validate()
    c.termination.max_airborne = None
    c.termination.rise_com_fraction = 0.9
    with pytest.raises(ControllerError, match="rise_com_fraction"):
        c.validate()


# ---- package boundaries ------------------------------------------------------------------------------------------------

#: what capture/ may import from warpgait: the Warp-free model layer it produces models in, and error/file helpers
CAPTURE_MAY_IMPORT = {"model", "kinematics", "standard", "anthropometry", "errors", "textfiles"}


def _relative_imports(path: Path) -> set:
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 2:  # from ..x import y
            out.add((node.module or "").split(".")[0])
        if isinstance(node, ast.Import) or (isinstance(node, ast.ImportFrom) and node.level == 0):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            out |= {"<" + n.split(".")[0] + ">" for n in names if n.split(".")[0] in ("warp", "warpgait")}
    return out


def test_capture_imports_only_the_model_layer():
    for path in sorted((ROOT / "capture").glob("*.py")):
        bad = _relative_imports(path) - CAPTURE_MAY_IMPORT
        assert not bad, f"{path.name} imports {bad} (capture/ may use only {sorted(CAPTURE_MAY_IMPORT)})"


def test_kernels_hold_warp_kernels_only():
    for path in sorted((ROOT / "kernels").glob("*.py")):
        imports = _relative_imports(path)
        assert not (imports - {"<warp>"}), f"{path.name} imports {imports}"


def test_no_import_cycle_between_cli_and_the_stages():
    """No module but warpgait.cli (the entry point) imports warpgait.cli."""
    for path in sorted((ROOT / "warpgait").rglob("*.py")):
        if path.name == "cli.py":
            continue
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                assert (node.module or "") not in ("cli", "warpgait.cli"), f"{path} imports the CLI"


def test_source_checkout_exposes_only_kernels_and_capture():
    import importlib

    import warpgait

    for name in ("warpgait.kernels", "warpgait.capture"):
        assert importlib.import_module(name).__file__.startswith(str(ROOT))
    for name in ("warpgait.warpgait", "warpgait.tests"):
        with pytest.raises(ImportError):
            importlib.import_module(name)
    assert warpgait.__path__ == [str(ROOT / "warpgait")] or len(warpgait.__path__) == 1


def test_capture_error_is_a_warpgait_error():
    from warpgait.capture.recording import CaptureError

    assert issubclass(CaptureError, WarpgaitError)
