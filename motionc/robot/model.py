"""A robot is a folder: a model file (MJCF or URDF) plus `robot.toml`. Nothing robot-specific in code.

`load_robot(spec)` accepts a bundled robot's name (`ruina`), a folder holding `robot.toml`, or a path
to a TOML file. The Pinocchio model is reduced to the arms' joints: every other joint is locked at
the value in `[locked]` (or its neutral value), as the paper locks the hip and waist.

What a compile needs of a robot that the model gives (joint names, limits, locked and calibration
configurations) is cached under `$MOTIONC_CACHE/robot/`, keyed by the config's and the model's bytes
(with its MJCF includes), once every check of the model against the config has passed: a robot seen
before loads without Pinocchio, and `Robot.model` / `Robot.full_model` build the models on first use.
"""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from motionc.errors import MotioncError
from motionc.layout import SIDES
from motionc.robot import robot_cache
from motionc.robot.config import RobotConfig
from motionc.robot.registry import model_path, read_config, with_key_line

if TYPE_CHECKING:
    import pinocchio as pin

LIMIT_TOL = 1e-6  # rad (m): a locked or calibration value further outside the joint's limits is refused


@dataclass(frozen=True)
class Arm:
    """One arm: its active joints (names, in chain order) and its Pinocchio frame names."""

    joints: tuple[str, ...]
    shoulder_frame: str
    elbow_frame: str
    wrist_frame: str


@dataclass(frozen=True)
class JointLimits:
    """Per active joint (order of `Robot.joint_names`): position (rad) and derivative limits."""

    lower: np.ndarray  # (n,) rad
    upper: np.ndarray  # (n,) rad
    velocity: np.ndarray  # (n,) rad/s
    acceleration: np.ndarray  # (n,) rad/s^2
    jerk: np.ndarray  # (n,) rad/s^3


class Models:
    """A robot's Pinocchio models, built on first use (`_build`: the same models whether the robot
    was loaded from the cache or not)."""

    def __init__(self, cfg: RobotConfig, cfg_file: Path, model_file: Path, built: tuple | None = None):
        self.cfg, self.cfg_file, self.model_file, self._built = cfg, cfg_file, model_file, built

    def get(self) -> tuple[pin.Model, pin.Model]:
        """(full, reduced)."""
        if self._built is None:
            full, model, _ = _build(self.cfg, self.cfg_file, self.model_file)
            self._built = (full, model)
        return self._built


@dataclass
class Robot:
    """A loaded robot: config, full and reduced Pinocchio models (loaded on first use), limits,
    calibration pose."""

    name: str
    folder: Path
    config_file: Path
    model_file: Path
    config: RobotConfig  # the typed robot.toml (motionc.robot.config)
    models: Models = field(repr=False, compare=False)  # `full_model` (every joint), `model` (reduced)
    root_frame: str
    arms: dict[str, Arm]
    locked: dict[str, float]  # joint name -> value (rad) for 1-DOF joints; full config below
    q_locked_full: np.ndarray  # (full nq,) the configuration used to lock joints
    joint_names: tuple[str, ...]  # active joints, order of the reduced model's q
    limits: JointLimits
    q_calibration: np.ndarray  # (n,) rad
    control_rate: float  # Hz
    cache_key: str = ""  # sha256 of config and model bytes (motionc.robot.effort keys its dynamics by it)

    @property
    def full_model(self) -> pin.Model:
        """Every joint of the model."""
        return self.models.get()[0]

    @property
    def model(self) -> pin.Model:
        """Reduced: only the arms' joints are free (the others locked at `q_locked_full`)."""
        return self.models.get()[1]

    @property
    def nq(self) -> int:
        return len(self.limits.lower)

    def arm_indices(self, side: str) -> np.ndarray:
        """Indices into q of one arm's joints."""
        return np.array([self.joint_names.index(j) for j in self.arms[side].joints])

    def fingerprint(self) -> str:
        """sha256 over the model file bytes and the config bytes (cache key material)."""
        h = hashlib.sha256()
        h.update(self.model_file.read_bytes())
        h.update(self.config_file.read_bytes())
        return h.hexdigest()


def _is_file(p: Path) -> bool:
    """Path.is_file, False for names the OS refuses (too long, invalid)."""
    try:
        return p.is_file()
    except (OSError, ValueError):
        return False


@contextmanager
def _quiet_stderr():
    """Silence C++ libraries writing straight to fd 2 (urdfdom complains about unnamed materials)."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)


def _load_model(model_file: Path) -> pin.Model:
    import pinocchio as pin

    if not model_file.is_file():
        raise MotioncError("robot model file not found", model_file)
    suffix = model_file.suffix.lower()
    if suffix not in (".urdf", ".xml"):
        raise MotioncError("robot model must be MJCF (.xml) or URDF (.urdf)", model_file)
    try:
        with _quiet_stderr():
            if suffix == ".urdf":
                return pin.buildModelFromUrdf(str(model_file))
            return pin.buildModelFromMJCF(str(model_file))
    except Exception as exc:  # Pinocchio raises plain RuntimeError/ValueError on bad files
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise MotioncError(f"cannot load robot model: {msg}", model_file) from None


def _ancestors(model: pin.Model, joint_id: int) -> set[int]:
    """Ids of `joint_id` and every joint above it in the kinematic tree (the universe, 0, excluded)."""
    out = set()
    while joint_id > 0:
        out.add(joint_id)
        joint_id = model.parents[joint_id]
    return out


def _moved_by(model: pin.Model, frame: str, joint_ids: list[int]) -> int:
    """How many of an arm's joints (chain order) move `frame`: they form a prefix of the chain."""
    above = _ancestors(model, model.frames[model.getFrameId(frame)].parentJoint)
    return sum(j in above for j in joint_ids)


def _check_arms(cfg: RobotConfig, full: pin.Model, path: Path) -> None:
    """Arm joints exist, have one DOF, follow the chain; the arm's frames sit where their names say."""
    names = list(full.names)
    for side in SIDES:
        a, k = cfg.arms[side], f"arms.{side}"
        for j in a.joints:
            if j not in names:
                raise MotioncError(f"'{k}.joints': joint '{j}' is not in the model", path)
            jm = full.joints[full.getJointId(j)]
            if jm.nv != 1 or jm.nq != 1:
                raise MotioncError(f"'{k}.joints': arm joint '{j}' must have one degree of freedom", path)
        ids = [full.getJointId(j) for j in a.joints]
        for prev, nxt, name in zip(ids, ids[1:], a.joints[1:], strict=False):
            if prev not in _ancestors(full, nxt):
                raise MotioncError(f"'{k}.joints': joints out of chain order: '{name}' does not follow "
                                   f"'{full.names[prev]}' in the kinematic tree", path)
        for f in ("shoulder_frame", "elbow_frame", "wrist_frame"):
            if not full.existFrame(getattr(a, f)):
                raise MotioncError(f"'{k}.{f}': frame '{getattr(a, f)}' is not in the model", path)
        n = len(ids)
        m_s, m_e, m_w = (_moved_by(full, getattr(a, f), ids) for f in ("shoulder_frame", "elbow_frame", "wrist_frame"))
        if m_w != n:
            raise MotioncError(f"'{k}.wrist_frame': frame '{a.wrist_frame}' is moved by {m_w} of the arm's {n} "
                               "joints; a wrist frame must be moved by all of them", path)
        if not 1 <= m_e < n:
            raise MotioncError(f"'{k}.elbow_frame': frame '{a.elbow_frame}' is moved by {m_e} of the arm's {n} "
                               "joints; an elbow frame is moved by the shoulder-side joints, not the last", path)
        if m_s >= m_e:
            raise MotioncError(f"'{k}.shoulder_frame': frame '{a.shoulder_frame}' is moved by {m_s} of the arm's "
                               f"joints, the elbow frame by {m_e}: the shoulder must come before the elbow", path)
    if not full.existFrame(cfg.root_frame):
        raise MotioncError(f"'root_frame': frame '{cfg.root_frame}' is not in the model", path)
    for side in SIDES:
        ids = [full.getJointId(j) for j in cfg.arms[side].joints]
        if _moved_by(full, cfg.root_frame, ids):
            raise MotioncError(f"'root_frame': frame '{cfg.root_frame}' is moved by the {side} arm's joints", path)


def _locked_configuration(cfg: RobotConfig, full: pin.Model, path: Path) -> np.ndarray:
    """The full configuration that locks every non-arm joint: [locked] values, else neutral."""
    import pinocchio as pin

    names = list(full.names)
    q_full = pin.neutral(full)
    lo, hi = full.lowerPositionLimit, full.upperPositionLimit
    for jname, val in cfg.locked.items():
        if jname not in names:
            raise MotioncError(f"'locked.{jname}': joint '{jname}' is not in the model", path)
        jm = full.joints[full.getJointId(jname)]
        vals = np.atleast_1d(np.asarray(val, dtype=float))
        if vals.size != jm.nq:
            raise MotioncError(f"'locked.{jname}': joint '{jname}' needs {jm.nq} value(s) (got {vals.size})", path)
        sl = slice(jm.idx_q, jm.idx_q + jm.nq)
        out = (vals < lo[sl] - LIMIT_TOL) | (vals > hi[sl] + LIMIT_TOL)
        if jm.nq == 1 and np.any(out):  # multi-DOF joints (free, spherical): no meaningful position limits
            i = int(np.flatnonzero(out)[0])
            raise MotioncError(f"'locked.{jname}': value {vals[i]:g} is outside the joint's limits "
                               f"[{lo[sl][i]:g}, {hi[sl][i]:g}]", path)
        q_test = pin.neutral(full)
        q_test[sl] = vals
        if not pin.isNormalized(full, q_test, 1e-4):  # values written to 6 digits pass
            raise MotioncError(f"'locked.{jname}': the values of joint '{jname}' hold a quaternion that is not of "
                               "unit norm", path)
        q_full[sl] = vals
    return q_full


def _mjcf_names(model_file: Path, tag: str, seen: set | None = None) -> set[str] | None:
    """Names of the MJCF's `tag` elements (following <include>); None if the file cannot be read so."""
    import xml.etree.ElementTree as ET

    seen = set() if seen is None else seen
    if model_file in seen:
        return set()
    seen.add(model_file)
    try:
        root = ET.parse(model_file).getroot()
    except (OSError, ET.ParseError):
        return None
    out = {e.get("name") for e in root.iter(tag) if e.get("name")}
    for inc in root.iter("include"):
        sub = _mjcf_names((model_file.parent / inc.get("file", "")).resolve(), tag, seen)
        if sub is None:
            return None
        out |= sub
    return out


def _check_mjcf_names(cfg: RobotConfig, model_file: Path, path: Path) -> None:
    """Collision pairs name geoms of the MJCF, validation bodies its bodies (URDF: checked where used)."""
    if model_file.suffix.lower() != ".xml":
        return
    geoms = _mjcf_names(model_file, "geom")
    if geoms is not None:
        geoms |= {g["name"] for g in cfg.collision.geoms}  # [[collision.geoms]] the config adds
        bodies = _mjcf_names(model_file, "body") or set()
        for g in cfg.collision.geoms + cfg.validation.geoms:
            if g["body"] not in bodies:
                raise MotioncError(f"geom '{g['name']}': body '{g['body']}' is not in the model {model_file.name}",
                                   path)
        for i, p in enumerate(cfg.collision.pairs):
            for g in (p.a, p.b):
                if g not in geoms:
                    raise MotioncError(f"'collision.pairs[{i}]': geom '{g}' is not in the model {model_file.name}",
                                       path)
    bodies = _mjcf_names(model_file, "body")
    if bodies is not None:
        for b in cfg.validation.environment_bodies:
            if b != "world" and b not in bodies:
                raise MotioncError(f"'validation.environment_bodies': body '{b}' is not in the model "
                                   f"{model_file.name}", path)


def load_robot(spec: str | Path = "ruina") -> Robot:
    """Load a robot by bundled name, folder or TOML path. Raises MotioncError on bad input."""
    cfg, cfg_file, text = read_config(spec)
    try:
        return _load(cfg, cfg_file)
    except MotioncError as exc:
        raise with_key_line(exc, cfg_file, text) from None


def commandable_range(model_file: Path, joint_names, lower: np.ndarray, upper: np.ndarray):
    """The joint range narrowed to what the joint's position servo can be commanded to (MJCF
    `ctrlrange`; `effort.command_limits`); a servo range outside the joint's range is refused."""
    from motionc.robot.effort import command_limits

    clo, chi = command_limits(model_file, joint_names)
    tol = 1e-9  # a servo range equal to the joint's (MJCF inheritrange) up to rounding leaves it as it is
    lo, hi = np.where(clo > lower + tol, clo, lower), np.where(chi < upper - tol, chi, upper)
    for i in np.flatnonzero(lo >= hi):
        raise MotioncError(f"joint '{joint_names[i]}': its position actuator's ctrlrange [{clo[i]:g}, {chi[i]:g}] "
                           f"does not overlap the joint's range [{lower[i]:g}, {upper[i]:g}]", model_file)
    return lo, hi


def _build(cfg: RobotConfig, cfg_file: Path, model_file: Path) -> tuple[pin.Model, pin.Model, dict]:
    """(full model, reduced model, derived data) of a parsed config: the model loaded, checked against
    the config and reduced. Raises MotioncError on the first check that fails."""
    import pinocchio as pin

    full = _load_model(model_file)
    _check_arms(cfg, full, cfg_file)
    active = [j for side in SIDES for j in cfg.arms[side].joints]

    # Lock every joint that is not an arm joint, at its [locked] value or its neutral value.
    q_full = _locked_configuration(cfg, full, cfg_file)
    lock_ids = [i for i in range(1, full.njoints) if full.names[i] not in active]
    model = pin.buildReducedModel(full, lock_ids, q_full) if lock_ids else full.copy()
    locked = {full.names[i]: float(q_full[full.joints[i].idx_q]) for i in lock_ids if full.joints[i].nq == 1}

    joint_names = tuple(model.names[i] for i in range(1, model.njoints))
    n = model.nq
    lower = model.lowerPositionLimit.copy()
    upper = model.upperPositionLimit.copy()
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper)) and np.all(lower < upper)):
        raise MotioncError("every arm joint needs finite position limits in the model", model_file)
    lower, upper = commandable_range(model_file, joint_names, lower, upper)
    model.lowerPositionLimit[:], model.upperPositionLimit[:] = lower, upper

    q_cal = np.zeros(n)
    for j, v in cfg.calibration.items():
        i = joint_names.index(j)
        if not lower[i] - LIMIT_TOL <= v <= upper[i] + LIMIT_TOL:
            raise MotioncError(f"'calibration.{j}': value {v:g} is outside the joint's limits "
                               f"[{lower[i]:g}, {upper[i]:g}]", cfg_file)
        q_cal[i] = v
    q_cal = np.clip(q_cal, lower, upper)  # unnamed joints (0) outside their range, and rounding
    _check_mjcf_names(cfg, model_file, cfg_file)
    data = {"joint_names": joint_names, "locked": locked, "q_full": q_full, "lower": lower, "upper": upper,
            "q_cal": q_cal}
    return full, model, data


def _load(cfg: RobotConfig, cfg_file: Path) -> Robot:
    """The robot of a parsed config: from the cache when this config and model passed every check
    before, else its model loaded, checked and reduced (`_build`), and the result cached."""
    model_file = model_path(cfg, cfg_file)
    if not _is_file(model_file):
        raise MotioncError(f"'model': robot model file not found: {str(model_file)[:200]}", cfg_file)
    if model_file.suffix.lower() not in (".urdf", ".xml"):
        raise MotioncError(f"'model': must be MJCF (.xml) or URDF (.urdf): {model_file}", cfg_file)
    key, entry = robot_cache.entry(cfg_file, model_file)
    d = robot_cache.read(entry)
    models = Models(cfg, cfg_file, model_file)
    if d is None:
        full, model, d = _build(cfg, cfg_file, model_file)
        models = Models(cfg, cfg_file, model_file, (full, model))
        robot_cache.write(entry, d)
    arms = {s: Arm(cfg.arms[s].joints, cfg.arms[s].shoulder_frame, cfg.arms[s].elbow_frame,
                   cfg.arms[s].wrist_frame) for s in SIDES}
    joint_names = d["joint_names"]
    vel, acc, jerk = (np.array([cfg.joint_limit(j, k) for j in joint_names], dtype=float)
                      for k in ("velocity", "acceleration", "jerk"))
    return Robot(
        name=cfg.name or cfg_file.parent.name,
        folder=cfg_file.parent,
        config_file=cfg_file,
        model_file=model_file,
        config=cfg,
        models=models,
        root_frame=cfg.root_frame,
        arms=arms,
        locked=d["locked"],
        q_locked_full=d["q_full"],
        joint_names=joint_names,
        limits=JointLimits(d["lower"], d["upper"], vel, acc, jerk),
        q_calibration=d["q_cal"],
        control_rate=cfg.control_rate,
        cache_key=key,
    )
