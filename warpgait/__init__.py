"""warpgait: physics-based gait characters from Kinect captures.

Public API (Warp-dependent parts load lazily, so ``import warpgait`` is fast and the model/capture side
works without initializing Warp):

* Model: :class:`Model`, :class:`Body`, :class:`Joint`, :class:`Shape`, :func:`standard_human`
* Simulation: :class:`Engine`, :class:`SimOptions`, :class:`Recording`
* Export: :func:`export_mjcf`, :func:`export_model_usd`, :func:`export_motion_usd`
"""

import os as _os

# In a source checkout used without installation (PYTHONPATH=repo), let ``warpgait.kernels`` and
# ``warpgait.capture`` resolve to the top-level kernels/ and capture/ folders, as the installed package-dir
# mapping of pyproject.toml does.
_root = _os.path.dirname(_os.path.dirname(_os.path.abspath(__file__)))
if _os.path.isfile(_os.path.join(_root, "kernels", "__init__.py")) and _root not in __path__:
    __path__.append(_root)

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
