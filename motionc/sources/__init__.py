"""Motion sources: clip files -> skeleton + per-frame global poses (BVH) or marker trajectories (C3D)
-> operator keypoints in the pelvis (body) frame. `load_clip(path)` picks the reader by suffix,
`load_keypoints` does the whole source side of a compile. Imports numpy only (no solver stack; the
C3D reader imports the `c3d` package when a C3D file is read)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

from motionc.errors import MotioncError
from motionc.sources.bvh import Clip, read_bvh

if TYPE_CHECKING:
    from motionc.sources.c3d import MarkerClip, MarkerMap, read_c3d

_LAZY = {"MarkerClip", "MarkerMap", "read_c3d"}  # the C3D side, loaded when a C3D file is read


def __getattr__(name: str):
    if name in _LAZY:
        from motionc.sources import c3d

        return getattr(c3d, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def load_clip(path: str | Path) -> Clip | MarkerClip:
    """A clip file (BVH, or C3D markers) -> Clip / MarkerClip. Raises MotioncError naming the file."""
    p = Path(path)
    if p.suffix.lower() == ".c3d":
        from motionc.sources.c3d import read_c3d

        return read_c3d(p)
    return read_bvh(p)


@dataclass(frozen=True)
class Source:
    """The source side of a compile: the clip, how it was read, and its keypoints."""

    clip: Clip | MarkerClip
    mapping: object  # keypoints.JointMap (BVH) or c3d.MarkerMap (C3D); both have .name
    scale: float  # m per file unit
    units: str
    keypoints: object  # keypoints.OperatorKeypoints
    notes: list[str] = field(default_factory=list)


def load_keypoints(path: str | Path, units: str | float | None = None, joint_map: str | Path | None = None,
                   frames: Callable[[int], slice] | None = None) -> Source:
    """Clip file -> keypoints. `joint_map`: a joint map (BVH) or marker map (C3D) TOML, else detected;
    `units` forces the length unit; `frames(n)` selects frames of an n-frame clip."""
    from motionc.sources.keypoints import detect_joint_map, infer_scale, load_joint_map, operator_keypoints

    clip = load_clip(path)
    if clip.n_frames < 2:
        raise MotioncError(f"clip has {clip.n_frames} frame(s); at least 2 are needed", clip.path)
    sl = frames(clip.n_frames) if frames else slice(0, clip.n_frames)
    if not isinstance(clip, Clip):  # C3D markers
        from motionc.sources.c3d import c3d_scale, detect_marker_map, load_marker_map, marker_keypoints

        mapping = load_marker_map(joint_map) if joint_map else detect_marker_map(clip)
        scale, unit = c3d_scale(clip, units)
        kp, notes = marker_keypoints(clip, mapping, scale, sl)
    else:
        mapping = load_joint_map(joint_map) if joint_map else detect_joint_map(clip)
        scale, unit = infer_scale(clip, mapping, units)
        kp, notes = operator_keypoints(clip, mapping, scale, drop_rest_frame=(sl.start == 0), frames=sl)
        kp = replace(kp, frames=kp.frames + sl.start)
    if len(kp.frames) < 2:
        raise MotioncError("fewer than 2 frames left to compile", clip.path)
    return Source(clip, mapping, scale, unit, kp, notes)


__all__ = ["Clip", "MarkerClip", "MarkerMap", "Source", "load_clip", "load_keypoints", "read_bvh", "read_c3d"]
