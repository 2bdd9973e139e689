"""Bounds on requests whose memory or run time would explode, checked before anything is allocated.
Each refusal is a MotioncError naming the option and stating the bound (docs/robustness.md)."""

from __future__ import annotations

import math

from motionc.errors import MotioncError

MAX_RATE_HZ = 100_000.0  # control rate of the smoothed trajectory
MAX_SAMPLE_VALUES = 20_000_000  # samples x joints of the smoothed trajectory (160 MB per float64 array)
MAX_FRAME_VALUES = 20_000_000  # frames x max(joints, 30 target values) of the per-frame solution
MAX_VIDEO_FPS = 240.0
MAX_SAMPLE_FPS = 1000.0


def _number(x, option: str) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise MotioncError(f"must be a finite number, got {x!r}", option)
    return float(x)


def check_range(x, option: str, lo: float, hi: float, unit: str = "") -> float:
    """`x` in (lo, hi] or MotioncError naming `option` and the range."""
    v = _number(x, option)
    if not lo < v <= hi:
        raise MotioncError(f"{v:g}{unit} is out of range: must be > {lo:g} and <= {hi:g}{unit}", option)
    return v


def check_rate(rate, option: str = "--rate") -> float:
    return check_range(rate, option, 0.0, MAX_RATE_HZ, " Hz")


def check_samples(duration_s: float, rate: float, n_joints: int, option: str = "--rate") -> int:
    """The number of samples a `duration_s` clip gives at `rate` Hz, if at least 2 and within
    MAX_SAMPLE_VALUES (samples x joints); else MotioncError naming `option`."""
    rate = check_rate(rate, option)
    m = math.floor(duration_s * rate + 1e-9) + 1
    if m < 2:
        raise MotioncError(f"{rate:g} Hz gives {m} sample over the clip's {duration_s:.3g} s: need at least 2 "
                           f"(a rate >= {1.0 / max(duration_s, 1e-12):.3g} Hz)", option)
    if m * n_joints > MAX_SAMPLE_VALUES:
        raise MotioncError(f"{rate:g} Hz over the clip's {duration_s:.3g} s gives {m} samples x {n_joints} joints, "
                           f"more than the bound of {MAX_SAMPLE_VALUES:,} values (memory); lower the rate or "
                           "compile a part with --frames", option)
    return m


def check_frames(n_frames: int, n_joints: int, option: str = "--frames") -> None:
    """Per-frame arrays (targets, solution) within MAX_FRAME_VALUES."""
    if n_frames * max(n_joints, 30) > MAX_FRAME_VALUES:
        raise MotioncError(f"{n_frames} frames x {max(n_joints, 30)} values per frame is more than the bound of "
                           f"{MAX_FRAME_VALUES:,} values (memory); compile a part with --frames A:B", option)
