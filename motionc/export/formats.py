"""The export registry: one module per format behind one signature, `write(f, motion)`.

`export(src, fmt, out, fps)` reads a trajectory file, builds the whole configuration
(`motion.load_motion`) and has the format's module write it to a temporary file beside `out`, which
is renamed over `out` only when complete: a failed export leaves no partial file and never clobbers
one. Adding a format is adding a module with `write(f: BinaryIO, motion: RobotMotion) -> None` and a
row to FORMATS. Formats and schemas: docs/exports.md.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from motionc import fsio
from motionc.errors import MotioncError

if TYPE_CHECKING:  # the registry itself is light: `compile --export` checks names before any work
    from motionc.export.motion import RobotMotion


@dataclass(frozen=True)
class Format:
    name: str
    module: str  # motionc.export.<module> has write(f, motion)
    suffix: str  # file name ending of OUT by default
    summary: str
    extra: str | None = None  # optional dependency group it needs


FORMATS: dict[str, Format] = {f.name: f for f in [
    Format("csv", "csv_table", ".csv", "table: time, root position, root quaternion (wxyz), every joint"),
    Format("npz", "beyondmimic", ".npz", "BeyondMimic / mjlab motion: joints and MuJoCo FK of every body (wxyz)"),
    Format("mcap", "ros2_mcap", ".mcap", "ROS 2 bag: JointTrajectory, JointState stream, root PoseStamped",
           "ros"),
    Format("gmr", "gmr", ".pkl", "GMR pickle: root_pos, root_rot (xyzw), dof_pos"),
    Format("amp", "amp", ".amp.npz", "IsaacLab humanoid-AMP motion: dof and body states (wxyz)"),
    Format("html", "html_player", ".html", "self-contained HTML player (a browser, no install)"),
]}


def get_format(name: str) -> Format:
    """The format called `name`; a one-line error listing the known ones otherwise."""
    f = FORMATS.get(str(name).strip().lower())
    if f is None:
        raise MotioncError(f"unknown format '{name}' (known: {', '.join(FORMATS)})", "--format")
    return f


def parse_formats(values) -> list[Format]:
    """`--export csv --export npz,mcap` -> formats, in order, without repeats."""
    out: list[Format] = []
    for v in values or ():
        for name in str(v).split(","):
            if name.strip():
                f = get_format(name)
                if f not in out:
                    out.append(f)
    return out


def default_output(src: str | Path, fmt: Format) -> Path:
    """Beside the trajectory file: `clip.robot.h5` -> `clip.robot<suffix>`."""
    src = Path(src)
    return src.with_name(src.stem + fmt.suffix)


def write_motion(motion: RobotMotion, fmt: Format | str, out: str | Path, force: bool = True,
                 inputs=()) -> Path:
    """Write `motion` as `fmt` to `out`, atomically (`motionc.fsio`: temporary file beside it, fsync,
    rename; never over a non-regular file such as /dev/null or over one of `inputs`)."""
    fmt = get_format(fmt) if isinstance(fmt, str) else fmt
    out = Path(out)
    mod = importlib.import_module(f"motionc.export.{fmt.module}")
    with fsio.atomic_file(out, force=force, inputs=inputs) as tmp:
        with open(tmp, "xb") as f:
            mod.write(f, motion)
    return out


def export(src: str | Path, fmt: Format | str, out: str | Path | None = None, fps: float | None = None,
           force: bool = True) -> Path:
    """Export trajectory file `src` as `fmt` to `out` [default: beside `src`]; `fps` resamples."""
    from motionc.export.motion import load_motion

    fmt = get_format(fmt) if isinstance(fmt, str) else fmt
    return write_motion(load_motion(src, fps), fmt, out if out is not None else default_output(src, fmt), force,
                        [src])
