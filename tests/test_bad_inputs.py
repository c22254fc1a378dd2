"""A corpus of bad inputs through every command: each gives one line on stderr that names the option, file, line or
field, exit code 2, no traceback, and nothing left that looks like a finished run.

The corpus is built from classes (an option and its bad values, a file option and its bad files, a config field
and its bad values, a damaged run folder, ...); ``test_corpus_is_large`` keeps it at ≥ 250 cases."""

from __future__ import annotations

import contextlib
import io
import json
import os
import stat

import numpy as np
import pytest

from warpgait.cli import main
from warpgait.pipeline import SAMPLE_HEALTHY, SAMPLE_PATHOLOGICAL

HEALTHY, PATHO = str(SAMPLE_HEALTHY), str(SAMPLE_PATHOLOGICAL)
OPT = ["optimize", HEALTHY, PATHO, "--height", "1.75", "--mass", "70"]
CAP = ["capture", HEALTHY, "--height", "1.75", "--mass", "70"]


# ---- the files the corpus hands to commands ----------------------------------------------------------------------

@pytest.fixture(scope="module")
def files(tmp_path_factory):
    from warpgait import standard_human

    d = tmp_path_factory.mktemp("bad")
    f = {}

    def put(name, data):
        p = d / name
        p.write_bytes(data if isinstance(data, bytes) else data.encode())
        f[name] = str(p)

    put("binary.json", bytes(range(256)) * 4)
    put("binary.toml", b"\xff\xfe\x00garbage\x80\x81")
    put("latin1.json", '{"name": "caf\xe9"}'.encode("latin-1"))
    put("empty.json", b"")
    put("list.json", "[1, 2, 3]")
    put("string.json", '"hello"')
    put("broken.json", '{"a": 1,\n "b": }')
    put("broken.toml", "a = 1\nb = [\n")
    put("deep.json", "[" * 100000 + "]" * 100000)
    put("null.json", "null")
    put("x.npy", b"")
    np.save(d / "arr.npy", np.zeros(3))
    f["arr.npy"] = str(d / "arr.npy")
    put("empty.npz", b"")
    put("garbage.npz", b"PK\x03\x04garbage")
    np.savez(d / "noqpos.npz", qvel=np.zeros(42))
    f["noqpos.npz"] = str(d / "noqpos.npz")
    np.savez(d / "shortq.npz", qpos=np.zeros(5))
    f["shortq.npz"] = str(d / "shortq.npz")
    m = standard_human()
    np.savez(d / "nanq.npz", qpos=np.full(m.nq, np.nan))
    f["nanq.npz"] = str(d / "nanq.npz")
    np.savez(d / "badqvel.npz", qpos=np.zeros(m.nq), qvel=np.zeros(3))
    f["badqvel.npz"] = str(d / "badqvel.npz")
    m.save_json(d / "model.json")
    f["model.json"] = str(d / "model.json")
    md = m.to_dict()
    two = dict(md, bodies=md["bodies"][:2])
    put("twobody.json", json.dumps(two))
    nocontact = json.loads(json.dumps(md))
    for b in nocontact["bodies"]:
        b["contact_points"] = []
    put("nocontact.json", json.dumps(nocontact))
    bad_mass = json.loads(json.dumps(md))
    bad_mass["bodies"][0]["mass"] = -1
    put("negmass.json", json.dumps(bad_mass))
    bad_inertia = json.loads(json.dumps(md))
    bad_inertia["bodies"][1]["inertia"] = [1.0, 0.01, 0.01]  # violates the triangle inequality
    put("triangle.json", json.dumps(bad_inertia))
    put("nobodies.json", json.dumps(dict(md, bodies=[])))
    put("stance_list.json", "[[0, 1]]")
    put("stance_missing.json", '{"left": [[0, 1]]}')
    put("stance_bad_span.json", '{"left": [[2, 1]], "right": []}')
    put("stance_nan.json", '{"left": [[0, NaN]], "right": []}')
    put("stance_outside.json", '{"left": [[1000, 1001]], "right": [[2000, 2001]]}')
    put("stance_clock.json", '{"left": [], "right": [], "clock": "wall"}')
    put("stance_extra.json", '{"left": [], "right": [], "lfet": []}')
    put("ctrl_bad.json", '{"name": "x", "states": 5}')
    put("capture_empty.csv", b"")
    put("capture_binary.csv", bytes(range(256)) * 8)
    lines = open(HEALTHY).read().splitlines()
    head, rows = lines[:3], lines[3:]

    def coords(row, fn):  # apply fn to each coordinate column (time, then x, y, z, state per joint)
        vals = row.split(",")
        return ",".join(fn(v) if i > 0 and (i - 1) % 4 != 3 else v for i, v in enumerate(vals))

    put("capture_header.csv", "\n".join(head) + "\n")
    put("capture_short.csv", "\n".join(head + rows[:10]) + "\n")
    put("capture_nan.csv", "\n".join(head + [coords(r, lambda v: "nan") for r in rows[:50]]) + "\n")
    put("capture_mm.csv", "\n".join(head + [coords(r, lambda v: str(float(v) * 1000)) for r in rows[:200]]) + "\n")
    (d / "a_file").write_text("x")
    f["a_file"] = str(d / "a_file")
    f["below_file"] = str(d / "a_file" / "run")
    ro = d / "readonly"
    ro.mkdir()
    ro.chmod(stat.S_IRUSR | stat.S_IXUSR)
    f["readonly"] = str(ro / "run")
    earlier = d / "earlier"
    earlier.mkdir()
    (earlier / "summary.json").write_text("{}")
    f["earlier"] = str(earlier)
    f["dir"] = str(d)
    for name, cfg in CONFIGS.items():
        put(f"cfg_{name}.toml", cfg)
    return f


#: bad configuration files (TOML) → the field the message must name
CONFIGS = {
    "cma_int": ("cma = 5\n", "cma"),
    "parameters_int": ("parameters = 5\n", "parameters"),
    "loss_int": ("loss = 5\n", "loss"),
    "calibrate_int": ("calibrate = 5\n", "calibrate"),
    "calibrate_unknown": ('calibrate = ["flap"]\n', "calibrate"),
    "calibrate_generations_str": ('calibrate_generations = "x"\n', "calibrate_generations"),
    "calibrate_generations_neg": ("calibrate_generations = -1\n", "calibrate_generations"),
    "bootstrap_neg": ("bootstrap = -3\n", "bootstrap"),
    "bootstrap_float": ("bootstrap = 2.5\n", "bootstrap"),
    "change_bad": ('change = "dense"\n', "change"),
    "change_top_zero": ("change_top = 0\n", "change_top"),
    "change_select_bad": ('change_select = "greedy"\n', "change_select"),
    "change_margin_neg": ("change_margin = -1\n", "change_margin"),
    "change_margin_nan": ("change_margin = nan\n", "change_margin"),
    "change_margin_spread_bad": ('change_margin_spread = "var"\n', "change_margin_spread"),
    "hypothesis_chaos_samples_zero": ("hypothesis_chaos_samples = 0\n", "hypothesis_chaos_samples"),
    "dt_zero": ("dt = 0\n", "dt"),
    "dt_str": ('dt = "fast"\n', "dt"),
    "record_dt_not_multiple": ("dt = 0.001\nrecord_dt = 0.0415\n", "record_dt"),
    "duration_neg": ("duration = -4\n", "duration"),
    "horizons_bad": ("horizons = [0]\n", "horizons"),
    "horizons_long": ("duration = 2\nhorizons = [3]\n", "horizons"),
    "unknown_key": ("durration = 4\n", "durration"),
    "staged_str": ('staged = "yes"\n', "staged"),
    "cma_popsize_zero": ("[cma]\npopsize = 0\n", "popsize"),
    "cma_popsize_str": ('[cma]\npopsize = "x"\n', "popsize"),
    "cma_generations_neg": ("[cma]\ngenerations = -1\n", "generations"),
    "cma_sigma0_zero": ("[cma]\nsigma0 = 0\n", "sigma0"),
    "cma_sigma0_huge": ("[cma]\nsigma0 = 50\n", "sigma0"),
    "cma_unknown": ("[cma]\npopsiz = 4\n", "popsiz"),
    "cma_restarts_neg": ("[cma]\nrestarts = -1\n", "restarts"),
    "parameters_bodies_empty": ("[parameters]\nbodies = []\n", "bodies"),
    "parameters_bodies_unknown": ('[parameters]\nbodies = ["wing"]\n', "wing"),
    "parameters_bodies_int": ("[parameters]\nbodies = 3\n", "bodies"),
    "parameters_mass_only_str": ('[parameters]\nmass_only = "no"\n', "mass_only"),
    "parameters_unknown": ("[parameters]\nmas_only = true\n", "mas_only"),
    "parameters_allowance_neg": ('[parameters]\nallowance = {trunk = -1}\n', "allowance"),
    "parameters_allowance_str": ('[parameters]\nallowance = "lots"\n', "allowance"),
    "loss_preset_bad": ('[loss]\npreset = "mine"\n', "preset"),
    "loss_unknown": ("[loss]\nweigths = 1\n", "weigths"),
    "loss_fall_bad": ('[loss]\nfall_loss = "never"\n', "fall_loss"),
    "sigma0_one_body": ('[cma]\nsigma0 = 50\n[parameters]\nbodies = ["trunk"]\n', "sigma0"),
    "sigma0_one_parameter": ('[cma]\nsigma0 = 0.4\n[parameters]\nbodies = ["trunk"]\nmass_only = true\n', "sigma0"),
    "broken": ("a = 1\nb = [\n", "invalid TOML"),
}
CONFIGS = {k: v[0] for k, v in CONFIGS.items()} | {"_needles": {k: v[1] for k, v in CONFIGS.items()}}
NEEDLES = CONFIGS.pop("_needles")


# ---- the corpus --------------------------------------------------------------------------------------------------

def numeric_cases():
    """(argv, needle): every numeric option with values it must refuse."""
    out = []
    bad_any = ["abc", "", "1,2"]
    options = {
        ("simulate",): {"--seconds": ["-1", "nan", "inf", "1e12"], "--dt": ["0", "-0.001", "nan", "1"],
                        "--record-dt": ["0", "-1", "nan", "0.00001", "10"], "--friction": ["-1", "nan"],
                        "--population": ["0", "-2", "1e9"], "--vary-mass": ["-0.1", "1", "nan"],
                        "--height": ["0", "nan", "9"], "--mass": ["0", "-70", "inf"], "--seed": ["x"]},
        ("export-model",): {"--height": ["0", "nan", "9", "-1.7"], "--mass": ["0", "nan", "1e6"]},
        tuple(CAP): {"--dt": ["0", "-1", "nan", "5"], "--cutoff": ["0", "-2", "nan", "100"],
                     "--iterations": ["-1", "1000"], "--extra-seconds": ["-1", "nan", "1e9"],
                     "--calibration-generations": ["-1", "1e9", "x"],
                     "--height": ["0", "nan", "3"], "--mass": ["0", "nan", "1000"]},
        tuple(OPT): {"--popsize": ["0", "-4", "1"], "--generations": ["-1"], "--seed": ["x"],
                     "--restarts": ["-1"], "--sigma0": ["0", "-0.1", "nan", "50"], "--duration": ["0", "-1", "nan"],
                     "--dt": ["0", "-1", "nan"], "--cutoff": ["0", "-1", "nan"], "--bootstrap": ["-1"],
                     "--height": ["nan", "0"], "--mass": ["nan", "0"], "--weighed": ["x,y", "70", "70,5000", "-1,70"],
                     "--horizons": ["0", "x", "-1"], "--grf": ["no_such_file.mot,", "a.mot,b.mot,c.mot"],
                     "--shards": ["0", "-1"], "--address": ["auto"]},
        ("bench", "engine"): {"--worlds": ["0", "abc", "-1", "1,,2"], "--repeat": ["0", "x"], "--seconds": ["0", "x"]},
        ("bench", "walk"): {"--worlds": ["0", "abc"], "--seconds": ["-1"]},
        ("bench", "generation"): {"--worlds": ["0", "abc", "1"]},
        ("bench", "identify", "--add-mass", "shank_r=2.3"): {"--noise": ["-1", "nan", "100"], "--seeds": ["0", "-1"],
                                                              "--popsize": ["1"], "--sigma0": ["0", "9"],
                                                              "--bootstrap": ["-1"], "--top": ["0"]},
    }
    for prefix, opts in options.items():
        for opt, values in opts.items():
            extra = [] if opt in ("--weighed", "--horizons", "--grf") else [v for v in bad_any if not (opt == "--worlds" and v == "1,2")]
            for v in values + extra:
                out.append(([*prefix, opt, v], opt))
    return out


def file_cases(f):
    """(argv, needle) for every file option with each bad file."""
    out = []
    bad_structured = ["binary.json", "binary.toml", "latin1.json", "empty.json", "list.json", "string.json",
                      "broken.json", "broken.toml", "deep.json", "null.json", "a_file", "dir"]
    for name in bad_structured:
        out.append((["export-model", "--model", f[name]], f[name]))
        out.append((["simulate", "--model", f[name], "--seconds", "0.1"], f[name]))
        out.append((["simulate", "--controller", f[name], "--seconds", "0.1"], f[name]))
        out.append(([*OPT, "--config", f[name]], f[name]))
        out.append(([*OPT, "--controller", f[name]], f[name]))
        out.append(([*CAP, "--stance", f[name]], f[name]))
    for name in ("negmass.json", "triangle.json", "nobodies.json"):
        out.append((["export-model", "--model", f[name]], f[name]))
        out.append((["simulate", "--model", f[name], "--seconds", "0.1"], f[name]))
    out.append((["simulate", "--model", f["nocontact.json"], "--controller", "walk", "--seconds", "0.1"],
                "contact"))
    out.append((["simulate", "--controller", f["ctrl_bad.json"], "--seconds", "0.1"], f["ctrl_bad.json"]))
    for name in ("x.npy", "arr.npy", "empty.npz", "garbage.npz", "noqpos.npz", "shortq.npz", "nanq.npz",
                 "badqvel.npz", "binary.json", "dir"):
        out.append((["simulate", "--init", f[name], "--seconds", "0.1"], "--init"))
    for name in ("stance_list.json", "stance_missing.json", "stance_bad_span.json", "stance_nan.json",
                 "stance_outside.json", "stance_clock.json", "stance_extra.json"):
        out.append(([*CAP, "--stance", f[name]], f[name]))
    for name in ("capture_empty.csv", "capture_binary.csv", "capture_header.csv", "capture_short.csv",
                 "capture_nan.csv", "capture_mm.csv", "dir", "model.json"):
        out.append((["capture", f[name], "--height", "1.75", "--mass", "70", "--iterations", "0",
                     "--extra-seconds", "0"], f[name]))
        out.append((["optimize", f[name], PATHO, "--height", "1.75", "--mass", "70", "--controller", "walk",
                     "--generations", "1"], f[name]))
    for name, needle in NEEDLES.items():
        out.append(([*OPT, "--config", f[f"cfg_{name}.toml"]], needle))
    return out


def out_cases(f):
    """(argv, needle): --out that cannot become a fresh run folder, in every command that writes one."""
    out = []
    commands = [["export-model"], ["simulate", "--seconds", "0.1"],
                [*CAP, "--iterations", "0", "--extra-seconds", "0"], [*OPT, "--controller", "walk"]]
    for cmd in commands:
        for key in ("a_file", "below_file", "earlier") + (("readonly",) if os.geteuid() != 0 else ()):
            out.append(([*cmd, "--out", f[key]], "--out"))
    return out


def misc_cases(f):
    return [
        (["simulate", "--record-dt", "0.5", "--seconds", "0.2"], "--record-dt"),
        (["simulate", "--add-mass", "trunk=nan"], "--add-mass"),
        (["simulate", "--add-mass", "trunk"], "--add-mass"),
        (["simulate", "--add-mass", "trunk=1@1,2"], "--add-mass"),
        (["simulate", "--push", "x"], "--push"),
        (["simulate", "--push", "0,trunk,1,2,3,-1"], "--push"),
        (["simulate", "--push", "0,wing,1,2,3,1"], "--push"),
        (["simulate", "--pd-hold", "-1,10"], "--pd-hold"),
        (["simulate", "--pd-hold", "nan,10"], "--pd-hold"),
        (["simulate", "--gravity", "0,nan,0"], "--gravity"),
        (["simulate", "--controller", "nosuch"], "--controller"),
        (["simulate", "--device", "tpu:7", "--seconds", "0.1"], "--device"),
        (["optimize", HEALTHY], "PATHOLOGICAL"),
        (["optimize", HEALTHY, "/nonexistent.csv", "--height", "1.75", "--mass", "70"], "/nonexistent.csv"),
        (["optimize", HEALTHY, PATHO], "--height"),
        ([*OPT, "--controller", "nosuch"], "--controller"),
        ([*OPT, "--bodies", "wing"], "wing"),
        ([*OPT, "--bodies", ","], "--bodies"),
        ([*OPT, "--calibrate", "flap"], "calibrate"),
        ([*OPT, "--device", "tpu:7"], "device"),
        ([*OPT, "--duration", "1000", "--controller", "walk"], "duration"),
        (["optimize", "--resume", f["dir"]], "--resume"),
        (["optimize", "--resume", "/nonexistent"], "--resume"),
        (["capture", "/nonexistent.csv", "--height", "1.75", "--mass", "70"], "/nonexistent.csv"),
        (["bench", "identify", "--add-mass", "wing=1"], "wing"),
        (["bench", "nosuch"], "nosuch"),
    ]


def corpus(f):
    return numeric_cases() + file_cases(f) + out_cases(f) + misc_cases(f)


def run(argv):
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = main(argv)
        except SystemExit as e:  # argparse
            rc = e.code
    return rc, err.getvalue()


def test_corpus_is_large(files):
    assert len(corpus(files)) >= 250


class _Names(dict):
    """File names standing in for the fixture's paths, to count the corpus at collection time."""

    def __missing__(self, key):
        return key


CORPUS_SIZE = len(corpus(_Names()))


@pytest.mark.parametrize("index", range(CORPUS_SIZE))
def test_bad_input(files, index, tmp_path, monkeypatch):
    cases = corpus(files)
    assert len(cases) == CORPUS_SIZE
    argv, needle = cases[index]
    monkeypatch.chdir(tmp_path)  # default run folders land here (usd_out/)
    argv = list(argv)
    if "--out" not in argv and argv[0] in ("export-model", "simulate", "capture", "optimize") and "--resume" not in argv:
        argv += ["--out", str(tmp_path / "run")]
    rc, err = run(argv)
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert rc == 2, f"{argv}: exit {rc}, stderr {err!r}"
    assert "Traceback" not in err, err
    assert len(lines) == 1, f"{argv}: expected one line, got {lines}"
    assert needle in lines[0], f"{argv}: {needle!r} not in {lines[0]!r}"
    run_dir = tmp_path / "run"
    if run_dir.exists():  # nothing a failed run wrote may look finished
        assert not (run_dir / "summary.json").exists()
        marker = run_dir / ".warpgait-run.json"
        if marker.exists():
            assert json.loads(marker.read_text())["state"] == "failed"


def test_readonly_fixture_is_readonly(files):
    if os.geteuid() == 0:
        pytest.skip("root writes everywhere")
    assert not os.access(os.path.dirname(files["readonly"]), os.W_OK)


def test_readme_states_the_corpus_size():
    """The README's count of bad inputs is this corpus's."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    m = re.search(r"(\d+) cases in `tests/test_bad_inputs.py`", text)
    assert m and int(m.group(1)) == CORPUS_SIZE, (m and m.group(1), CORPUS_SIZE)
