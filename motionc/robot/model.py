"""A robot is a folder: a model file (MJCF or URDF) plus `robot.toml`. Nothing robot-specific in code.

`load_robot(spec)` accepts a bundled robot's name (`ruina`), a folder holding `robot.toml`, or a path
to a TOML file. The Pinocchio model is reduced to the arms' joints: every other joint is locked at
the value in `[locked]` (or its neutral value), as the paper locks the hip and waist.
"""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
import tomllib
from contextlib import contextmanager
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path

import numpy as np
import pinocchio as pin

from motionc.errors import MotioncError
from motionc.layout import SIDES

# bundled robots ship inside the package (package data), found through importlib.resources
MODELS_DIR = Path(str(files("motionc.robot").joinpath("bundled")))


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


@dataclass
class Robot:
    """A loaded robot: config, full and reduced Pinocchio models, limits, calibration pose."""

    name: str
    folder: Path
    config_file: Path
    model_file: Path
    config: dict
    full_model: pin.Model  # every joint
    model: pin.Model  # reduced: only the arms' joints are free
    root_frame: str
    arms: dict[str, Arm]
    locked: dict[str, float]  # joint name -> value (rad) for 1-DOF joints; full config below
    q_locked_full: np.ndarray  # (full nq,) the configuration used to lock joints
    joint_names: tuple[str, ...]  # active joints, order of the reduced model's q
    limits: JointLimits
    q_calibration: np.ndarray  # (n,) rad
    control_rate: float  # Hz
    solver: dict = field(default_factory=dict)
    workspace: dict = field(default_factory=dict)

    @property
    def nq(self) -> int:
        return self.model.nq

    def arm_indices(self, side: str) -> np.ndarray:
        """Indices into q of one arm's joints."""
        return np.array([self.joint_names.index(j) for j in self.arms[side].joints])

    def fingerprint(self) -> str:
        """sha256 over the model file bytes and the config bytes (cache key material)."""
        h = hashlib.sha256()
        h.update(self.model_file.read_bytes())
        h.update(self.config_file.read_bytes())
        return h.hexdigest()


def bundled_robots() -> list[str]:
    """Names of the robots shipped in `models/`."""
    if not MODELS_DIR.is_dir():
        return []
    return sorted(p.name for p in MODELS_DIR.iterdir() if (p / "robot.toml").is_file())


def _resolve_config(spec: str | Path) -> Path:
    p = Path(spec)
    if p.suffix == ".toml":
        if not p.is_file():
            raise MotioncError("robot config not found", p)
        return p.resolve()
    if p.is_dir():
        cfg = p / "robot.toml"
        if not cfg.is_file():
            raise MotioncError("robot folder has no robot.toml", p)
        return cfg.resolve()
    if (MODELS_DIR / str(spec) / "robot.toml").is_file():
        return (MODELS_DIR / str(spec) / "robot.toml").resolve()
    known = ", ".join(bundled_robots()) or "none"
    raise MotioncError(f"unknown robot (bundled robots: {known}; or give a folder or a .toml)", spec)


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


def _need(cfg: dict, key: str, where: Path):
    if key not in cfg:
        raise MotioncError(f"missing key '{key}'", where)
    return cfg[key]


def load_robot(spec: str | Path = "ruina") -> Robot:
    """Load a robot by bundled name, folder or TOML path. Raises MotioncError on bad input."""
    cfg_file = _resolve_config(spec)
    try:
        cfg = tomllib.loads(cfg_file.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise MotioncError(f"malformed TOML: {exc}", cfg_file) from None
    model_file = Path(os.path.expandvars(str(_need(cfg, "model", cfg_file))))
    model_file = (cfg_file.parent / model_file).resolve()  # an absolute model path stays as it is
    full = _load_model(model_file)

    arms: dict[str, Arm] = {}
    arms_cfg = _need(cfg, "arms", cfg_file)
    for side in SIDES:
        a = arms_cfg.get(side)
        if a is None:
            raise MotioncError(f"missing [arms.{side}]", cfg_file)
        arms[side] = Arm(
            joints=tuple(_need(a, "joints", cfg_file)),
            shoulder_frame=_need(a, "shoulder_frame", cfg_file),
            elbow_frame=_need(a, "elbow_frame", cfg_file),
            wrist_frame=_need(a, "wrist_frame", cfg_file),
        )
    active = [j for side in SIDES for j in arms[side].joints]
    names = list(full.names)
    for j in active:
        if j not in names:
            raise MotioncError(f"arm joint '{j}' is not in the model", cfg_file)
        if full.joints[full.getJointId(j)].nv != 1:
            raise MotioncError(f"arm joint '{j}' must have one degree of freedom", cfg_file)

    # Lock every joint that is not an arm joint, at its [locked] value or its neutral value.
    locked_cfg = dict(cfg.get("locked", {}))
    q_full = pin.neutral(full)
    for jname, val in locked_cfg.items():
        if jname not in names:
            raise MotioncError(f"locked joint '{jname}' is not in the model", cfg_file)
        jm = full.joints[full.getJointId(jname)]
        vals = np.atleast_1d(np.asarray(val, dtype=float))
        if vals.size != jm.nq:
            raise MotioncError(f"locked joint '{jname}' needs {jm.nq} values", cfg_file)
        q_full[jm.idx_q : jm.idx_q + jm.nq] = vals
    lock_ids = [i for i in range(1, full.njoints) if full.names[i] not in active]
    model = pin.buildReducedModel(full, lock_ids, q_full) if lock_ids else full.copy()
    locked = {full.names[i]: float(q_full[full.joints[i].idx_q]) for i in lock_ids if full.joints[i].nq == 1}

    joint_names = tuple(model.names[i] for i in range(1, model.njoints))
    for frame in [cfg.get("root_frame")] + [getattr(arms[s], f) for s in SIDES
                                             for f in ("shoulder_frame", "elbow_frame", "wrist_frame")]:
        if frame is None or not model.existFrame(frame):
            raise MotioncError(f"frame '{frame}' is not in the model", cfg_file)

    n = model.nq
    lim_cfg = cfg.get("limits", {})
    default = lim_cfg.get("default", {})
    vel, acc, jerk = np.zeros(n), np.zeros(n), np.zeros(n)
    for i, j in enumerate(joint_names):
        entry = {**default, **lim_cfg.get(j, {})}
        for arr, key in ((vel, "velocity"), (acc, "acceleration"), (jerk, "jerk")):
            if key not in entry:
                raise MotioncError(f"no {key} limit for joint '{j}' (set [limits.default])", cfg_file)
            arr[i] = float(entry[key])
    if np.any(vel <= 0) or np.any(acc <= 0) or np.any(jerk <= 0):
        raise MotioncError("velocity, acceleration and jerk limits must be positive", cfg_file)
    lower = model.lowerPositionLimit.copy()
    upper = model.upperPositionLimit.copy()
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper)) and np.all(lower < upper)):
        raise MotioncError("every arm joint needs finite position limits in the model", model_file)

    q_cal = np.zeros(n)
    for j, v in cfg.get("calibration", {}).items():
        if j not in joint_names:
            raise MotioncError(f"calibration joint '{j}' is not an arm joint", cfg_file)
        q_cal[joint_names.index(j)] = float(v)
    q_cal = np.clip(q_cal, lower, upper)

    return Robot(
        name=str(cfg.get("name", cfg_file.parent.name)),
        folder=cfg_file.parent,
        config_file=cfg_file,
        model_file=model_file,
        config=cfg,
        full_model=full,
        model=model,
        root_frame=cfg["root_frame"],
        arms=arms,
        locked=locked,
        q_locked_full=q_full,
        joint_names=joint_names,
        limits=JointLimits(lower, upper, vel, acc, jerk),
        q_calibration=q_cal,
        control_rate=float(cfg.get("control_rate", 500.0)),
        solver=dict(cfg.get("solver", {})),
        workspace=dict(cfg.get("workspace", {})),
    )
