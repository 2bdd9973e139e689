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

import hashlib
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


def _vec3(o: dict, key: str, path: Path, name: str) -> np.ndarray:
    v = o.get(key)
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape != (3,) or not np.all(np.isfinite(a)):
        raise MotioncError(f"obstacle '{name}': '{key}' must be 3 finite numbers (m)", path)
    return a


def load_scene(path: str | Path) -> Scene:
    """Parse and check a scene file; every problem is a MotioncError naming the file."""
    p = Path(path)
    try:
        raw = p.read_bytes()
        cfg = tomllib.loads(raw.decode("utf-8"))
    except FileNotFoundError:
        raise MotioncError("scene file not found", p) from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise MotioncError(f"not a readable TOML scene: {exc}", p) from None
    items = cfg.get("obstacle")
    if not isinstance(items, list) or not items:
        raise MotioncError("a scene needs at least one [[obstacle]]", p)
    obstacles, seen = [], set()
    for i, o in enumerate(items):
        name = str(o.get("name", f"obstacle{i}"))
        if name in seen:
            raise MotioncError(f"two obstacles are named '{name}'", p)
        seen.add(name)
        kind = o.get("type")
        if kind not in TYPES:
            raise MotioncError(f"obstacle '{name}': type must be one of {', '.join(TYPES)}", p)
        r = o.get("radius")
        if not isinstance(r, int | float) or not np.isfinite(r) or r <= 0:
            raise MotioncError(f"obstacle '{name}': radius must be a positive number (m)", p)
        if kind == "sphere":
            a = b = _vec3(o, "centre", p, name) if "centre" in o else _vec3(o, "center", p, name)
        else:
            a, b = _vec3(o, "from", p, name), _vec3(o, "to", p, name)
        obstacles.append(Obstacle(name, a, b, float(r)))
    links = cfg.get("links")
    if links is not None and (not isinstance(links, list) or not all(isinstance(x, str) for x in links) or not links):
        raise MotioncError("'links' must be a list of the robot's geom names", p)
    d_safe = cfg.get("d_safe", 0.01)
    if not isinstance(d_safe, int | float) or not np.isfinite(d_safe) or d_safe < 0:
        raise MotioncError("'d_safe' must be a non-negative number (m)", p)
    return Scene(p.resolve(), obstacles, links, float(d_safe), hashlib.sha256(raw).hexdigest())
