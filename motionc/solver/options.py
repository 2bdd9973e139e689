"""Solver options: formulation, QP backend, gains. Light: imports neither casadi nor pinocchio."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

from motionc.errors import MotioncError

if TYPE_CHECKING:
    from motionc.robot import Robot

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
            if t not in TASKS:
                raise ValueError(f"unknown task {t!r} in level {i + 1} (tasks: {', '.join(TASKS)})")
            if t in seen:
                raise ValueError(f"task {t!r} is in more than one level")
            seen.add(t)
        out.append(tuple(lv))
    if not any(TASKS[t] == "wrist" for t in out[0]):
        raise ValueError("level 1 must hold a wrist task (wrist_position or wrist_orientation)")
    return tuple(out)


@dataclass(frozen=True)
class SolverOptions:
    solver: str = "hqp-nullspace"
    qpsol: str = "daqp"
    gain: float = 1.0
    iterations: int = 2
    damping: float = 1e-6
    orientation_weight: float = 0.3  # m/rad
    elbow_weight: float = 0.3  # wqp only: weight of the elbow task relative to the wrist task
    posture_gain: float = 0.0  # per iteration, pull of the damping term towards q_calibration
    collision: bool = True  # self-collision avoidance, when the robot config lists collision pairs
    slack_weight: float = 1e4  # cost of the collision constraints' slack of last resort (1/m^2)
    scene: str | None = None  # a scene file (motionc.robot.scene): obstacles kept clear of, as collisions are
    posture: bool = False
    qpsol_options: dict = field(default_factory=dict)
    # priority levels, highest first: each a tuple of task names (TASKS); qp solves level 1 only,
    # wqp weighs level t by elbow_weight**(t - 1), hqp-* keep a strict priority between levels
    levels: tuple[tuple[str, ...], ...] = DEFAULT_LEVELS

    def __post_init__(self):
        object.__setattr__(self, "levels", parse_levels(self.levels))

    @staticmethod
    def from_robot(robot: Robot, **overrides) -> SolverOptions:
        cfg = {k: v for k, v in robot.solver.items() if k in SolverOptions.__dataclass_fields__}
        cfg.setdefault("collision", bool(robot.config.get("collision", {}).get("enabled", False)))
        cfg.update({k: v for k, v in overrides.items() if v is not None})
        if "levels" in cfg and "levels" not in overrides:
            try:
                cfg["levels"] = parse_levels(cfg["levels"])
            except ValueError as e:
                raise MotioncError(f"[solver] levels: {e}", robot.config_file) from None
        return SolverOptions(**cfg)

    def wrist_only(self) -> SolverOptions:
        """The wrist-only QP of these options (what wrist first compares against): solver "qp" on a
        level 1 of every wrist task, the other levels after it (unused by qp)."""
        wrist = tuple(t for lv in self.levels for t in lv if TASKS[t] == "wrist")
        rest = tuple(r for r in (tuple(t for t in lv if TASKS[t] != "wrist") for lv in self.levels) if r)
        return replace(self, solver="qp", levels=(wrist, *rest))

    def key(self) -> str:
        return repr(sorted((k, v) for k, v in self.__dict__.items()))

