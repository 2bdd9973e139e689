"""Solver options: formulation, QP backend, gains. Light: imports neither casadi nor pinocchio."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from motionc.robot import Robot

SOLVERS = ("qp", "wqp", "hqp-original", "hqp-nullspace")
QP_BACKENDS = ("daqp", "qrqp")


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

    @staticmethod
    def from_robot(robot: Robot, **overrides) -> SolverOptions:
        cfg = {k: v for k, v in robot.solver.items() if k in SolverOptions.__dataclass_fields__}
        cfg.setdefault("collision", bool(robot.config.get("collision", {}).get("enabled", False)))
        cfg.update({k: v for k, v in overrides.items() if v is not None})
        return SolverOptions(**cfg)

    def key(self) -> str:
        return repr(sorted((k, v) for k, v in self.__dict__.items()))

