"""Short name for `motionc.sources.bvh` (the BVH reader and skeleton FK): `import motionc.bvh` loads
numpy and the reader only - no casadi, pinocchio or mujoco."""

from motionc.sources.bvh import *  # noqa: F403
from motionc.sources.bvh import Clip, GlobalPoses, Skeleton, forward_kinematics, read_bvh, rest_positions

__all__ = ["Clip", "GlobalPoses", "Skeleton", "forward_kinematics", "read_bvh", "rest_positions"]
