"""Scene obstacles: spheres and capsules fixed in the robot's root frame, from a TOML file.

    # units: metres; frame: the robot's root frame (x forward, y left, z up for the bundled robots)
    d_safe = 0.01                                  # optional, m: the gap every link keeps
    links = ["left_forearm_geom", "left_hand_geom"]  # optional: the robot geoms that keep clear
    [[obstacle]]
    name = "table_edge"
    type = "capsule"          # or "sphere"
    from = [0.40, -0.40, -0.05]
    to = [0.40, 0.40, -0.05]
    radius = 0.04
    [[obstacle]]
    name = "lamp"
    type = "sphere"
    centre = [0.35, 0.0, 0.30]
    radius = 0.06

Without `links`, every robot geom named in the robot config's collision pairs keeps clear. Other
shapes are approximated by these (a box by capsules along its edges, or spheres over its faces).
"""

from __future__ import annotations

import difflib
import hashlib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motionc.errors import MotioncError

TYPES = ("sphere", "capsule")


@dataclass(frozen=True)
class Obstacle:
    name: str
    a: np.ndarray  # (3,) segment end in the root frame, m (a sphere: a == b)
    b: np.ndarray
    radius: float  # m


@dataclass(frozen=True)
class Scene:
    path: Path
    obstacles: list[Obstacle]
    links: list[str] | None  # robot geoms that keep clear (None: those of the collision pairs)
    d_safe: float  # m
    sha256: str


MAX_OBSTACLES = 32  # each adds a collision row per robot link to the step; its build time grows faster than linearly
MAX_RADIUS = 10.0  # m
MAX_COORD = 100.0  # m, from the root frame
KEYS = {"sphere": ("name", "type", "radius", "centre", "center"), "capsule": ("name", "type", "radius", "from", "to")}
TOP_KEYS = ("d_safe", "links", "obstacle")


def _unknown(p: Path, where: str, k: str, known) -> MotioncError:
    near = difflib.get_close_matches(k, list(known), n=1, cutoff=0.6)
    return MotioncError(f"unknown key '{where}{k}'" + (f" (did you mean '{where}{near[0]}'?)" if near else ""), p)


def _number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _vec3(o: dict, key: str, path: Path, where: str) -> np.ndarray:
    v = o.get(key)
    if not (isinstance(v, list) and len(v) == 3 and all(_number(x) for x in v)):
        raise MotioncError(f"'{where}{key}' must be 3 finite numbers (m), got {v!r:.40}", path)
    a = np.asarray(v, dtype=float)
    if np.abs(a).max() > MAX_COORD:
        raise MotioncError(f"'{where}{key}' must lie within {MAX_COORD:g} m of the root frame", path)
    return a


def _obstacle(o, i: int, p: Path, seen: set) -> Obstacle:
    where = f"obstacle[{i}]."
    if not isinstance(o, dict):
        raise MotioncError(f"'obstacle[{i}]' must be a table ([[obstacle]])", p)
    kind = o.get("type")
    if kind not in TYPES:
        raise MotioncError(f"'{where}type' must be one of {', '.join(TYPES)} (got {kind!r:.40})", p)
    for k in o:
        if k not in KEYS[kind]:
            raise _unknown(p, where, k, KEYS[kind])
    name = o.get("name", f"obstacle{i}")
    if not isinstance(name, str) or not name.strip():
        raise MotioncError(f"'{where}name' must be a non-empty string", p)
    if name in seen:
        raise MotioncError(f"two obstacles are named '{name}'", p)
    seen.add(name)
    r = o.get("radius")
    if not _number(r) or not 0 < r <= MAX_RADIUS:
        raise MotioncError(f"'{where}radius' ({name}) must be a positive number (m), at most {MAX_RADIUS:g} "
                           f"(got {r!r:.40})", p)
    if kind == "sphere":
        if ("centre" in o) == ("center" in o):
            raise MotioncError(f"'{where}centre' ({name}): a sphere needs one centre (or center)", p)
        a = b = _vec3(o, "centre" if "centre" in o else "center", p, where)
    else:
        a, b = _vec3(o, "from", p, where), _vec3(o, "to", p, where)
    return Obstacle(name, a, b, float(r))


def load_scene(path: str | Path) -> Scene:
    """Parse and check a scene file; every problem is a MotioncError naming the file and the key."""
    p = Path(path)
    try:
        raw = p.read_bytes()
        cfg = tomllib.loads(raw.decode("utf-8"))
    except FileNotFoundError:
        raise MotioncError("scene file not found", p) from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise MotioncError(f"not a readable TOML scene: {exc}", p) from None
    for k in cfg:
        if k not in TOP_KEYS:
            raise _unknown(p, "", k, TOP_KEYS)
    items = cfg.get("obstacle")
    if not isinstance(items, list) or not items:
        raise MotioncError("a scene needs at least one [[obstacle]]", p)
    if len(items) > MAX_OBSTACLES:
        raise MotioncError(f"{len(items)} obstacles: at most {MAX_OBSTACLES} (each adds collision rows to the "
                           "generated step, and its compile time grows with them)", p)
    seen: set = set()
    obstacles = [_obstacle(o, i, p, seen) for i, o in enumerate(items)]
    links = cfg.get("links")
    if links is not None and (not isinstance(links, list) or not links
                              or not all(isinstance(x, str) and x for x in links)):
        raise MotioncError("'links' must be a list of the robot's geom names", p)
    if links is not None and len(set(links)) != len(links):
        raise MotioncError("'links' names a geom twice", p)
    d_safe = cfg.get("d_safe", 0.01)
    if not _number(d_safe) or not 0 <= d_safe <= 1.0:
        raise MotioncError(f"'d_safe' must be a non-negative number (m), at most 1 (got {d_safe!r:.40})", p)
    return Scene(p.resolve(), obstacles, links, float(d_safe), hashlib.sha256(raw).hexdigest())
