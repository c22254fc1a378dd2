"""Run folders and atomic file writes: nothing already written is lost if a run is interrupted.

Sealed files (:func:`atomic_write_sealed` / :func:`read_sealed`, used for the CMA-ES checkpoints): a first line
``<tag> sha256:<64 lowercase hex digits>`` and then the payload whose SHA-256 that is. The digest lives inside the
file rather than in a second one beside it, so that the one ``os.replace`` of an atomic write replaces payload and
digest together: a kill between writing two files could leave a good checkpoint with a stale digest, refused on
resume. Reading checks the header byte for byte (its digits are compared as written, so a flipped case bit in a
hex digit is caught too) and the digest before the payload is handed to any parser.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import io
import json
import os
import tempfile
from pathlib import Path

import numpy as np

DEFAULT_ROOT = Path("usd_out")


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` via a temporary file in the same folder and ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # as open() would create it (mkstemp makes it 0600)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path


def atomic_write_text(path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path, obj) -> Path:
    return atomic_write_text(path, json.dumps(obj, indent=2, default=_json_default) + "\n")


def atomic_save_npz(path, **arrays) -> Path:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return atomic_write_bytes(path, buf.getvalue())


def seal(data: bytes, tag: bytes) -> bytes:
    """``data`` behind a header line holding ``tag`` and its SHA-256 (see the module docstring)."""
    return tag + b" sha256:" + hashlib.sha256(data).hexdigest().encode("ascii") + b"\n" + data


def atomic_write_sealed(path, data: bytes, tag: bytes) -> Path:
    """Write :func:`seal` ``(data, tag)`` atomically."""
    return atomic_write_bytes(path, seal(data, tag))


def read_sealed(path, tag: bytes, error_cls, what: str, hint: str = "delete it to start afresh") -> bytes:
    """The payload of a sealed file, verified against its SHA-256 before anything parses it. An unreadable,
    truncated, unsealed or damaged file raises ``error_cls`` with one line naming the file."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise error_cls(f"{path}: cannot read the {what} ({e.strerror or e}); {hint}") from None
    head, nl, data = raw.partition(b"\n")
    prefix = tag + b" sha256:"
    digest = head[len(prefix):]
    if not nl or not head.startswith(prefix) or len(digest) != 64 or not all(c in b"0123456789abcdef" for c in digest):
        raise error_cls(f"{path}: not a {what} (no '{tag.decode()} sha256:…' first line: truncated, damaged, or "
                        f"written by an older version); {hint}")
    if hashlib.sha256(data).hexdigest().encode("ascii") != digest:
        raise error_cls(f"{path}: the {what} is damaged (its SHA-256 does not match its contents); {hint}")
    return data


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


#: the file that marks a folder as a warpgait run folder: JSON {"command", "state": running|failed|done, ...}
RUN_MARKER = ".warpgait-run.json"
#: run folders this process created, marked failed by :func:`mark_failed` when a command stops on an error
_OPEN_RUNS: list = []


def check_out_folder(out, option: str = "--out") -> None:
    """Refuse an ``--out`` that cannot become a fresh run folder, before any work: an existing file, a path below
    a file, a folder that cannot be written, or a folder holding an earlier warpgait run (whose files a new run
    would mix with its own). Raises :class:`~warpgait.errors.OptionError` naming ``option``."""
    from .errors import OptionError

    if out is None:
        return
    p = Path(out)
    if p.exists() and not p.is_dir():
        raise OptionError(f"{option} {p}: exists and is not a folder")
    for parent in [p, *p.parents]:
        if parent.exists():
            if not parent.is_dir():
                raise OptionError(f"{option} {p}: {parent} is a file, not a folder")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise OptionError(f"{option} {p}: {parent} is not writable")
            break
    if p.is_dir():
        earlier = [n for n in (RUN_MARKER, "summary.json", "inputs.json") if (p / n).exists()]
        if earlier:
            raise OptionError(f"{option} {p}: holds an earlier warpgait run ({', '.join(earlier)}); give a new "
                              "folder (or --resume it, for optimize)")


def new_run_folder(command: str, out: str | os.PathLike | None = None, root: Path = DEFAULT_ROOT) -> Path:
    """``out`` if given (checked by :func:`check_out_folder`, created), else a new
    ``usd_out/<command>-YYYYmmdd-HHMMSS[-k]`` folder; marked as a running ``command`` (:data:`RUN_MARKER`) until
    :func:`mark_done` or :func:`mark_failed`. ``summary.json``, written last, is what makes a run complete."""
    from .errors import OptionError

    if out is not None:
        check_out_folder(out)
        p = Path(out)
        try:
            p.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise OptionError(f"--out {p}: cannot create the folder ({e.strerror or e})") from None
        return _mark(p, command, "running")
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OptionError(f"cannot create the run folder root {root} ({e.strerror or e}); give --out") from None
    for k in range(1000):
        p = root / (f"{command}-{stamp}" + (f"-{k}" if k else ""))
        try:
            p.mkdir()
            return _mark(p, command, "running")
        except FileExistsError:
            continue
    raise OptionError(f"could not create a new run folder under {root}; give --out")


def _mark(folder: Path, command: str, state: str, **extra) -> Path:
    atomic_write_json(folder / RUN_MARKER, {"command": command, "state": state,
                                            "time": _dt.datetime.now().isoformat(timespec="seconds"), **extra})
    if state == "running" and folder not in _OPEN_RUNS:
        _OPEN_RUNS.append(folder)
    elif state != "running" and folder in _OPEN_RUNS:
        _OPEN_RUNS.remove(folder)
    return folder


def mark_running(folder: Path, command: str) -> None:
    """Mark an existing run folder (a resumed run) as running ``command`` again."""
    _mark(Path(folder), command, "running")


def mark_done(folder: Path, command: str) -> None:
    """Mark ``folder`` a finished ``command`` run (after its summary.json)."""
    _mark(Path(folder), command, "done")


def mark_failed(command: str, error: str) -> list:
    """Mark every run folder this process opened and did not finish as failed (with ``error``), so that what a
    failed run wrote never looks like a finished run; returns those folders."""
    failed = list(_OPEN_RUNS)
    for folder in failed:
        try:
            _mark(folder, command, "failed", error=error)
        except OSError:
            _OPEN_RUNS.remove(folder)
    return failed
