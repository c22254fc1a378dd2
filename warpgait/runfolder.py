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


def read_structured(path, error_cls, what: str):
    """Parse a JSON (or, by extension, TOML) file; errors name the file (and line) via ``error_cls``."""
    import tomllib

    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise error_cls(f"{path}: cannot read {what} ({e.strerror})") from None
    try:
        return tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    except json.JSONDecodeError as e:
        raise error_cls(f"{path}: line {e.lineno}: invalid JSON ({e.msg})") from None
    except tomllib.TOMLDecodeError as e:
        raise error_cls(f"{path}: invalid TOML ({e})") from None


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


def new_run_folder(command: str, out: str | os.PathLike | None = None, root: Path = DEFAULT_ROOT) -> Path:
    """``out`` if given (created), else a new ``usd_out/<command>-YYYYmmdd-HHMMSS[-k]`` folder."""
    if out is not None:
        p = Path(out)
        p.mkdir(parents=True, exist_ok=True)
        return p
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    root.mkdir(parents=True, exist_ok=True)
    for k in range(1000):
        p = root / (f"{command}-{stamp}" + (f"-{k}" if k else ""))
        try:
            p.mkdir()
            return p
        except FileExistsError:
            continue
    raise RuntimeError("could not create a run folder")
