"""Warp initialization for warpgait: quiet by default (set ``WARPGAIT_VERBOSE=1`` for Warp's banner).

``WARPGAIT_CUDA_OUTPUT=cubin`` (or ``ptx``) sets the form Warp compiles CUDA kernels to and looks for in its kernel
cache (``warp.config.cuda_output``; unset: Warp's own choice, which may be PTX that the driver JIT-compiles again
at each load). A cache of cubins filled on another machine (``bench/precompile_cuda.py``, found through
``WARP_CACHE_PATH``) is read only with ``cubin``.

On machines without an NVIDIA driver (CI, laptops) Warp's native layer prints a CUDA-driver warning to
stderr at init; that single expected line is dropped so command-line errors stay one line. Anything else
Warp prints at init is passed through.

:func:`launch` is ``wp.launch`` with each kernel's first launch on a device held under one process-wide lock:
Warp loads a kernel's module at its first launch, and two threads whose first launches of one module overlap crash
Warp 1.20's CPU loader (SIGSEGV: two threads each settling a walk with ``walk_initial_state``, 4 runs of 4; the
fits of a :class:`~warpgait.lockstep.Lockstep` do that). Later launches take no lock.
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading

_EXPECTED = "Could not find or load the NVIDIA CUDA driver"
_done = False


def init_warp():
    """Initialize Warp once; returns the ``warp`` module."""
    global _done
    import warp as wp

    if _done:
        return wp
    verbose = bool(os.environ.get("WARPGAIT_VERBOSE"))
    output = os.environ.get("WARPGAIT_CUDA_OUTPUT", "").strip().lower()
    if output not in ("", "cubin", "ptx"):
        from .errors import OptionError

        raise OptionError(f"WARPGAIT_CUDA_OUTPUT (environment): expected cubin or ptx, got {output!r}")
    if output:
        wp.config.cuda_output = output
    if not verbose:
        wp.config.log_level = wp.LOG_WARNING
    if verbose:
        wp.init()
    else:
        sys.stderr.flush()
        saved = os.dup(2)
        with tempfile.TemporaryFile(mode="w+b") as tmp:
            os.dup2(tmp.fileno(), 2)
            try:
                wp.init()
            finally:
                os.dup2(saved, 2)
                os.close(saved)
            tmp.seek(0)
            text = tmp.read().decode("utf-8", "replace")
        kept = [line for line in text.splitlines() if line.strip() and _EXPECTED not in line]
        if kept:
            print("\n".join(kept), file=sys.stderr)
    _done = True
    return wp


def check_device_name(name, where: str = "--device"):
    """``name`` if it is a Warp device name (``cpu``, ``cuda``, ``cuda:N``) or None, else an
    :class:`~warpgait.errors.OptionError` naming ``where``. Whether that device exists is checked where Warp
    starts (:class:`~warpgait.engine.Engine`); this check needs no Warp, so a configuration fails before any work."""
    import re

    from .errors import OptionError

    if name is None:
        return None
    if not isinstance(name, str) or not re.fullmatch(r"cpu|cuda(:\d+)?", name.strip()):
        raise OptionError(f"{where}: expected cpu, cuda or cuda:N, got {name!r}")
    return name.strip()


def check_device_available(name, where: str = "--device"):
    """:func:`check_device_name`, then that Warp has that device (initializes Warp)."""
    from .errors import OptionError

    name = check_device_name(name, where)
    if name is None or name == "cpu":
        return name
    wp = init_warp()
    try:
        wp.get_device(name)
    except (ValueError, RuntimeError) as e:
        cuda = wp.get_cuda_device_count() if hasattr(wp, "get_cuda_device_count") else 0
        raise OptionError(f"{where}: {name} is not available ({cuda} CUDA device(s) found): {e}") from None
    return name


def kernel_build() -> dict:
    """How this process built its kernels: {"precision": float64 | float32, "fast_math": bool} (``kernels.types``;
    both set by the environment at import), for every bench row and fit summary."""
    from .kernels.types import FAST_MATH, PRECISION

    return {"precision": PRECISION, "fast_math": FAST_MATH}


_first_launch_lock = threading.Lock()
_launched: set = set()


def launch(kernel, *args, device=None, **kwargs):
    """``wp.launch(kernel, *args, device=device, **kwargs)``; the first launch of ``kernel`` on ``device`` in this
    process runs under a process-wide lock (see the module docstring), so that no two threads load one module at
    once."""
    import warp as wp

    key = (id(kernel), str(device))
    if key in _launched:
        return wp.launch(kernel, *args, device=device, **kwargs)
    with _first_launch_lock:
        out = wp.launch(kernel, *args, device=device, **kwargs)
        _launched.add(key)
    return out
