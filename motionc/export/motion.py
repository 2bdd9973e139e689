"""The robot's whole configuration over time, read from a trajectory file: what every export writes.

A trajectory file holds the arm joints in `/q` and the full locked configuration in the attribute
`locked_q_full` (Pinocchio order of `model_file`). `load_motion` puts them together in the model's
joint order: the root pose (a free root joint's value, or the world pose of a fixed base's root body)
and every 1-DOF joint, locked or tracked, by name. `body_states` adds every body's world pose and
velocity by MuJoCo forward kinematics. Quaternions here are (w, x, y, z); formats that want another
order convert (docs/exports.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motionc.errors import MotioncError
from motionc.export.trajectory import Trajectory, check_trajectory, read_trajectory

TIME_TOL = 1e-9  # s: samples closer than this to an even grid count as evenly spaced


@dataclass(frozen=True)
class RobotMotion:
    """Whole-robot motion, world frame, SI units. T samples, J one-DOF joints (model order)."""

    source: Path  # the trajectory file
    model_file: Path  # MJCF/URDF the configuration belongs to
    fps: float  # Hz, samples per second (evenly spaced)
    time: np.ndarray  # (T,) s from 0
    joint_names: tuple[str, ...]  # every 1-DOF joint of the model, model order (no root joint)
    joint_pos: np.ndarray  # (T, J) rad (m for slide joints)
    joint_vel: np.ndarray  # (T, J) rad/s (m/s)
    locked: np.ndarray  # (J,) bool: held fixed by motionc (the others are the tracked arm joints)
    root_body: str  # body whose pose is the root pose
    root_joint: str | None  # the model's free root joint, None for a fixed base
    root_pos: np.ndarray  # (T, 3) m, world
    root_quat: np.ndarray  # (T, 4) (w, x, y, z), world
    root_lin_vel: np.ndarray  # (T, 3) m/s, world
    root_ang_vel: np.ndarray  # (T, 3) rad/s, world axes

    @property
    def n(self) -> int:
        return len(self.time)


@dataclass(frozen=True)
class BodyStates:
    """World pose and velocity of every body but the world (MuJoCo order), per sample."""

    names: tuple[str, ...]  # (B,)
    pos: np.ndarray  # (T, B, 3) m, body frame origin
    quat: np.ndarray  # (T, B, 4) (w, x, y, z)
    lin_vel: np.ndarray  # (T, B, 3) m/s of the body frame origin, world axes
    ang_vel: np.ndarray  # (T, B, 3) rad/s, world axes


def _need(traj: Trajectory, key: str, path: Path):
    if key.startswith("/"):
        if key[1:] not in traj.datasets:
            raise MotioncError(f"trajectory file lacks dataset {key}", path)
        return traj[key]
    if key not in traj.attrs:
        raise MotioncError(f"trajectory file lacks attribute '{key}'", path)
    return traj.attrs[key]


def _pinocchio(model_file: Path):
    from motionc.robot.model import _load_model

    return _load_model(model_file)


def mujoco_model(model_file: Path):
    """The model in MuJoCo: an MJCF, or a URDF imported (`robot.mujoco_model`: links kept as bodies)."""
    from motionc.robot.mujoco_model import mujoco_spec

    if not model_file.is_file():
        raise MotioncError("robot model file not found", model_file)
    spec, _ = mujoco_spec(model_file)  # geoms it had to leave out do not move any body
    try:
        return spec.compile()
    except Exception as exc:  # mujoco raises ValueError with a multi-line message
        msg = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise MotioncError(f"MuJoCo cannot load the model: {msg}", model_file) from None


def load_motion(path: str | Path, fps: float | None = None) -> RobotMotion:
    """The whole configuration of a trajectory file at its rate, or resampled to `fps` Hz."""
    path = Path(path)
    traj = read_trajectory(path)
    check_trajectory(traj, path, need_model=False)  # the entry check inspect and validate make
    return motion_from_trajectory(traj, path, fps)


def motion_from_trajectory(traj: Trajectory, path: Path, fps: float | None = None) -> RobotMotion:
    """As `load_motion`, for a file already read. Joint order, locked values and the root pose come
    from the Pinocchio model of `model_file` (MJCF or URDF), so no MuJoCo model is needed here."""
    import pinocchio as pin

    Q = np.asarray(_need(traj, "/q", path), dtype=float)
    T = np.asarray(_need(traj, "/time", path), dtype=float)
    names = [str(n) for n in _need(traj, "/joint_names", path)]
    model_file = Path(str(_need(traj, "model_file", path)))
    q_full = np.asarray(_need(traj, "locked_q_full", path), dtype=float)
    if Q.ndim != 2 or Q.shape != (len(T), len(names)) or len(T) < 1:
        raise MotioncError(f"/q has shape {Q.shape}, expected ({len(T)}, {len(names)})", path)
    if not (np.all(np.isfinite(Q)) and np.all(np.isfinite(T))):
        raise MotioncError("/q or /time holds non-finite values", path)
    pm = _pinocchio(model_file)
    if q_full.shape != (pm.nq,):
        raise MotioncError(f"locked_q_full has {q_full.size} values, the model {pm.nq}", path)
    jnames, jvals, root_joint = [], [], None
    for j in range(1, pm.njoints):
        jm, name = pm.joints[j], pm.names[j]
        v = q_full[jm.idx_q: jm.idx_q + jm.nq]
        if j == 1 and jm.shortname() == "JointModelFreeFlyer":
            root_joint = name
        elif jm.nv == 1 and jm.nq in (1, 2):
            jnames.append(name)
            jvals.append(float(v[0]) if jm.nq == 1 else float(np.arctan2(v[1], v[0])))  # unbounded: (cos, sin)
        else:
            raise MotioncError(f"joint '{name}' is a {jm.shortname()}: exports hold a free root joint and "
                               "1-DOF joints only", model_file)
    # root pose: a free root joint's locked value, else the world pose of the tree's fixed top body
    bodies = [f for f in pm.frames if f.type == pin.FrameType.BODY and f.parentJoint == (1 if root_joint else 0)]
    root_body = bodies[0].name if bodies else pm.frames[0].name
    if root_joint is not None:
        v = q_full[pm.joints[1].idx_q:][:7]
        p0, q0 = v[:3].copy(), np.array([v[6], v[3], v[4], v[5]])  # Pinocchio (x, y, z, w) -> (w, x, y, z)
    else:
        data = pm.createData()
        pin.framesForwardKinematics(pm, data, q_full)
        M = data.oMf[pm.getFrameId(root_body)] if bodies else pin.SE3.Identity()
        qc = pin.Quaternion(M.rotation).coeffs()  # (x, y, z, w)
        p0, q0 = M.translation.copy(), np.array([qc[3], qc[0], qc[1], qc[2]])
    missing = [n for n in names if n not in jnames]
    if missing:
        raise MotioncError(f"joints of /joint_names are not 1-DOF joints of the model: {', '.join(missing)}", path)
    col = [jnames.index(n) for n in names]
    rate, Tn = _rate(T, fps, path)
    Qd = traj.datasets.get("qd")
    Qn, Qdn = _resample(T, Q, None if Qd is None else np.asarray(Qd, dtype=float), Tn)
    pos = np.tile(np.array(jvals), (len(Tn), 1))
    vel = np.zeros_like(pos)
    pos[:, col], vel[:, col] = Qn, Qdn
    locked = np.ones(len(jnames), dtype=bool)
    locked[col] = False
    z = np.zeros((len(Tn), 3))
    return RobotMotion(path, model_file, rate, Tn, tuple(jnames), pos, vel, locked, root_body, root_joint,
                       np.tile(p0, (len(Tn), 1)), np.tile(q0 / np.linalg.norm(q0), (len(Tn), 1)), z, z.copy())


def _rate(T: np.ndarray, fps: float | None, path: Path) -> tuple[float, np.ndarray]:
    """(rate, sample times from 0): the file's own if evenly spaced, else `fps` is needed."""
    if fps is not None:
        if not (np.isfinite(fps) and fps > 0):
            raise MotioncError(f"must be a positive number of Hz, got {fps}", "--fps")
        n = int(np.floor((T[-1] - T[0]) * fps + 1e-9)) + 1
        return float(fps), np.arange(n) / fps
    if len(T) < 2:
        return 1.0, T - T[0]
    dt = np.diff(T)
    rate = (len(T) - 1) / (T[-1] - T[0])
    if dt.min() <= 0 or np.abs(T - T[0] - np.arange(len(T)) / rate).max() > TIME_TOL:
        raise MotioncError("/time is not evenly spaced; pass --fps to resample", path)
    return float(rate), T - T[0]


def _resample(T, Q, Qd, Tn) -> tuple[np.ndarray, np.ndarray]:
    """Q at times Tn (relative to T[0]): the samples themselves on the file's grid, else cubic
    Hermite through (Q, Qd) when the file has velocities, linear otherwise. Returns (Q, Qd)."""
    t = T - T[0]
    if Qd is None:
        Qd = np.gradient(Q, t, axis=0) if len(t) > 1 else np.zeros_like(Q)
    if len(Tn) == len(t) and np.array_equal(Tn, t):
        return Q.copy(), Qd.copy()
    if len(t) < 2:
        return np.repeat(Q[:1], len(Tn), 0), np.zeros((len(Tn), Q.shape[1]))
    k = np.clip(np.searchsorted(t, Tn, side="right") - 1, 0, len(t) - 2)
    h = (t[k + 1] - t[k])[:, None]
    s = np.clip((Tn[:, None] - t[k, None]) / h, 0.0, 1.0)
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    q = h00 * Q[k] + h10 * h * Qd[k] + h01 * Q[k + 1] + h11 * h * Qd[k + 1]
    dh00, dh10, dh01, dh11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
    qd = (dh00 * Q[k] + dh01 * Q[k + 1]) / h + dh10 * Qd[k] + dh11 * Qd[k + 1]
    return q, qd


def qpos(mm, motion: RobotMotion, i: int) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo (qpos, qvel) of sample i."""
    import mujoco

    qp, qv = mm.qpos0.copy(), np.zeros(mm.nv)
    for name, p, v in zip(motion.joint_names, motion.joint_pos[i], motion.joint_vel[i], strict=True):
        j = mujoco.mj_name2id(mm, mujoco.mjtObj.mjOBJ_JOINT, name)
        qp[mm.jnt_qposadr[j]], qv[mm.jnt_dofadr[j]] = p, v
    if motion.root_joint is not None:
        j = mujoco.mj_name2id(mm, mujoco.mjtObj.mjOBJ_JOINT, motion.root_joint)
        a, b = mm.jnt_qposadr[j], mm.jnt_dofadr[j]
        qp[a:a + 3], qp[a + 3:a + 7] = motion.root_pos[i], motion.root_quat[i]
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, motion.root_quat[i])
        qv[b:b + 3], qv[b + 3:b + 6] = motion.root_lin_vel[i], R.reshape(3, 3).T @ motion.root_ang_vel[i]
    return qp, qv


def body_states(motion: RobotMotion) -> BodyStates:
    """Every body's world pose and velocity, by MuJoCo forward kinematics of each sample."""
    import mujoco

    mm = mujoco_model(motion.model_file)
    d = mujoco.MjData(mm)
    B = mm.nbody - 1
    pos, quat = np.empty((motion.n, B, 3)), np.empty((motion.n, B, 4))
    lin, ang = np.empty((motion.n, B, 3)), np.empty((motion.n, B, 3))
    res = np.zeros(6)
    for i in range(motion.n):
        d.qpos[:], d.qvel[:] = qpos(mm, motion, i)
        mujoco.mj_kinematics(mm, d)
        mujoco.mj_comPos(mm, d)
        mujoco.mj_comVel(mm, d)
        pos[i], quat[i] = d.xpos[1:], d.xquat[1:]
        for b in range(1, mm.nbody):
            mujoco.mj_objectVelocity(mm, d, mujoco.mjtObj.mjOBJ_XBODY, b, res, 0)  # body frame, not COM
            ang[i, b - 1], lin[i, b - 1] = res[:3], res[3:]
    names = tuple(mujoco.mj_id2name(mm, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}" for b in range(1, mm.nbody))
    return BodyStates(names, pos, quat, lin, ang)
