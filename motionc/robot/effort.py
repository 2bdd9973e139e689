"""Joint force limits (N m for hinges, N for slides) from whatever the robot's files state.

Sources, combined per joint by taking the tightest bound of each sign:
- MJCF actuator `forcerange` (with `forcelimited`), times the joint transmission's gear;
- MJCF joint `actuatorfrcrange` (with `actuatorfrclimited`);
- URDF `<limit effort=...>` (symmetric);
- the robot config: `[limits.<joint>] effort` or `[limits.default] effort` (symmetric).
A joint none of them limits gets (-inf, inf); `sources` names what was found, per joint.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class EffortLimits:
    lower: np.ndarray  # (n,) most negative force the joint can get
    upper: np.ndarray  # (n,)
    sources: list[list[str]]  # per joint: "actuator forcerange", "joint actuatorfrcrange", "URDF effort", "config"

    @property
    def limited(self) -> np.ndarray:
        return np.isfinite(self.lower) & np.isfinite(self.upper)


def _mjcf(model_file: Path, names: list[str], lo, hi, src) -> None:
    import mujoco as mj

    m = mj.MjModel.from_xml_path(str(model_file))
    for i, n in enumerate(names):
        j = mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, n)
        if j < 0:
            continue
        if m.jnt_actfrclimited[j]:
            lo[i], hi[i] = max(lo[i], m.jnt_actfrcrange[j][0]), min(hi[i], m.jnt_actfrcrange[j][1])
            src[i].append("joint actuatorfrcrange")
        for a in range(m.nu):
            if m.actuator_trntype[a] != mj.mjtTrn.mjTRN_JOINT or m.actuator_trnid[a][0] != j:
                continue
            if m.actuator_forcelimited[a]:
                g = float(m.actuator_gear[a][0])
                r = np.sort(np.array(m.actuator_forcerange[a]) * g)
                lo[i], hi[i] = max(lo[i], r[0]), min(hi[i], r[1])
                src[i].append("actuator forcerange")


def _urdf(model_file: Path, names: list[str], lo, hi, src) -> None:
    root = ET.parse(model_file).getroot()
    eff = {}
    for j in root.iter("joint"):
        lim = j.find("limit")
        if lim is not None and lim.get("effort") is not None and float(lim.get("effort")) > 0:
            eff[j.get("name")] = float(lim.get("effort"))
    for i, n in enumerate(names):
        if n in eff:
            lo[i], hi[i] = max(lo[i], -eff[n]), min(hi[i], eff[n])
            src[i].append("URDF effort")


def effort_limits(model_file: Path, joint_names, config=None) -> EffortLimits:
    """The force limits of `joint_names` from the model file (MJCF or URDF) and the robot config
    (`motionc.robot.config.RobotConfig`: `[limits.<joint>] effort`, else `[limits.default] effort`)."""
    names = [str(n) for n in joint_names]
    n = len(names)
    lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
    src: list[list[str]] = [[] for _ in range(n)]
    if Path(model_file).suffix.lower() == ".xml":
        _mjcf(Path(model_file), names, lo, hi, src)
    else:
        _urdf(Path(model_file), names, lo, hi, src)
    lim = config.limits if config is not None else {}
    for i, j in enumerate(names):
        e = next((x.effort for x in (lim.get(j), lim.get("default")) if x is not None and x.effort is not None),
                 None)
        if e is not None:
            lo[i], hi[i] = max(lo[i], -float(e)), min(hi[i], float(e))
            src[i].append("config")
    return EffortLimits(lo, hi, src)


@dataclass(frozen=True)
class Dynamics:
    """Inverse dynamics of the robot's driven joints (locked joints and base held as `Robot` locks
    them) and their force limits: what the time parametrisation keeps within and `/tau` reports."""

    limits: EffortLimits
    inverse: object  # (q, qd, qdd) each (M, n) -> (M, n) joint forces, N m

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """(M, n) forces holding q at rest."""
        z = np.zeros_like(q)
        return self.inverse(q, z, z)


def robot_dynamics(robot) -> Dynamics:
    """Pinocchio RNEA on the reduced model (armature included), plus the model's viscous joint damping
    (`damping * qd`, a force the actuator must overcome); Coulomb friction is not included."""
    import pinocchio as pin

    model = robot.model
    data = model.createData()
    damping = np.asarray(model.damping, dtype=float).copy()

    # batches go to Pinocchio's own loop (one thread: the corpus runs one process per core); the
    # same RNEA, bit for bit, without a Python call per sample
    pool = pin.ModelPool(model, 1) if hasattr(pin, "rneaInParallel") else None

    def inverse(Q, Qd, Qdd):
        Q, Qd, Qdd = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (Q, Qd, Qdd))
        if pool is not None and len(Q) > 1:
            tau = np.empty((model.nv, len(Q)), order="F")
            pin.rneaInParallel(1, pool, *(np.asfortranarray(x.T) for x in (Q, Qd, Qdd)), tau)
            out = tau.T
        else:
            out = np.empty_like(Q)
            for i in range(len(Q)):
                out[i] = pin.rnea(model, data, Q[i], Qd[i], Qdd[i])
        return out + damping * Qd

    return Dynamics(effort_limits(robot.model_file, robot.joint_names, robot.config), inverse)
