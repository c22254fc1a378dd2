"""warpgait: physics-based gait characters from Kinect captures.

Public API (Warp-dependent parts load lazily, so ``import warpgait`` is fast and the model/capture side
works without initializing Warp):

* Model: :class:`Model`, :class:`Body`, :class:`Joint`, :class:`Shape`, :func:`standard_human`
* Simulation: :class:`Engine`, :class:`SimOptions`, :class:`Recording`
* Export: :func:`export_mjcf`, :func:`export_model_usd`, :func:`export_motion_usd`
"""

import importlib.abc as _abc
import importlib.util as _util
import os as _os
import sys as _sys


class _SourceCheckoutFinder(_abc.MetaPathFinder):
    """In a source checkout used without installation (``PYTHONPATH=repo``), resolve exactly ``warpgait.kernels``
    and ``warpgait.capture`` to the top-level ``kernels/`` and ``capture/`` folders, as pyproject.toml's
    package-dir mapping does for an installed copy. It sits last on ``sys.meta_path``, so an installation's own
    finders win, and it exposes nothing else of the checkout (no ``warpgait.warpgait``, ``warpgait.tests``)."""

    def __init__(self, root: str):
        self.root = root

    def find_spec(self, fullname, path=None, target=None):
        prefix, _, name = fullname.partition(".")
        if prefix != "warpgait" or name not in ("kernels", "capture"):
            return None
        init = _os.path.join(self.root, name, "__init__.py")
        if not _os.path.isfile(init):
            return None
        return _util.spec_from_file_location(fullname, init,
                                             submodule_search_locations=[_os.path.dirname(init)])


_root = _os.path.dirname(_os.path.dirname(_os.path.abspath(__file__)))
if not any(isinstance(f, _SourceCheckoutFinder) for f in _sys.meta_path):
    _sys.meta_path.append(_SourceCheckoutFinder(_root))

from .errors import ModelError, OptionError, WarpgaitError  # noqa: E402
from .model import Body, Joint, Model, Shape  # noqa: E402
from .standard import standard_human, standing_qpos  # noqa: E402

__version__ = "0.1.0"

_LAZY = {
    "Engine": ("warpgait.engine", "Engine"),
    "SimOptions": ("warpgait.engine", "SimOptions"),
    "Recording": ("warpgait.recording", "Recording"),
    "export_mjcf": ("warpgait.export.mjcf", "export_mjcf"),
    "model_to_mjcf": ("warpgait.export.mjcf", "model_to_mjcf"),
    "export_model_usd": ("warpgait.export.usd", "export_model_usd"),
    "export_motion_usd": ("warpgait.export.usd", "export_motion_usd"),
}

__all__ = ["Body", "Joint", "Model", "Shape", "ModelError", "OptionError", "WarpgaitError", "standard_human",
           "standing_qpos", *_LAZY]


def __getattr__(name):
    if name in _LAZY:
        import importlib

        mod, attr = _LAZY[name]
        return getattr(importlib.import_module(mod), attr)
    raise AttributeError(f"module 'warpgait' has no attribute {name!r}")
