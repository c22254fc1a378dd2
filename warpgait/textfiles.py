"""Reading the structured text files users hand to warpgait (models, controllers, configurations, stance
overrides): JSON, or TOML by extension. Every failure is one error naming the file (and line where the parser
knows it). Warp-free and capture-agnostic, so every stage may use it."""

from __future__ import annotations

import json
from pathlib import Path


def read_structured(path, error_cls, what: str, expect: type | None = dict):
    """Parse the JSON (``.toml``: TOML) file ``path`` into Python values.

    ``error_cls``: the exception raised, with a message naming ``path`` and ``what`` the file should hold;
    ``expect``: the type the top-level value must have (default: a table/object; None accepts any)."""
    import tomllib

    path = Path(path)
    try:
        data = path.read_bytes()
    except IsADirectoryError:
        raise error_cls(f"{path}: cannot read {what} (it is a directory)") from None
    except OSError as e:
        raise error_cls(f"{path}: cannot read {what} ({e.strerror or e})") from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = data[:e.start].count(b"\n") + 1
        raise error_cls(f"{path}: line {line}: not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start}); "
                        f"expected a {what} in JSON or TOML") from None
    try:
        value = tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    except json.JSONDecodeError as e:
        raise error_cls(f"{path}: line {e.lineno}: invalid JSON ({e.msg})") from None
    except tomllib.TOMLDecodeError as e:
        raise error_cls(f"{path}: invalid TOML ({e})") from None
    except RecursionError:
        raise error_cls(f"{path}: {what} nested too deeply") from None
    if expect is not None and not isinstance(value, expect):
        raise error_cls(f"{path}: expected a {what} as a JSON object / TOML table at the top level, got "
                        f"{type(value).__name__}")
    return value
