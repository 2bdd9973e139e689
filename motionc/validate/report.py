"""Validation by playback in MuJoCo: kinematic and dynamic replay, pass/fail checks, a report folder.

`validate(path, out_dir)` loads the robot's MJCF (the same file the kinematics came from) and:
- kinematic replay: joint positions set, `mj_kinematics`; wrist and elbow poses against the file's
  targets, for the IK solution (`/ik/q`) and for the final trajectory (`/q` at each frame's time);
  self-collision and environment collision over every sample of `/q` (MuJoCo's own contact filter:
  parent-child pairs excluded, plus the model's `<exclude>` pairs);
- dynamic replay: the model's position actuators track `/q` (`mj_step` at the model's timestep, base
  fixed): joint tracking error, task error, actuator saturation; `mj_inverse` gives the joint forces
  the trajectory needs, checked against the actuators' force ranges.
Thresholds come from `[validation]` of the robot config. Writes `summary.json`, PNG plots, an MP4 and a
contact sheet (`video.py`).
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from motionc import fsio, so3
from motionc.bounds import MAX_VIDEO_FPS, check_range
from motionc.errors import MotioncError
from motionc.export.trajectory import check_trajectory, read_trajectory
from motionc.robot import SIDES, load_robot
from motionc.robot.config import ValidationConfig
from motionc.robot.scene import load_scene

if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
    os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported: offscreen rendering



@dataclass
class Check:
    name: str
    passed: bool
    value: float
    threshold: float
    detail: str


def _body_pose(d, bid):
    return d.xpos[bid].copy(), d.xmat[bid].reshape(3, 3).copy()


class Playback:
    """A robot's MuJoCo model with the file's joint order and locked joints."""

    def __init__(self, traj, scene: str | Path | None = None):
        """`scene`: a scene file whose obstacles are added to the world (environment) for the checks;
        default: the one the file was compiled with, if any."""
        import mujoco

        self.mj = mujoco
        a = traj.attrs
        robot = load_robot(a["robot_config"]) if Path(str(a.get("robot_config", ""))).is_file() else None
        model_file = Path(a["model_file"])
        if model_file.suffix.lower() != ".xml":
            raise MotioncError("validation needs an MJCF model (this robot's model is URDF)", model_file)
        if not model_file.is_file():
            raise MotioncError("robot model file not found", model_file)
        scene = scene or (a.get("scene") or None)
        self.scene = load_scene(scene) if scene else None
        self.m = mujoco.MjModel.from_xml_path(str(model_file))
        self.q_base = self.m.qpos0.copy()
        for jn, val in (a.get("locked_joints") or {}).items():
            j = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, jn)
            if j >= 0 and self.m.jnt_type[j] in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
                self.q_base[self.m.jnt_qposadr[j]] = val
        if self.scene is not None:  # world geoms only: the joints and q_base stay as they are
            self.m = self._with_scene(model_file, a["root_frame"])
        self.d = mujoco.MjData(self.m)
        self.robot = robot
        self.cfg = asdict(robot.config.validation if robot else ValidationConfig())  # [validation], typed
        names = [str(n) for n in traj["joint_names"]]
        jid = [mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names]
        if min(jid) < 0:
            raise MotioncError("the model lacks joints named in the file", model_file)
        self.qadr = np.array([self.m.jnt_qposadr[j] for j in jid])
        self.dadr = np.array([self.m.jnt_dofadr[j] for j in jid])
        self.lower = np.array([self.m.jnt_range[j][0] for j in jid])
        self.upper = np.array([self.m.jnt_range[j][1] for j in jid])
        self.body = {k: mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_BODY, a[k]) for k in
                     [f"{s}_{f}_frame" for s in SIDES for f in ("wrist", "elbow")]}
        self.body["root"] = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_BODY, a["root_frame"])
        if min(self.body.values()) < 0:
            raise MotioncError("frames of the file are not bodies of the MJCF model", model_file)
        env = set(self.cfg["environment_bodies"])
        self.env_body = np.array([mujoco.mj_id2name(self.m, mujoco.mjtObj.mjOBJ_BODY, b) in env or b == 0
                                  for b in range(self.m.nbody)])

    def _with_scene(self, model_file: Path, root_frame: str) -> object:
        """The model with the scene's obstacles as world geoms (environment: they collide with the
        robot's geoms as the floor does), placed by the root frame's pose in the locked configuration."""
        mj = self.mj
        d = mj.MjData(self.m)
        d.qpos[:] = self.q_base
        mj.mj_kinematics(self.m, d)
        root = mj.mj_name2id(self.m, mj.mjtObj.mjOBJ_BODY, root_frame)
        p0, R0 = _body_pose(d, root)
        spec = mj.MjSpec.from_file(str(model_file))
        env = [g for g in range(self.m.ngeom) if self.m.geom_bodyid[g] == 0]
        contype = int(self.m.geom_contype[env[0]]) if env else 1
        conaffinity = int(self.m.geom_conaffinity[env[0]]) if env else 1
        for o in self.scene.obstacles:
            a, b = p0 + R0 @ o.a, p0 + R0 @ o.b
            g = spec.worldbody.add_geom()
            g.name = f"scene:{o.name}"
            g.contype, g.conaffinity = contype, conaffinity
            g.rgba = [0.85, 0.45, 0.2, 0.6]
            if np.allclose(a, b):
                g.type = mj.mjtGeom.mjGEOM_SPHERE
                g.size = [o.radius, 0, 0]
                g.pos = a
            else:
                g.type = mj.mjtGeom.mjGEOM_CAPSULE
                g.size = [o.radius, 0, 0]
                g.fromto = np.concatenate([a, b])
        return spec.compile()

    def set(self, q):
        self.d.qpos[:] = self.q_base
        self.d.qpos[self.qadr] = q

    def poses(self, Q) -> dict:
        """Root-frame wrist/elbow poses for each row of Q (kinematics only)."""
        mj, m, d = self.mj, self.m, self.d
        out = {f"{s}_{k}": [] for s in SIDES for k in ("wrist_pos", "wrist_rot", "elbow_pos")}
        for q in Q:
            self.set(q)
            mj.mj_kinematics(m, d)
            self._collect(out)
        return {k: np.array(v) for k, v in out.items()}

    def _collect(self, out):
        pr, Rr = _body_pose(self.d, self.body["root"])
        for s in SIDES:
            pw, Rw = _body_pose(self.d, self.body[f"{s}_wrist_frame"])
            pe, _ = _body_pose(self.d, self.body[f"{s}_elbow_frame"])
            out[f"{s}_wrist_pos"].append(Rr.T @ (pw - pr))
            out[f"{s}_wrist_rot"].append(Rr.T @ Rw)
            out[f"{s}_elbow_pos"].append(Rr.T @ (pe - pr))

    def contacts(self, Q, tol):
        """Deepest penetration per geom pair over the samples; self and environment pairs apart."""
        mj, m, d = self.mj, self.m, self.d
        pairs: dict = {}
        for i, q in enumerate(Q):
            self.set(q)
            mj.mj_forward(m, d)
            for c in d.contact[: d.ncon]:
                if c.dist >= -tol:
                    continue
                g1, g2 = int(c.geom1), int(c.geom2)
                b1, b2 = int(m.geom_bodyid[g1]), int(m.geom_bodyid[g2])
                kind = "environment" if (self.env_body[b1] or self.env_body[b2]) else "self"
                key = (kind, mj.mj_id2name(m, mj.mjtObj.mjOBJ_GEOM, g1), mj.mj_id2name(m, mj.mjtObj.mjOBJ_GEOM, g2))
                e = pairs.setdefault(key, {"frames": 0, "first_sample": i, "deepest_m": 0.0})
                e["frames"] += 1
                e["deepest_m"] = max(e["deepest_m"], -float(c.dist))
        return pairs


def _errors(ach: dict, tgt: dict, idx=None) -> dict:
    e = {}
    for s in SIDES:
        sl = slice(None) if idx is None else idx
        e[f"{s}_wrist_pos"] = np.linalg.norm(ach[f"{s}_wrist_pos"] - tgt[f"targets/{s}_wrist_pos"][sl], axis=1)
        e[f"{s}_wrist_rot"] = so3.angle_between(ach[f"{s}_wrist_rot"], tgt[f"targets/{s}_wrist_rot"][sl])
        e[f"{s}_elbow_pos"] = np.linalg.norm(ach[f"{s}_elbow_pos"] - tgt[f"targets/{s}_elbow_pos"][sl], axis=1)
    return e


def _stats(e: dict) -> dict:
    out = {}
    for k, v in e.items():
        out[k] = {"mean": float(v.mean()), "p99": float(np.percentile(v, 99)), "max": float(v.max())}
    return out


# a folder holding only these is a report: the next report may replace it
_is_report = fsio.only_files("summary.json", "joints.png", "tasks.png", "video.mp4", "contact_sheet.png")


def validate(path: str | Path, out_dir: str | Path | None = None, video: bool = True, fps: float = 30.0,
             progress=None, scene: str | Path | None = None, allow_model_change: bool = False,
             on_warning=None) -> dict:
    """Validate a trajectory file; returns the summary (also written to out_dir/summary.json).
    `scene`: check against this scene's obstacles too [default: the file's scene, if any]. The file is
    checked first (`check_trajectory`): a changed model is refused unless `allow_model_change` (then
    `on_warning(line)`, default stderr). The report folder is renamed into place (`fsio.atomic_folder`)."""
    path = Path(path)
    check_range(fps, "--fps", 0.0, MAX_VIDEO_FPS, " fps")
    traj = read_trajectory(path)
    for w in (warnings := check_trajectory(traj, path, allow_model_change)):
        (on_warning or (lambda m: print(f"motionc: warning: {m}", file=sys.stderr)))(w)
    a = traj.attrs
    inputs = [p for p in (path, a.get("model_file"), a.get("robot_config"), scene or a.get("scene")) if p]
    if scene or a.get("scene"):  # the file may name any path: not a device, not a huge file
        fsio.check_input(scene or a.get("scene"), "scene")
    if out_dir is not None:  # refused before the work, and again when the report is put in place
        fsio.check_replaceable(out_dir, _is_report, inputs, "report folder", " (with files that are not a report)")
    pb = Playback(traj, scene)
    mj, m, d, cfg = pb.mj, pb.m, pb.d, pb.cfg
    Q = traj["q"]
    T = traj["time"]
    tgt = {k: v for k, v in traj.datasets.items() if k.startswith("targets/")}
    N = traj["ik/q"].shape[0]
    # -- kinematic replay
    ach_ik = pb.poses(traj["ik/q"])
    err_ik = _errors(ach_ik, tgt)
    t_frames = traj.datasets.get("ik/time_in_output", traj["ik/time"])
    rate = (len(T) - 1) / (T[-1] - T[0]) if len(T) > 1 else 1.0
    idx = np.clip(np.round((t_frames - T[0]) * rate).astype(int), 0, len(T) - 1)
    ach_tr = pb.poses(Q[idx])
    err_tr = _errors(ach_tr, tgt)
    checks: list[Check] = []
    viol = float(max(0.0, (pb.lower - Q).max(), (Q - pb.upper).max()))
    worst = int(np.argmax(np.maximum(pb.lower - Q, Q - pb.upper).max(axis=0)))
    checks.append(Check("joint_limits", viol <= cfg["joint_limit_tolerance"], viol, cfg["joint_limit_tolerance"],
                        f"largest excursion {viol:.3g} rad (joint {traj['joint_names'][worst]})"))
    pairs = pb.contacts(Q, cfg["penetration_tolerance"])
    for kind in ("self", "environment"):
        ps = {f"{g1}/{g2}": v for (k, g1, g2), v in pairs.items() if k == kind}
        deep = max((v["deepest_m"] for v in ps.values()), default=0.0)
        detail = ", ".join(f"{p} ({v['frames']} samples, {v['deepest_m'] * 1e3:.1f} mm)" for p, v in
                           sorted(ps.items(), key=lambda x: -x[1]["deepest_m"])[:4]) or "none"
        checks.append(Check(f"{kind}_collision", not ps, deep, cfg["penetration_tolerance"], detail))
    w_tr = np.percentile(np.concatenate([err_tr[f"{s}_wrist_pos"] for s in SIDES]), 99)
    w_ik = np.percentile(np.concatenate([err_ik[f"{s}_wrist_pos"] for s in SIDES]), 99)
    checks.append(Check("task_error", float(w_tr) <= cfg["max_task_error"], float(w_tr), cfg["max_task_error"],
                        f"wrist position error of the final trajectory, 99th percentile {w_tr * 1e3:.1f} mm "
                        f"(IK solution: {w_ik * 1e3:.2f} mm)"))
    # -- dynamics: required forces (mj_inverse) against the actuators' force ranges
    dt_s = 1.0 / rate
    Qd = traj.datasets.get("qd", np.gradient(Q, dt_s, axis=0) if len(Q) > 1 else np.zeros_like(Q))
    Qdd = traj.datasets.get("qdd", np.gradient(Qd, dt_s, axis=0) if len(Q) > 1 else np.zeros_like(Q))
    act_joint = {int(m.actuator_trnid[i][0]): i for i in range(m.nu)}
    jids = [int(np.flatnonzero(m.jnt_qposadr == a)[0]) for a in pb.qadr]
    frange = np.array([m.actuator_forcerange[act_joint[j]] if j in act_joint else [-np.inf, np.inf] for j in jids])
    limited = np.array([bool(m.actuator_forcelimited[act_joint[j]]) if j in act_joint else False for j in jids])
    frange[~limited] = [-np.inf, np.inf]
    need = np.zeros_like(Q)
    for i in range(len(Q)):
        pb.set(Q[i])
        d.qvel[:] = 0
        d.qvel[pb.dadr] = Qd[i]
        d.qacc[:] = 0
        d.qacc[pb.dadr] = Qdd[i]
        mj.mj_inverse(m, d)
        need[i] = d.qfrc_inverse[pb.dadr]
    ratio = np.abs(need) / np.maximum(np.abs(np.where(need >= 0, frange[:, 1], frange[:, 0])), 1e-12)
    rmax = float(ratio.max()) if ratio.size else 0.0
    kj = int(np.argmax(ratio.max(axis=0))) if ratio.size else 0
    checks.append(Check("force_limits", rmax <= cfg["force_margin"], rmax, cfg["force_margin"],
                        f"peak required force / actuator range {rmax:.2f} (joint {traj['joint_names'][kj]})"))
    # -- dynamic replay with the position actuators
    ctrl_j = {}
    for i in range(m.nu):
        j = int(m.actuator_trnid[i][0])
        ctrl_j[i] = j
    col = {j: k for k, j in enumerate(jids)}
    sim_T = np.arange(0.0, T[-1] + 1e-12, m.opt.timestep)
    Qs = np.array([np.interp(sim_T, T, Q[:, k]) for k in range(Q.shape[1])]).T
    mj.mj_resetData(m, d)
    pb.set(Q[0])
    d.qvel[pb.dadr] = Qd[0]
    base_ctrl = np.array([pb.q_base[m.jnt_qposadr[ctrl_j[i]]] for i in range(m.nu)])
    sim_q = np.empty_like(Qs)
    sat = np.zeros(m.nu, dtype=int)
    for k, qc in enumerate(Qs):
        ctrl = base_ctrl.copy()
        for i, j in ctrl_j.items():
            if j in col:
                ctrl[i] = qc[col[j]]
        d.ctrl[:] = ctrl
        mj.mj_step(m, d)
        sim_q[k] = d.qpos[pb.qadr]
        f = d.actuator_force
        lim_hi = np.where(m.actuator_forcelimited, m.actuator_forcerange[:, 1], np.inf)
        lim_lo = np.where(m.actuator_forcelimited, m.actuator_forcerange[:, 0], -np.inf)
        sat += (f >= lim_hi * 0.999) | (f <= lim_lo * 0.999)
    track = np.abs(sim_q - Qs)
    tmax = float(track.max())
    kt = int(np.argmax(track.max(axis=0)))
    checks.append(Check("tracking_error", tmax <= cfg["max_tracking_error"], tmax, cfg["max_tracking_error"],
                        f"largest joint tracking error in simulation {tmax:.3f} rad (joint {traj['joint_names'][kt]}); "
                        f"actuator saturation in {int(sat.max())} steps"))
    sidx = np.clip(np.round((t_frames - T[0]) / m.opt.timestep).astype(int), 0, len(sim_q) - 1)
    err_dyn = _errors(pb.poses(sim_q[sidx]), tgt)
    summary = {
        "file": str(path), "robot": traj.attrs.get("robot"), "model_file": str(traj.attrs.get("model_file")),
        "scene": str(pb.scene.path) if pb.scene else None,
        "passed": all(c.passed for c in checks), "checks": [asdict(c) for c in checks],
        "kinematic": {"ik": _stats(err_ik), "trajectory": _stats(err_tr)},
        "dynamic": {"task": _stats(err_dyn), "joint_tracking_max_rad": tmax,
                    "joint_tracking_mean_rad": float(track.mean()), "timestep_s": float(m.opt.timestep),
                    "actuator_saturated_steps": {mj.mj_id2name(m, mj.mjtObj.mjOBJ_ACTUATOR, i): int(sat[i])
                                                 for i in range(m.nu) if sat[i]}},
        "collisions": [{"kind": k, "geoms": [g1, g2], **v} for (k, g1, g2), v in pairs.items()],
        "samples": len(Q), "frames": N, "rate_hz": rate,
    }
    summary["warnings"] = warnings
    if out_dir is not None:
        with fsio.atomic_folder(out_dir, _is_report, inputs, "report folder") as out:
            _plots(out, traj, pb, ach_tr, tgt, T, t_frames)
            summary["plots"] = ["joints.png", "tasks.png"]
            if video:
                from motionc.validate.video import contact_sheet, render_video

                summary["video"] = render_video(out / "video.mp4", pb, traj, fps, progress)
                summary["contact_sheet"] = contact_sheet(out / "contact_sheet.png", pb, traj)
            (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def _plots(out: Path, traj, pb: Playback, ach, tgt, T, t_frames):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    Q = traj["q"]
    names = [str(n) for n in traj["joint_names"]]
    n = len(names)
    fig, axs = plt.subplots((n + 1) // 2, 2, figsize=(12, 1.6 * ((n + 1) // 2)), sharex=True)
    for k, ax in enumerate(axs.T.ravel()[:n]):
        ax.plot(T, Q[:, k], lw=0.8)
        ax.axhline(pb.lower[k], color="r", lw=0.6, ls="--")
        ax.axhline(pb.upper[k], color="r", lw=0.6, ls="--")
        ax.set_ylabel(names[k], fontsize=7)
    _save(plt, fig, axs, "joint positions (rad) against their limits", out / "joints.png")
    fig, axs = plt.subplots(4, 4, figsize=(14, 9), sharex=True)
    for r, (s, part) in enumerate([(s, p) for s in SIDES for p in ("wrist", "elbow")]):
        a = ach[f"{s}_{part}_pos"]
        g = tgt[f"targets/{s}_{part}_pos"]
        for c in range(3):
            ax = axs[r, c]
            ax.plot(t_frames, g[:, c], "k", lw=0.8, label="target")
            ax.plot(t_frames, a[:, c], "C1", lw=0.8, label="achieved")
            ax.set_title(f"{s} {part} {'xyz'[c]} (m)", fontsize=8)
        ax = axs[r, 3]
        ax.plot(t_frames, np.linalg.norm(a - g, axis=1) * 100, "C3", lw=0.8)
        ax.set_title(f"{s} {part} error (cm)", fontsize=8)
    axs[0, 0].legend(fontsize=7)
    _save(plt, fig, axs, "task space: target versus achieved (final trajectory, root frame)", out / "tasks.png")


def _save(plt, fig, axs, title: str, path: Path) -> None:
    for ax in axs[-1]:
        ax.set_xlabel("time (s)")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
