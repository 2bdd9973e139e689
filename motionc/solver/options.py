"""Solver options: formulation, QP backend, gains. Light: imports neither casadi nor pinocchio."""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import TYPE_CHECKING

from motionc.robot.config import DEFAULT_LEVELS, QP_BACKENDS, SOLVERS, TASKS, CollisionConfig, SolverConfig
from motionc.robot.config import parse_levels as parse_levels

if TYPE_CHECKING:
    from motionc.robot import Robot

__all__ = ["DEFAULT_LEVELS", "QP_BACKENDS", "SOLVERS", "TASKS", "SolverOptions", "parse_levels"]
_C, _S = CollisionConfig, SolverConfig  # the defaults live in the robot.toml schema (motionc.robot.config)


@dataclass(frozen=True)
class SolverOptions:
    solver: str = _S.solver
    qpsol: str = _S.qpsol
    gain: float = _S.gain
    iterations: int = _S.iterations
    damping: float = _S.damping
    orientation_weight: float = _S.orientation_weight  # m/rad
    elbow_weight: float = _S.elbow_weight  # wqp only: weight of the elbow task relative to the wrist task
    posture_gain: float = _S.posture_gain  # per iteration, pull of the damping term towards q_calibration
    collision: bool = _C.enabled  # self-collision avoidance, when the robot config lists collision pairs
    slack_weight: float = _S.slack_weight  # cost of the collision constraints' slack of last resort (1/m^2)
    scene: str | None = None  # a scene file (motionc.robot.scene): obstacles kept clear of, as collisions are
    posture: bool = _S.posture
    velocity_scale: float = _S.velocity_scale  # the tracker's velocity bounds: limits x this (a runtime input)
    qpsol_options: dict = field(default_factory=dict)
    # priority levels, highest first: each a tuple of task names (TASKS); qp solves level 1 only,
    # wqp weighs level t by elbow_weight**(t - 1), hqp-* keep a strict priority between levels
    levels: tuple[tuple[str, ...], ...] = _S.levels

    def __post_init__(self):
        object.__setattr__(self, "levels", parse_levels(self.levels))

    @staticmethod
    def from_robot(robot: Robot, **overrides) -> SolverOptions:
        """The robot config's [solver] (levels checked at load) and [collision] enabled, with `overrides`
        that are not None."""
        s = robot.config.solver
        cfg = {f.name: getattr(s, f.name) for f in fields(s) if f.name in SolverOptions.__dataclass_fields__}
        cfg["collision"] = robot.config.collision.enabled
        cfg.update({k: v for k, v in overrides.items() if v is not None})
        return SolverOptions(**cfg)

    def wrist_only(self) -> SolverOptions:
        """The wrist-only QP of these options (what wrist first compares against): solver "qp" on a
        level 1 of every wrist task, the other levels after it (unused by qp)."""
        wrist = tuple(t for lv in self.levels for t in lv if TASKS[t] == "wrist")
        rest = tuple(r for r in (tuple(t for t in lv if TASKS[t] != "wrist") for lv in self.levels) if r)
        return replace(self, solver="qp", levels=(wrist, *rest))

    def key(self) -> str:
        return repr(sorted((k, v) for k, v in self.__dict__.items()))

