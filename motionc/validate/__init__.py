"""Validation by MuJoCo playback: checks, report (summary.json, plots, video)."""

from motionc.validate.report import Check, Playback, validate

__all__ = ["Check", "Playback", "validate"]
