"""The command line: outputs, summary.json, and one-line errors with a non-zero exit code."""

import json
import subprocess
import sys

import numpy as np
import pytest

from warpgait.cli import main, parse_add_mass


def run_cli(*args):
    p = subprocess.run([sys.executable, "-m", "warpgait.cli", *args], capture_output=True, text=True, timeout=600)
    return p.returncode, p.stdout, p.stderr


def test_export_model_writes_everything(tmp_path):
    assert main(["export-model", "--height", "1.62", "--mass", "58", "--sex", "female", "--out", str(tmp_path)]) == 0
    for f in ("model.json", "model.xml", "model.usda", "summary.json"):
        assert (tmp_path / f).stat().st_size > 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["total_mass_kg"] == pytest.approx(58.0)


def test_simulate_pd_hold_with_added_mass_and_init(tmp_path):
    out = tmp_path / "run"
    assert main(["simulate", "--seconds", "0.5", "--pd-hold", "1000,100", "--add-mass", "trunk=9.5",
                 "--add-mass", "shank_r=2.3@0,-0.3,0", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["total_mass_kg"] == pytest.approx(70 + 9.5 + 2.3)
    assert s["finite"] and abs(s["pelvis_height_m"]["end"] - s["pelvis_height_m"]["start"]) < 0.01
    rec = np.load(out / "recording.npz")
    assert rec["qpos"].shape == (1, 13, 43)
    # continue from the recording's last frame
    out2 = tmp_path / "run2"
    assert main(["simulate", "--seconds", "0.25", "--init", str(out / "recording.npz"), "--model",
                 str(out / "model.json"), "--pd-hold", "1000,100", "--out", str(out2)]) == 0
    rec2 = np.load(out2 / "recording.npz")
    np.testing.assert_allclose(rec2["qpos"][0, 0], rec["qpos"][0, -1])


def test_parse_add_mass():
    assert parse_add_mass("trunk=9.5")[:2] == ("trunk", 9.5)
    b, kg, pos = parse_add_mass("foot_r=2.3@0,0.05,0")
    assert (b, kg) == ("foot_r", 2.3) and pos.tolist() == [0, 0.05, 0]


@pytest.mark.parametrize("args,needle", [
    (["simulate", "--seconds", "abc"], "--seconds"),
    (["simulate", "--pd-hold", "1000"], "--pd-hold"),
    (["simulate", "--add-mass", "nobody=3"], "unknown body 'nobody'"),
    (["simulate", "--add-mass", "trunk=-3"], "--add-mass"),
    (["simulate", "--record-dt", "0.001", "--seconds", "0.1"], "--record-dt"),
    (["simulate", "--gravity", "0,-9.81"], "--gravity"),
    (["simulate", "--init", "/nonexistent.npz"], "--init"),
    (["export-model", "--height", "7"], "--height"),
    (["export-model", "--model", "/nonexistent.json"], "/nonexistent.json"),
    (["simulate", "--sex", "other"], "--sex"),
])
def test_bad_arguments_give_one_line(args, needle):
    code, out, err = run_cli(*args)
    assert code != 0
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert needle in lines[0] and "Traceback" not in err


def test_bad_model_json_gives_one_line(tmp_path):
    p = tmp_path / "bad.json"
    main(["export-model", "--out", str(tmp_path / "m")])
    d = json.loads((tmp_path / "m" / "model.json").read_text())
    d["bodies"][2]["mass"] = -4
    p.write_text(json.dumps(d))
    code, out, err = run_cli("simulate", "--model", str(p), "--seconds", "0.1")
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "bodies[2] (head).mass" in err


def test_help_explains_every_option():
    code, out, err = run_cli("simulate", "--help")
    assert code == 0
    for opt in ("--model", "--seconds", "--dt", "--record-dt", "--init", "--gravity", "--no-ground", "--add-mass",
                "--pd-hold", "--out"):
        assert opt in out


def test_devices_lists_kinects_and_explains_missing_libusb(monkeypatch, capsys):
    import types

    import usb.core

    class Dev:
        def __init__(self, vid, pid):
            self.idVendor, self.idProduct, self.bus, self.address = vid, pid, 1, 7

    monkeypatch.setattr(usb.core, "find", lambda find_all=True: [Dev(0x045E, 0x02C4), Dev(0x1234, 0x0001)])
    assert main(["devices"]) == 0
    out = capsys.readouterr().out
    assert "045e:02c4" in out and "1234" not in out
    monkeypatch.setattr(usb.core, "find", lambda find_all=True: [])
    assert main(["devices"]) == 0
    assert "no Kinect v2 connected" in capsys.readouterr().out

    def no_backend(find_all=True):
        raise usb.core.NoBackendError("No backend available")

    monkeypatch.setattr(usb.core, "find", no_backend)
    assert main(["devices"]) == 2
    assert "libusb" in capsys.readouterr().err
    del types
