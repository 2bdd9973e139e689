"""Motion sources: clip files -> skeleton + per-frame global poses -> operator keypoints in the pelvis
frame. `load_clip(path)` picks the reader by suffix. Imports numpy only (no solver stack)."""

from __future__ import annotations

from pathlib import Path

from motionc.errors import MotioncError
from motionc.sources.bvh import Clip, read_bvh


def load_clip(path: str | Path) -> Clip:
    """A clip file (BVH) -> Clip. Raises MotioncError naming the file on bad input."""
    p = Path(path)
    if p.suffix.lower() == ".c3d":
        raise MotioncError("C3D marker files are not supported yet (BVH only)", p)
    return read_bvh(p)


__all__ = ["Clip", "load_clip", "read_bvh"]
