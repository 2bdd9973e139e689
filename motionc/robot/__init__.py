"""The robot: its config (`robot.toml`), models (Pinocchio), symbolic kinematics, collision geometry
and scene. `load_robot(spec)` is the entry point; bundled robots live in `bundled/` (package data)."""

from motionc.layout import SIDES
from motionc.robot.model import Arm, JointLimits, Robot, bundled_robots, load_robot

__all__ = ["SIDES", "Arm", "JointLimits", "Robot", "bundled_robots", "load_robot"]
