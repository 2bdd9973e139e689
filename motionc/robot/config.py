"""The one typed schema of `robot.toml`: a frozen dataclass per section, parsed and checked once.

`parse_config(data, path)` turns the TOML dict into a `RobotConfig` or raises a `MotioncError` that
names the file and the key (`solver.iterations`): unknown keys (with a did-you-mean), wrong types (a
bool is not a number, a number not a bool, an int is a fine float), NaN/inf, values out of range.
Every default lives here, in the dataclass fields; `docs/robots.md`'s key table is `markdown_table()`
(a test keeps the two equal). Checks that need the model (joints, frames, limits, geoms) are in
`motionc.robot.model`. Light: imports neither numpy nor pinocchio.

Over 400 lines on purpose: the whole file's schema, its checks and its documentation stay in one place.
"""

from __future__ import annotations

import difflib
import functools
import math
import re
import types
from collections.abc import Callable, Mapping
from dataclasses import MISSING, dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, Union, get_args, get_origin, get_type_hints

from motionc.errors import MotioncError

SOLVERS = ("qp", "wqp", "hqp-original", "hqp-nullspace")
QP_BACKENDS = ("daqp", "qrqp")
# task groups a priority level may hold (both sides each), and which part of the arm each is about
TASKS = {"wrist_position": "wrist", "wrist_orientation": "wrist", "elbow_position": "elbow"}
# the paper's order: [wrist pose] > [elbow]
DEFAULT_LEVELS: tuple[tuple[str, ...], ...] = (("wrist_position", "wrist_orientation"), ("elbow_position",))


def parse_levels(value) -> tuple[tuple[str, ...], ...]:
    """`[solver] levels` (a list of lists of task names, highest priority first) -> tuple of tuples.
    Raises ValueError with a one-line reason."""
    if isinstance(value, str) or not isinstance(value, (list, tuple)) or not value:
        raise ValueError("levels must be a non-empty list of lists of task names, e.g. "
                         '[["wrist_position", "wrist_orientation"], ["elbow_position"]]')
    out, seen = [], set()
    for i, lv in enumerate(value):
        if isinstance(lv, str) or not isinstance(lv, (list, tuple)) or not lv:
            raise ValueError(f"level {i + 1} must be a non-empty list of task names, got {lv!r}")
        for t in lv:
            if not isinstance(t, str) or t not in TASKS:  # (a table or list here is no task name either)
                raise ValueError(f"unknown task {t!r} in level {i + 1} (tasks: {', '.join(TASKS)})")
            if t in seen:
                raise ValueError(f"task {t!r} is in more than one level")
            seen.add(t)
        out.append(tuple(lv))
    if not any(TASKS[t] == "wrist" for t in out[0]):
        raise ValueError("level 1 must hold a wrist task (wrist_position or wrist_orientation)")
    return tuple(out)


MIN_ARM_JOINTS = 7  # the wrist pose (6) plus the elbow (1): arms with fewer joints are refused
NAME_RE = re.compile(r"^[A-Za-z0-9_.-]+$")  # robot names become file names (caches, default outputs)


@dataclass(frozen=True)
class Range:
    """A closed or open interval; None is unbounded."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False

    def __contains__(self, v: float) -> bool:
        if self.lo is not None and (v <= self.lo if self.lo_open else v < self.lo):
            return False
        return not (self.hi is not None and (v >= self.hi if self.hi_open else v > self.hi))

    def __str__(self) -> str:
        if self.hi is None:
            return f"{'>' if self.lo_open else '>='} {self.lo:g}"
        if self.lo is None:
            return f"{'<' if self.hi_open else '<='} {self.hi:g}"
        return f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}{')' if self.hi_open else ']'}"


POSITIVE = Range(0.0, lo_open=True)
NON_NEGATIVE = Range(0.0)


def key(default: Any = MISSING, doc: str = "", unit: str = "", range: Range | None = None,  # noqa: A002
        choices: tuple[str, ...] | None = None, parse: Callable | None = None, pattern: re.Pattern | None = None,
        doc_key: str | None = None, nonempty: bool = True):
    """A schema field: its default, meaning, unit and admissible values."""
    return field(default=default, metadata={"doc": doc, "unit": unit, "range": range, "choices": choices,
                                            "parse": parse, "pattern": pattern, "doc_key": doc_key,
                                            "nonempty": nonempty})


def fail(path: str | Path, key_name: str, msg: str) -> MotioncError:
    return MotioncError(f"'{key_name}' {msg}", path)


def _show(v: Any) -> str:
    s = repr(v) if not isinstance(v, str) else f'"{v}"'
    return s if len(s) <= 40 else s[:37] + "..."


def _type_name(v: Any) -> str:
    return {bool: "a bool", int: "an integer", float: "a number", str: "a string", list: "a list",
            dict: "a table"}.get(type(v), type(v).__name__)


# --- scalar checkers: (value, path, key, meta) -> parsed value ---------------------------------------

def _bool(v, path, k, meta):
    if not isinstance(v, bool):
        raise fail(path, k, f"must be true or false (got {_type_name(v)} {_show(v)})")
    return v


def _int(v, path, k, meta):
    if isinstance(v, bool) or not isinstance(v, int):
        raise fail(path, k, f"must be an integer (got {_type_name(v)} {_show(v)})")
    return _ranged(v, path, k, meta)


def _float(v, path, k, meta):
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise fail(path, k, f"must be a number (got {_type_name(v)} {_show(v)})")
    v = float(v)
    if not math.isfinite(v):
        raise fail(path, k, f"must be a finite number (got {v})")
    return _ranged(v, path, k, meta)


def _ranged(v, path, k, meta):
    r = meta.get("range")
    if r is not None and v not in r:
        raise fail(path, k, f"must be {'in ' if r.lo is not None and r.hi is not None else ''}{r} (got {v:g})")
    return v


def _str(v, path, k, meta):
    if not isinstance(v, str):
        raise fail(path, k, f"must be a string (got {_type_name(v)} {_show(v)})")
    choices, pattern = meta.get("choices"), meta.get("pattern")
    if choices is not None and v not in choices:
        raise fail(path, k, f"must be one of {', '.join(choices)} (got {_show(v)})")
    if pattern is not None and not pattern.match(v):
        raise fail(path, k, f"must match {pattern.pattern} (got {_show(v)})")
    if meta.get("nonempty", True) and not v.strip():
        raise fail(path, k, "must not be empty")
    return v


def _names(v, path, k, meta):
    if not isinstance(v, list) or not all(isinstance(x, str) and x for x in v):
        raise fail(path, k, "must be a list of names (strings)")
    return tuple(v)


SCALARS = {bool: _bool, int: _int, float: _float, str: _str}


def _table(v, path, k) -> dict:
    if not isinstance(v, dict):
        raise fail(path, k, f"must be a table (got {_type_name(v)} {_show(v)})")
    return v


def _unknown(path, prefix: str, name: str, known) -> MotioncError:
    full = f"{prefix}.{name}" if prefix else name
    near = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
    hint = f" (did you mean '{(prefix + '.') if prefix else ''}{near[0]}'?)" if near else ""
    return MotioncError(f"unknown key '{full}'{hint}", path)


@functools.cache
def _hints(cls) -> dict:
    return get_type_hints(cls)


def parse_section(cls, data: Any, path: str | Path, prefix: str):
    """A dataclass `cls` from a TOML table: every key known, typed and in range; defaults from `cls`."""
    data = _table(data, path, prefix)
    hints = _hints(cls)
    known = {f.name: f for f in fields(cls)}
    for name in data:
        if name not in known:
            raise _unknown(path, prefix, name, known)
    kw = {}
    for f in fields(cls):
        k = f"{prefix}.{f.name}" if prefix else f.name
        if f.name not in data:
            if f.default is MISSING and f.default_factory is MISSING:
                raise MotioncError(f"missing key '{k}'", path)
            continue
        kw[f.name] = parse_value(hints[f.name], data[f.name], path, k, f.metadata)
    obj = cls(**kw)
    check = getattr(obj, "check", None)
    if check is not None:
        check(path, prefix)
    return obj


def parse_value(hint, v, path, k, meta: Mapping):
    if meta.get("parse") is not None:
        return meta["parse"](v, path, k)
    origin = get_origin(hint)
    if origin in (types.UnionType, Union):  # `float | None`: None is the TOML key's absence
        (hint,) = [a for a in get_args(hint) if a is not type(None)]
        origin = get_origin(hint)
    if is_dataclass(hint):
        return parse_section(hint, v, path, k)
    if origin is tuple:
        return _names(v, path, k, meta)
    return SCALARS[hint](v, path, k, meta)


# --- the sections ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ArmConfig:
    joints: tuple[str, ...] = key(doc="the arm's 1-DOF joints in chain order, shoulder to wrist "
                                      f"(at least {MIN_ARM_JOINTS})")
    shoulder_frame: str = key(doc="Pinocchio frame of the shoulder (MJCF bodies and URDF links are frames)")
    elbow_frame: str = key(doc="frame of the elbow: moved by the shoulder-side joints, not by the last joint")
    wrist_frame: str = key(doc="frame of the wrist, moved by every joint of the arm")

    def check(self, path, prefix):
        if len(self.joints) < MIN_ARM_JOINTS:
            raise fail(path, f"{prefix}.joints", f"lists {len(self.joints)} joints: motionc needs at least "
                       f"{MIN_ARM_JOINTS} per arm (6 for the wrist pose, 1 for the elbow)")
        dup = sorted({j for j in self.joints if self.joints.count(j) > 1})
        if dup:
            raise fail(path, f"{prefix}.joints", f"lists joint '{dup[0]}' twice")


@dataclass(frozen=True)
class ArmsConfig:
    left: ArmConfig = key(doc_key="arms.left")
    right: ArmConfig = key(doc_key="arms.right")

    def check(self, path, prefix):
        both = sorted(set(self.left.joints) & set(self.right.joints))
        if both:
            raise fail(path, f"{prefix}.right.joints", f"lists joint '{both[0]}', which is in arms.left too")

    def __getitem__(self, side: str) -> ArmConfig:
        return getattr(self, side)


@dataclass(frozen=True)
class JointLimitConfig:
    velocity: float | None = key(None, "joint velocity limit", "rad/s", POSITIVE)
    acceleration: float | None = key(None, "joint acceleration limit", "rad/s^2", POSITIVE)
    jerk: float | None = key(None, "joint jerk limit", "rad/s^3", POSITIVE)
    effort: float | None = key(None, "joint force or torque limit where the model states none tighter: bounds "
                                     "the time parametrisation and the force check", "N m or N", POSITIVE)


def _joint_values(v, path, k) -> dict[str, float | tuple[float, ...]]:
    """[locked]: joint -> a number (1-DOF joints) or a list of numbers (multi-DOF joints), finite."""
    out = {}
    for j, x in _table(v, path, k).items():
        if isinstance(x, list):
            out[j] = tuple(_float(e, path, f"{k}.{j}", {}) for e in x)
            if not x:
                raise fail(path, f"{k}.{j}", "must not be an empty list")
        else:
            out[j] = _float(x, path, f"{k}.{j}", {})
    return out


def _joint_numbers(v, path, k) -> dict[str, float]:
    return {j: _float(x, path, f"{k}.{j}", {}) for j, x in _table(v, path, k).items()}


def _limits(v, path, k) -> dict[str, JointLimitConfig]:
    return {j: parse_section(JointLimitConfig, x, path, f"{k}.{j}") for j, x in _table(v, path, k).items()}


@dataclass(frozen=True)
class WorkspaceConfig:
    samples: int = key(12000, "Monte Carlo samples over the joint limits (METHOD.md step 2)", "",
                       Range(10, 1_000_000))
    seed: int = key(0, "seed of the samples", "", NON_NEGATIVE)
    shrink: float = key(0.05, "shrink the sampled box by this fraction of its size on each side", "",
                        Range(0.0, 0.5, hi_open=True))


def _auto_bool(v, path, k) -> bool | str:
    if isinstance(v, bool) or v == "auto":
        return v
    raise fail(path, k, f'must be true, false or "auto" (got {_type_name(v)} {_show(v)})')


def _levels(v, path, k) -> tuple[tuple[str, ...], ...]:
    try:
        return parse_levels(v)
    except ValueError as e:
        raise fail(path, k, f"is wrong: {e}") from None


@dataclass(frozen=True)
class SolverConfig:
    solver: str = key("hqp-nullspace", "formulation (`--solver` overrides)", "", choices=SOLVERS)
    qpsol: str = key("daqp", "QP solver inside each level (`--qp` overrides)", "", choices=QP_BACKENDS)
    gain: float = key(1.0, "task-error feedback gain per iteration (1 = full correction)", "", POSITIVE)
    iterations: int = key(2, "HQP iterations per mocap frame", "", Range(1, 100))
    damping: float = key(1e-6, "Tikhonov regularisation of every level", "", NON_NEGATIVE)
    orientation_weight: float = key(0.3, "in level 1, 1 rad of wrist orientation error weighs like this", "m/rad",
                                    NON_NEGATIVE)
    elbow_weight: float = key(0.3, "wqp only: weight of the elbow task relative to the wrist task", "",
                              NON_NEGATIVE)
    posture_gain: float = key(0.0, "per iteration, pull of the damping term towards the calibration pose", "",
                              NON_NEGATIVE)
    posture: bool = key(False, "a third level pulling towards the calibration pose (HQP formulations)")
    slack_weight: float = key(1e4, "cost of the collision constraints' slack of last resort", "1/m^2", POSITIVE)
    velocity_scale: float = key(1.0, "the IK's joint velocity bounds are the limits times this: it solves the clip "
                                "as if played this many times slower (the time-scale policy then slows the "
                                "trajectory until the limits hold)", "", Range(1.0, 100.0))
    levels: tuple = key(DEFAULT_LEVELS, "priority levels, highest first, each a list of tasks ("
                        + ", ".join(TASKS) + "); level 1 holds a wrist task", parse=_levels)


@dataclass(frozen=True)
class RetargetConfig:
    max_scale: float = key(1.0, "cap of each axis' scale, times the robot/operator arm-length ratio", "", POSITIVE)
    reach_margin: float = key(0.97, "wrist targets stay this fraction short of full extension", "",
                              Range(0.0, 1.0, lo_open=True))
    max_hand_angular_speed: float = key(12.0, "rate limit of the wrist target orientation", "rad/s", POSITIVE)
    max_wrist_bend: float = key(85.0, "the hand's direction is held within this of the forearm's", "deg",
                                Range(0.0, 180.0, lo_open=True))
    reach_tol: float = key(1e-3, "frames tracked worse than this are solved globally (reachability pass)", "m",
                           POSITIVE)
    reachable_volume: bool = key(True, "map into the sampled reachable volume (false: clamp to the shrunk box)")
    project_orientation: bool = key(False, "where the wrist pose level leaves a wrist short of a position it can "
                                    "reach, project the orientation target onto the one reached with the position "
                                    "first (robot init writes true)")
    fit_scales: bool = key(True, "fit eq. 3's scales to the sampled reachable volume (max_outside), also with "
                           "reachable_volume = false (then the wrists are clamped to the shrunk box)")
    max_outside: float = key(0.02, "eq. 3's scales shrink until at most this fraction of mapped wrists lies "
                             "outside the reachable volume", "", Range(0.0, 1.0))
    elbow: str = key("nearest", "elbow targets on the robot arm's swivel circle: at the operator's swivel angle "
                     "(swivel) or nearest to the mapped elbow of eq. 2 (nearest)", "", choices=("swivel", "nearest"))
    wrist_first: bool | str = key("auto", "ease elbow targets where following the elbow costs wrist accuracy "
                                  'later: true, false or "auto", only with collision avoidance on (without it the '
                                  "global IK pass repairs lagging wrists, keeping the elbows)", parse=_auto_bool)
    wrist_first_tol: float = key(1e-4, "wrist-first: worse than the wrist-only QP by this", "m", POSITIVE)
    wrist_first_rot_tol: float = key(1e-3, "wrist-first: worse than the wrist-only QP by this", "rad", POSITIVE)
    wrist_first_lead: float = key(0.2, "wrist-first: easing starts this long before a stretch", "s", POSITIVE)
    wrist_first_abs: float = key(1e-4, "wrist-first runs only where a wrist is tracked worse than this", "m",
                                 POSITIVE)
    wrist_first_abs_rot: float = key(1e-3, "wrist-first runs only where a wrist is tracked worse than this", "rad",
                                     POSITIVE)


@dataclass(frozen=True)
class CollisionPair:
    a: str  # MJCF geom
    b: str
    d_safe: float | None  # m; None: [collision] d_safe


def _pairs(v, path, k) -> tuple[CollisionPair, ...]:
    if not isinstance(v, list):
        raise fail(path, k, f"must be a list of [geom, geom] or [geom, geom, d_safe] (got {_type_name(v)})")
    out, seen = [], set()
    for i, p in enumerate(v):
        ki = f"{k}[{i}]"
        if not isinstance(p, list) or len(p) not in (2, 3) or not all(isinstance(x, str) and x for x in p[:2]):
            raise fail(path, ki, f"must be [geom, geom] or [geom, geom, d_safe] (got {_show(p)})")
        if p[0] == p[1]:
            raise fail(path, ki, f"pairs geom '{p[0]}' with itself")
        pair = frozenset(p[:2])
        if pair in seen:
            raise fail(path, ki, f"lists the pair {p[0]}, {p[1]} twice")
        seen.add(pair)
        d = _float(p[2], path, ki, {"range": NON_NEGATIVE}) if len(p) == 3 else None
        out.append(CollisionPair(p[0], p[1], d))
    return tuple(out)


def _vec3(v, path, k) -> tuple[float, float, float]:
    if not isinstance(v, list) or len(v) != 3:
        raise fail(path, k, f"must be a list of 3 numbers (got {_show(v)})")
    return tuple(_float(x, path, k, {}) for x in v)


def _geoms(v, path, k) -> tuple[dict, ...]:
    """[[collision.geoms]] / [[validation.geoms]]: capsules {name, body, from, to, radius} or spheres
    {name, body, centre, radius} in the body's frame (m), for models without collision geometry."""
    if not isinstance(v, list):
        raise fail(path, k, f"must be a list of tables (got {_type_name(v)})")
    out, names = [], set()
    for i, g in enumerate(v):
        ki = f"{k}[{i}]"
        g = _table(g, path, ki)
        extra = set(g) - {"name", "body", "from", "to", "centre", "radius"}
        if extra:
            raise fail(path, f"{ki}.{sorted(extra)[0]}", "is not a key of a geom (name, body, from, to, centre, "
                       "radius)")
        for need in ("name", "body", "radius"):
            if need not in g:
                raise MotioncError(f"missing key '{ki}.{need}'", path)
        e = {"name": _str(g["name"], path, f"{ki}.name", {}), "body": _str(g["body"], path, f"{ki}.body", {}),
             "radius": _float(g["radius"], path, f"{ki}.radius", {"range": POSITIVE})}
        if "centre" in g and not ("from" in g or "to" in g):
            e["centre"] = _vec3(g["centre"], path, f"{ki}.centre")
        elif "from" in g and "to" in g and "centre" not in g:
            e["from"], e["to"] = _vec3(g["from"], path, f"{ki}.from"), _vec3(g["to"], path, f"{ki}.to")
        else:
            raise fail(path, ki, "needs from and to (a capsule) or centre (a sphere)")
        if e["name"] in names:
            raise fail(path, f"{ki}.name", f"'{e['name']}' names two geoms")
        names.add(e["name"])
        out.append(e)
    return tuple(out)


def _ints(v, path, k) -> tuple[int, ...]:
    if not isinstance(v, list):
        raise fail(path, k, f"must be a list of integers (got {_type_name(v)})")
    return tuple(_int(x, path, k, {"range": Range(0, 31)}) for x in v)


def _body_pairs(v, path, k) -> tuple[tuple[str, str], ...]:
    if not isinstance(v, list) or not all(isinstance(p, list) and len(p) == 2 and all(isinstance(x, str) for x in p)
                                          for p in v):
        raise fail(path, k, f"must be a list of [body, body] (got {_show(v)})")
    return tuple((p[0], p[1]) for p in v)


def _gains(v, path, k) -> dict[str, dict[str, float]]:
    out = {}
    for j, g in _table(v, path, k).items():
        g = _table(g, path, f"{k}.{j}")
        bad = set(g) - {"kp", "kd"}
        if bad:
            raise fail(path, f"{k}.{j}.{sorted(bad)[0]}", "is not a gain (kp, kd)")
        out[j] = {n: _float(x, path, f"{k}.{j}.{n}", {"range": NON_NEGATIVE}) for n, x in g.items()}
    return out


@dataclass(frozen=True)
class CollisionConfig:
    enabled: bool = key(False, "self-collision avoidance by default (`--avoid-collisions` overrides)")
    d_influence: float = key(0.05, "below this distance a pair's velocity damper is active", "m", POSITIVE)
    xi: float = key(0.5, "the damper's approach speed at d_influence", "m/s", POSITIVE)
    max_rows: int = key(2, "per arm and iteration, QPs carry the rows of up to this many (or 4x) pairs within "
                           "influence, else all rows; 0: always all rows", "", Range(0, 1000))
    d_safe: float = key(0.01, "minimum distance of pairs that give none", "m", NON_NEGATIVE)
    pairs: tuple[CollisionPair, ...] = key((), "[geom, geom] or [geom, geom, d_safe (m)]: MJCF capsule or sphere "
                                               "geoms kept apart", parse=_pairs)
    geoms: tuple = key((), "capsules {name, body, from, to, radius} or spheres {name, body, centre, radius} "
                           "(body frame) for a model without collision geoms; pairs may name them, validation "
                           "checks them", "m", parse=_geoms, doc_key="collision.geoms")

    def check(self, path, prefix):
        given = [(f"{prefix}.d_safe", self.d_safe)] + [(f"{prefix}.pairs[{i}]", p.d_safe)
                                                      for i, p in enumerate(self.pairs) if p.d_safe is not None]
        where, worst = max(given, key=lambda x: x[1])
        if self.pairs and self.d_influence <= worst:
            raise fail(path, f"{prefix}.d_influence", f"({self.d_influence:g} m) must exceed every d_safe: "
                       f"'{where}' gives {worst:g} m")


@dataclass(frozen=True)
class ValidationConfig:
    environment_bodies: tuple[str, ...] = key(("world",), "bodies whose contacts count as environment collisions")
    joint_limit_tolerance: float = key(1e-9, "allowed joint limit violation", "rad", NON_NEGATIVE)
    penetration_tolerance: float = key(1e-4, "deeper contacts fail the collision checks", "m", NON_NEGATIVE)
    max_task_error: float = key(0.05, "99th percentile of the final trajectory's wrist error", "m", POSITIVE)
    max_tracking_error: float = key(0.05, "joint tracking error of the feed-forward + PD replay in simulation",
                                    "rad", POSITIVE)
    force_margin: float = key(1.0, "required joint force / the joint's force limit", "", POSITIVE)
    collision_groups: tuple = key((), "geom groups holding collision geometry besides geoms with contact bits",
                                  parse=_ints)
    exclude: tuple = key((), "[body, body] pairs never checked for collision", parse=_body_pairs)
    geoms: tuple = key((), "collision capsules/spheres for validation only (as collision.geoms)", "m",
                       parse=_geoms, doc_key="validation.geoms")
    controller: str = key("actuators", "replay through the model's affine actuators, or generalised forces", "",
                          choices=("actuators", "generalized"))
    pd_bandwidth_hz: float = key(10.0, "PD bandwidth of joints without servo or configured gains", "Hz", POSITIVE)
    gains: dict = key(None, "joint (or `default`) -> {kp (N m/rad), kd (N m s/rad)} of the replay's PD",
                      parse=_gains, doc_key="validation.gains.<joint>")

    def __post_init__(self):
        if self.gains is None:
            object.__setattr__(self, "gains", {})


@dataclass(frozen=True)
class RobotConfig:
    model: str = key(doc="MJCF (.xml) or URDF (.urdf), relative to this file; $VARS are expanded")
    root_frame: str = key(doc="Pinocchio frame all targets are expressed in (the pelvis)")
    arms: ArmsConfig = key(doc_key="arms")
    name: str | None = key(None, "robot name (default: the folder's name); letters, digits, _ . -",
                           pattern=NAME_RE)
    description: str = key("", "one line for `motionc robots`", nonempty=False)
    control_rate: float = key(500.0, "rate of the smoothed trajectory (`--rate` overrides)", "Hz",
                              Range(0.0, 10000.0, lo_open=True))
    locked: dict = key(None, "joint -> value held fixed (rad, or a list for "
                       "multi-DOF joints, e.g. a free joint's x y z qx qy qz qw); every non-arm joint is locked, "
                       "at its neutral value unless listed", parse=_joint_values, doc_key="locked.<joint>")
    calibration: dict = key(None, "arm joint -> value (rad) of the calibration pose (arms hanging, palms to the "
                            "thighs); unnamed joints are 0", parse=_joint_numbers, doc_key="calibration.<joint>")
    limits: dict = key(None, "per arm joint (or `default`): velocity, acceleration, jerk", parse=_limits,
                       doc_key="limits")
    workspace: WorkspaceConfig = key(WorkspaceConfig())
    solver: SolverConfig = key(SolverConfig())
    retarget: RetargetConfig = key(RetargetConfig())
    collision: CollisionConfig = key(CollisionConfig())
    validation: ValidationConfig = key(ValidationConfig())
    path: str = field(default="", metadata={"internal": True})  # the file it came from

    def __post_init__(self):
        for name in ("locked", "calibration", "limits"):
            if getattr(self, name) is None:
                object.__setattr__(self, name, {})

    def check(self, path, prefix):
        default = self.limits.get("default", JointLimitConfig())
        arm_joints = set(self.arms.left.joints) | set(self.arms.right.joints)
        for j in self.limits:
            if j != "default" and j not in arm_joints:
                raise fail(path, f"limits.{j}", "names no arm joint (a table per arm joint, or [limits.default])")
        for j in [*self.arms.left.joints, *self.arms.right.joints]:
            lim = self.limits.get(j, JointLimitConfig())
            for f in ("velocity", "acceleration", "jerk"):
                if getattr(lim, f) is None and getattr(default, f) is None:
                    raise MotioncError(f"missing key 'limits.default.{f}' (no {f} limit for joint '{j}')", path)
        for j in self.calibration:
            if j not in arm_joints:
                raise fail(path, f"calibration.{j}", "names no arm joint")
        for j in self.locked:
            if j in arm_joints:
                raise fail(path, f"locked.{j}", "is an arm joint: arm joints move, they cannot be locked")

    def joint_limit(self, joint: str, kind: str) -> float:
        """velocity / acceleration / jerk limit of an arm joint: its own table, else [limits.default]."""
        own = getattr(self.limits.get(joint, JointLimitConfig()), kind)
        return own if own is not None else getattr(self.limits["default"], kind)


_INTERNAL = {"path"}


def parse_config(data: dict, path: str | Path) -> RobotConfig:
    """The typed config of one robot.toml (its parsed TOML `data`); MotioncError naming `path` and the key."""
    if "path" in data:
        raise _unknown(path, "", "path", [f.name for f in fields(RobotConfig) if f.name not in _INTERNAL])
    cfg = parse_section(RobotConfig, data, path, "")
    object.__setattr__(cfg, "path", str(path))
    return cfg


def key_line(text: str, key_name: str) -> int | None:
    """1-based line of a dotted key (`solver.iterations`, `collision.pairs[3]`) in TOML text written
    with [section] headers and `key = value` lines; None when it cannot be told (inline tables)."""
    parts = re.sub(r"\[\d+\]$", "", key_name).split(".")
    lines = text.splitlines()
    heads = [(i, m.group(1).replace(" ", "").replace('"', "")) for i, ln in enumerate(lines)
             if (m := re.match(r"^\s*\[\[?\s*([^\]]+?)\s*\]\]?", ln))]
    for n in range(len(parts) - 1, -1, -1):
        section, rest = ".".join(parts[:n]), parts[n]
        if n == 0:
            start, end = 0, heads[0][0] if heads else len(lines)
        else:
            hit = [i for i, (j, h) in enumerate(heads) if h == section]
            if not hit:
                continue
            start = heads[hit[0]][0] + 1
            end = heads[hit[0] + 1][0] if hit[0] + 1 < len(heads) else len(lines)
        pat = re.compile(rf'^\s*"?{re.escape(rest)}"?\s*=')
        for i in range(start, end):
            if pat.match(lines[i]):
                return i + 1
    for j, h in heads:  # a whole section: its header
        if h == ".".join(parts) or h.startswith(".".join(parts) + "."):
            return j + 1
    return None


# --- documentation -----------------------------------------------------------------------------------

def _as_lists(v):
    return [_as_lists(x) for x in v] if isinstance(v, tuple) else v


def _type_doc(hint) -> str:
    if get_origin(hint) in (types.UnionType, Union):
        hint = next(a for a in get_args(hint) if a is not type(None))
    if get_origin(hint) is tuple:
        return "list of strings"
    return {bool: "bool", int: "integer", float: "number", str: "string"}.get(hint, "table")


def schema_rows(cls=RobotConfig, prefix: str = "") -> list[tuple[str, str, str, str, str]]:
    """(key, type, default, admissible values, meaning) of every key of the schema, in file order."""
    rows = []
    hints = get_type_hints(cls)
    for f in fields(cls):
        if f.metadata.get("internal"):
            continue
        k = f.metadata.get("doc_key") or (f"{prefix}.{f.name}" if prefix else f.name)
        hint = hints[f.name]
        if is_dataclass(hint):
            rows += schema_rows(hint, k)
            continue
        if k == "limits":
            rows += schema_rows(JointLimitConfig, "limits.default")
            rows += [(r[0].replace("limits.default", "limits.<joint>"), *r[1:3], r[3],
                      r[4] + " (overrides [limits.default])") for r in schema_rows(JointLimitConfig, "limits.default")]
            continue
        m = f.metadata
        if f.default is MISSING:
            default = "required"
        elif f.default is None or f.default == () or k in ("locked.<joint>",):
            default = "-" if k != "name" else "folder name"
        elif isinstance(f.default, bool):
            default = str(f.default).lower()
        elif isinstance(f.default, str):
            default = f'"{f.default}"' if f.default else '""'
        elif isinstance(f.default, tuple):
            default = str(_as_lists(f.default)).replace("'", '"')
        else:
            default = f"{f.default:g}"
        allowed = (str(m["range"]) if m.get("range") else ", ".join(m["choices"]) if m.get("choices") else "")
        kind = {"locked.<joint>": "number or list", "calibration.<joint>": "number",
                "collision.pairs": "list of lists", "solver.levels": "list of lists",
                "retarget.wrist_first": "bool or string"}.get(k, _type_doc(hint))
        if k in ("locked.<joint>", "calibration.<joint>"):
            allowed = "finite, inside the joint's limits"
        doc = m.get("doc", "") + (f" ({m['unit']})" if m.get("unit") else "")
        rows.append((k, kind, default, allowed, doc))
    return rows


def markdown_table() -> str:
    """The key table of docs/robots.md."""
    lines = ["| key | type | default | admissible | meaning |", "|---|---|---|---|---|"]
    for k, t, d, a, doc in schema_rows():
        lines.append(f"| `{k}` | {t} | {d} | {a} | {doc.replace('|', '/')} |")
    return "\n".join(lines)


if __name__ == "__main__":  # python -m motionc.robot.config: print the table of docs/robots.md
    print(markdown_table())
