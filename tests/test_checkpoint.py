"""CMA-ES checkpoints (issue 12): sealed with a SHA-256, pickle-free, replayed on resume. Any flipped bit or truncation
is refused with one line; a file crafted to execute code on loading is refused without running it; an honest
checkpoint — after Ctrl-C, kill -9 in an evaluation or kill -9 in the middle of writing it — resumes to exactly the
uninterrupted result. Toy losses only, no simulation."""

import hashlib
import json
import os
import pickle
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from warpgait.errors import WarpgaitError
from warpgait.optimize import CheckpointError, CMAConfig, minimize, minimize_replicas
from warpgait.runfolder import seal

TARGET = np.array([0.2, 0.7, 0.4])
TAG = b"warpgait-checkpoint 1"


def loss(X):
    X = np.atleast_2d(X)
    return np.sum((X - TARGET[: X.shape[1]]) ** 2, axis=1) + 0.01 * np.sin(20 * X).sum(1)


def never(X):
    raise AssertionError("a refused checkpoint must not reach an evaluation")


def same(a, b):
    np.testing.assert_array_equal(a.x_best, b.x_best)
    assert a.f_best == b.f_best and a.evaluations == b.evaluations and a.runs == b.runs and a.stop == b.stop
    assert [h["best"] for h in a.history] == [h["best"] for h in b.history]
    assert [h["sigma"] for h in a.history] == [h["sigma"] for h in b.history]
    np.testing.assert_array_equal(a.covariance_sd, b.covariance_sd)


def refused(fn, path, *args, match=None):
    try:
        fn(never, *args, checkpoint=path, progress=False)
    except CheckpointError as e:
        msg = str(e)
    else:
        raise AssertionError(f"{path}: not refused")
    assert "\n" not in msg and msg.startswith(str(path)), msg
    assert match is None or re.search(match, msg), msg
    return msg


SMALL = CMAConfig(generations=2, popsize=4, seed=3)


def test_every_flipped_bit_and_every_truncation_is_refused(tmp_path):
    """Each of the 8 bits of every byte of a small checkpoint — header (tag, the SHA-256's hex digits, the line
    break) and JSON body alike — flipped one at a time: refused each time, before any evaluation. So is every
    truncation, an empty file, and a folder where the file should be."""
    ck = tmp_path / "ck.ckpt"
    res = minimize(loss, np.full(2, 0.5), SMALL, checkpoint=ck, progress=False)
    good = ck.read_bytes()
    assert good.startswith(TAG + b" sha256:") and len(good) < 1200
    assert minimize(never, np.full(2, 0.5), SMALL, checkpoint=ck, progress=False).f_best == res.f_best
    head = good.index(b"\n") + 1
    messages = set()
    for i in range(len(good)):
        for bit in range(8):
            bad = bytearray(good)
            bad[i] ^= 1 << bit
            ck.write_bytes(bytes(bad))
            msg = refused(minimize, ck, np.full(2, 0.5), SMALL)
            messages.add("damaged" if i >= head else "header")
            assert ("SHA-256 does not match" in msg) if i >= head else ("not a checkpoint" in msg
                                                                        or "does not match" in msg), (i, bit, msg)
    assert messages == {"damaged", "header"}
    for n in range(len(good)):
        ck.write_bytes(good[:n])
        refused(minimize, ck, np.full(2, 0.5), SMALL)
    ck.unlink()
    ck.mkdir()
    refused(minimize, ck, np.full(2, 0.5), SMALL, match="cannot read the checkpoint")


def test_flipped_bits_in_a_replicas_checkpoint_are_refused(tmp_path):
    ck = tmp_path / "rep.ckpt"
    minimize_replicas(loss, np.full(2, 0.5), 3, SMALL, checkpoint=ck, progress=False)
    good = ck.read_bytes()
    for i in range(0, len(good), 3):
        bad = bytearray(good)
        bad[i] ^= 1 << (i % 8)
        ck.write_bytes(bytes(bad))
        refused(minimize_replicas, ck, np.full(2, 0.5), 3, SMALL)


class _Boom:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_a_checkpoint_that_would_execute_code_is_refused(tmp_path):
    """A pickle whose loading runs ``touch MARKER`` (the old format would have run it): refused, marker absent —
    as a bare file, and sealed with a correct SHA-256 as someone tampering with a run folder would. Hostile text
    in the settings of a sealed JSON checkpoint is compared, never evaluated."""
    marker = tmp_path / "pwned"
    evil = pickle.dumps(_Boom(marker))
    ck = tmp_path / "ck.ckpt"
    for data in (evil, seal(evil, TAG)):
        ck.write_bytes(data)
        refused(minimize, ck, np.full(2, 0.5), SMALL)
        refused(minimize_replicas, ck, np.full(2, 0.5), 2, SMALL)
        assert not marker.exists()
    ck.unlink()
    minimize(loss, np.full(2, 0.5), SMALL, checkpoint=ck, progress=False)
    p = json.loads(ck.read_bytes().split(b"\n", 1)[1])
    p["config"]["popsize"] = f"__import__('os').system('touch {marker}')"
    p["versions"] = {"cma": f"__import__('os').system('touch {marker}')"}
    ck.write_bytes(seal(json.dumps(p).encode(), TAG))
    refused(minimize, ck, np.full(2, 0.5), SMALL, match="other settings")
    assert not marker.exists()


def test_older_pickle_checkpoints_and_bad_journals_are_refused(tmp_path):
    ck = tmp_path / "ck.ckpt"
    ck.write_bytes(pickle.dumps({"x": np.zeros(3)}))
    msg = refused(minimize, ck, np.full(2, 0.5), SMALL, match="not a checkpoint")
    assert "delete it" in msg
    ck.unlink()
    minimize(loss, np.full(2, 0.5), SMALL, checkpoint=ck, progress=False)
    p = json.loads(ck.read_bytes().split(b"\n", 1)[1])
    assert issubclass(CheckpointError, WarpgaitError)  # the CLI reports it as one line, exit code 2

    def variant(**change):
        q = json.loads(json.dumps(p))
        for k, v in change.items():
            q[k] = v
        ck.write_bytes(seal(json.dumps(q).encode(), TAG))

    variant(generations=[{**p["generations"][0], "x": "0" * 16}])
    refused(minimize, ck, np.full(2, 0.5), SMALL, match="replays to other candidates")
    variant(generations=[{**p["generations"][0], "f": p["generations"][0]["f"][:3]}])
    refused(minimize, ck, np.full(2, 0.5), SMALL, match="3 losses for 4 candidates")
    variant(generations=p["generations"] * 2)
    refused(minimize, ck, np.full(2, 0.5), SMALL, match="more generations")
    variant(generations=[{**p["generations"][0], "f": ["1.0"] * 4}])
    refused(minimize, ck, np.full(2, 0.5), SMALL, match="malformed")
    variant(f0=[10 ** 400])
    refused(minimize, ck, np.full(2, 0.5), SMALL, match="malformed")
    variant()
    refused(minimize, ck, np.full(2, 0.6), SMALL, match="other settings")
    refused(minimize, ck, np.full(2, 0.5), CMAConfig(generations=2, popsize=4, seed=4), match="other settings")
    refused(minimize_replicas, ck, np.full(2, 0.5), 1, SMALL, match="other settings")
    ck.write_bytes(seal(b"[1, 2", TAG))
    refused(minimize, ck, np.full(2, 0.5), SMALL, match="malformed")


def test_resume_from_every_generation_equals_the_uninterrupted_run(tmp_path):
    """The checkpoint as it stood after each generation (BIPOP restarts included) resumes to the uninterrupted
    result; so does a Ctrl-C inside an evaluation; a finished checkpoint returns its result without evaluating."""
    cfg = CMAConfig(generations=6, popsize=4, seed=5, restarts=2)
    x0 = np.full(3, 0.5)
    full = minimize(loss, x0, cfg, progress=False)
    assert len({h["popsize"] for h in full.history}) > 1
    ck = tmp_path / "ck.ckpt"
    snapshots = []
    minimize(loss, x0, cfg, checkpoint=ck, progress=False, on_generation=lambda h: snapshots.append(ck.read_bytes()))
    assert len(snapshots) == len(full.history)
    for data in snapshots:
        ck.write_bytes(data)
        same(minimize(loss, x0, cfg, checkpoint=ck, progress=False), full)
    same(minimize(never, x0, cfg, checkpoint=ck, progress=False), full)
    calls = {"n": 0}

    def interrupted(X):
        calls["n"] += 1
        if calls["n"] == 9:
            raise KeyboardInterrupt
        return loss(X)

    ck2 = tmp_path / "ck2.ckpt"
    with pytest.raises(KeyboardInterrupt):
        minimize(interrupted, x0, cfg, checkpoint=ck2, progress=False)
    same(minimize(loss, x0, cfg, checkpoint=ck2, progress=False), full)


def test_replicas_resume_equals_the_uninterrupted_run(tmp_path):
    cfg = CMAConfig(generations=8, popsize=4, seed=2, tolfun=1e-3)
    x0 = np.full(2, 0.5)

    def block_loss(X):  # replica r scores against its own shifted target
        r = np.repeat(np.arange(3), len(X) // 3)
        return loss(X) + 0.05 * r * X[:, 0]

    full = minimize_replicas(block_loss, x0, 3, cfg, progress=False)
    for n in (1, 3, 6):
        def interrupted(X, calls={"n": 0}, n=n):  # noqa: B006 - a fresh counter per n
            calls["n"] += 1
            if calls["n"] == n:
                raise KeyboardInterrupt
            return block_loss(X)

        ck = tmp_path / f"ck{n}.ckpt"
        with pytest.raises(KeyboardInterrupt):
            minimize_replicas(interrupted, x0, 3, cfg, checkpoint=ck, progress=False)
        for a, b in zip(minimize_replicas(block_loss, x0, 3, cfg, checkpoint=ck, progress=False), full):
            same(a, b)


KILLED = textwrap.dedent("""
    import os, signal, sys
    import numpy as np
    from warpgait.optimize import CMAConfig, minimize
    sys.path.insert(0, {tests!r})
    from test_checkpoint import loss
    where, n = sys.argv[1], int(sys.argv[2])
    calls = {{"evaluate": 0, "fsync": 0}}
    def count(kind):
        calls[kind] += 1
        if kind == where and calls[kind] == n:
            os.kill(os.getpid(), signal.SIGKILL)
    real_fsync = os.fsync
    def fsync(fd):
        real_fsync(fd)  # the new checkpoint is complete in its temporary file, not yet renamed over the old one
        count("fsync")
    os.fsync = fsync
    def evaluate(X):
        count("evaluate")
        return loss(X)
    minimize(evaluate, np.full(3, 0.5), CMAConfig(generations=6, popsize=4, seed=5, restarts=2),
             checkpoint=sys.argv[3], progress=False)
""")


@pytest.mark.parametrize("where,n", [("evaluate", 7), ("fsync", 5)])
def test_kill_9_then_resume_equals_the_uninterrupted_run(tmp_path, where, n):
    """SIGKILL inside an evaluation, and inside a checkpoint write (after the temporary file is synced, before it
    replaces the old checkpoint): the next start resumes to the uninterrupted result."""
    cfg = CMAConfig(generations=6, popsize=4, seed=5, restarts=2)
    ck = tmp_path / "ck.ckpt"
    script = tmp_path / "killed.py"
    script.write_text(KILLED.format(tests=str(Path(__file__).parent)))
    r = subprocess.run([sys.executable, str(script), where, str(n), str(ck)], capture_output=True, text=True,
                       timeout=120, check=False)
    assert r.returncode == -9, r.stderr
    assert ck.read_bytes().startswith(TAG)
    if where == "fsync":
        assert list(tmp_path.glob(".ck.ckpt.*.tmp"))  # the interrupted write's leftover, never read
    full = minimize(loss, np.full(3, 0.5), cfg, progress=False)
    same(minimize(loss, np.full(3, 0.5), cfg, checkpoint=ck, progress=False), full)


def test_the_seal_is_the_sha256_of_the_body():
    body = b'{"a":1}'
    sealed = seal(body, TAG)
    assert sealed == TAG + b" sha256:" + hashlib.sha256(body).hexdigest().encode() + b"\n" + body
