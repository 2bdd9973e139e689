"""The robot: its config (`robot.toml`), models (Pinocchio), symbolic kinematics, collision geometry
and scene. `load_robot(spec)` is the entry point; bundled robots live in `bundled/` (package data).
`motionc.robot.config` (the typed schema of robot.toml) is light: this package loads Pinocchio only
when `load_robot` and the model types are first used."""

from motionc.layout import SIDES

__all__ = ["SIDES", "Arm", "JointLimits", "Robot", "bundled_robots", "load_robot"]
_MODEL = {"Arm", "JointLimits", "Robot", "load_robot"}


def __getattr__(name: str):
    if name == "bundled_robots":
        from motionc.robot.registry import bundled_robots

        return bundled_robots
    if name in _MODEL:
        from motionc.robot import model

        return getattr(model, name)
    raise AttributeError(f"module 'motionc.robot' has no attribute '{name}'")
