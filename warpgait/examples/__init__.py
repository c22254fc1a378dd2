"""Runnable examples (``python -m warpgait.examples.<name>``)."""
