"""warpgait: physics-based gait characters from Kinect captures.

Public API (Warp-dependent parts load lazily, so ``import warpgait`` is fast and the model/capture side
works without initializing Warp):

* Model: :class:`Model`, :class:`Body`, :class:`Joint`, :class:`Shape`, :func:`standard_human`
* Simulation: :class:`Engine`, :class:`SimOptions`, :class:`Recording`
* Export: :func:`export_mjcf`, :func:`export_model_usd`, :func:`export_motion_usd`
"""

from .errors import ModelError, OptionError, WarpgaitError
from .model import Body, Joint, Model, Shape
from .standard import standard_human, standing_qpos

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
