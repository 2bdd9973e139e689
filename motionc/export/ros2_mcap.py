"""`mcap`: a ROS 2 bag (MCAP, CDR-encoded), written with the `mcap` and `mcap-ros2-support` libraries.

Readable by ROS 2 tools (`ros2 bag play`, Foxglove) without ROS installed here. Topics:
- `/joint_trajectory` (`trajectory_msgs/msg/JointTrajectory`): one message, every sample as a point
  (positions, velocities, `time_from_start`), every 1-DOF joint of the model by name;
- `/joint_states` (`sensor_msgs/msg/JointState`): one message per sample, stamped at its time;
- `/root_pose` (`geometry_msgs/msg/PoseStamped`, frame `world`): the root body's pose per sample.
Stamps count from 0 (the first sample); log times equal the stamps (ns). Schema: docs/exports.md.
Needs the optional extra `ros`: `pip install 'motionc[ros]'`.
"""

from __future__ import annotations

from typing import BinaryIO

from motionc.errors import MotioncError
from motionc.export.motion import RobotMotion

SEP = "=" * 80
TIME = "int32 sec\nuint32 nanosec\n"
HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
POINT = ("float64[] positions\nfloat64[] velocities\nfloat64[] accelerations\nfloat64[] effort\n"
         "builtin_interfaces/Duration time_from_start\n")


def _msgdef(main: str, deps: dict[str, str]) -> str:
    return main + "".join(f"{SEP}\nMSG: {name}\n{text}" for name, text in deps.items())


JOINT_TRAJECTORY = _msgdef("std_msgs/Header header\nstring[] joint_names\nJointTrajectoryPoint[] points\n", {
    "std_msgs/Header": HEADER, "builtin_interfaces/Time": TIME,
    "trajectory_msgs/JointTrajectoryPoint": POINT, "builtin_interfaces/Duration": TIME})
JOINT_STATE = _msgdef("std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
                      "float64[] effort\n", {"std_msgs/Header": HEADER, "builtin_interfaces/Time": TIME})
POSE_STAMPED = _msgdef("std_msgs/Header header\nPose pose\n", {
    "std_msgs/Header": HEADER, "builtin_interfaces/Time": TIME,
    "geometry_msgs/Pose": "Point position\nQuaternion orientation\n",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"})


def _writer():
    try:
        from mcap_ros2.writer import Writer
    except ImportError:
        raise MotioncError("the mcap format needs the optional extra 'ros': pip install 'motionc[ros]' "
                           "(mcap, mcap-ros2-support)", "--format mcap") from None
    return Writer


def _stamp(ns: int) -> dict:
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def write(f: BinaryIO, motion: RobotMotion) -> None:
    Writer = _writer()
    ns = [int(round(t * 1e9)) for t in motion.time]
    names = list(motion.joint_names)
    w = Writer(f)
    traj = w.register_msgdef("trajectory_msgs/msg/JointTrajectory", JOINT_TRAJECTORY)
    state = w.register_msgdef("sensor_msgs/msg/JointState", JOINT_STATE)
    pose = w.register_msgdef("geometry_msgs/msg/PoseStamped", POSE_STAMPED)
    points = [{"positions": motion.joint_pos[i].tolist(), "velocities": motion.joint_vel[i].tolist(),
               "accelerations": [], "effort": [], "time_from_start": _stamp(ns[i])} for i in range(motion.n)]
    w.write_message("/joint_trajectory", traj, {"header": {"stamp": _stamp(0), "frame_id": "world"},
                                                "joint_names": names, "points": points}, log_time=0, publish_time=0)
    for i in range(motion.n):
        hdr = {"stamp": _stamp(ns[i]), "frame_id": "world"}
        w.write_message("/joint_states", state, {"header": hdr, "name": names,
                                                 "position": motion.joint_pos[i].tolist(),
                                                 "velocity": motion.joint_vel[i].tolist(), "effort": []},
                        log_time=ns[i], publish_time=ns[i], sequence=i)
        p, q = motion.root_pos[i], motion.root_quat[i]
        w.write_message("/root_pose", pose, {"header": hdr, "pose": {
            "position": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])},
            "orientation": {"x": float(q[1]), "y": float(q[2]), "z": float(q[3]), "w": float(q[0])}}},
            log_time=ns[i], publish_time=ns[i], sequence=i)
    w.add_metadata("motionc", {"source": str(motion.source), "model_file": str(motion.model_file),
                               "root_body": motion.root_body, "fps": repr(motion.fps)})
    w.finish()
