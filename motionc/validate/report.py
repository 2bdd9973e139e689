"""Validation by playback in MuJoCo: kinematic and dynamic replay, pass/fail checks, a report folder.

`validate(path, out_dir)` loads the robot's MJCF (the same file the kinematics came from) into the
models of `validate.model` (joints the file does not drive welded where the file holds them) and:
- kinematic replay: wrist and elbow poses against the file's targets, for the IK solution (`/ik/q`)
  and for the final trajectory (`/q` at each frame's time); self-collision and environment
  collision over every sample of `/q` on the robot's collision geometry, whatever its contact bits
  (an arm without collision geometry makes the check fail as vacuous, never pass; so does an
  environment without geometry for environment_collision);
- dynamics: the joint forces the trajectory needs (`mj_inverse`, contacts off) against the force
  limits the model and config state (`robot.effort`; a joint without any limit fails the check);
  a replay through the model's actuators under inverse-dynamics feed-forward plus PD
  (`validate.dynamics`): joint tracking error, task error, saturation.
Thresholds come from `[validation]` of the robot config (docs/validation.md). Writes `summary.json`,
PNG plots, an MP4 and a contact sheet (`video.py`).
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
from motionc.robot.effort import effort_limits
from motionc.robot.registry import require_mjcf
from motionc.robot.scene import load_scene
from motionc.validate.dynamics import drive, inverse_dynamics, replay
from motionc.validate.model import arm_bodies, build_models, checked_partners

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
    """A robot's MuJoCo models (`validate.model`) with the file's joint order: `m` (dynamics, video)
    and `mc` (collision checking)."""

    def __init__(self, traj, scene: str | Path | None = None):
        """`scene`: a scene file whose obstacles are added to the world (environment) for the checks;
        default: the one the file was compiled with, if any."""
        import mujoco

        self.mj = mujoco
        a = traj.attrs
        robot = load_robot(a["robot_config"]) if Path(str(a.get("robot_config", ""))).is_file() else None
        model_file = Path(a["model_file"])
        require_mjcf(model_file)
        if not model_file.is_file():
            raise MotioncError("robot model file not found", model_file)
        scene = scene or (a.get("scene") or None)
        self.scene = load_scene(scene) if scene else None
        self.robot = robot
        self.model_file = model_file
        self.cfg = asdict(robot.config.validation if robot else ValidationConfig())  # [validation], typed
        names = [str(n) for n in traj["joint_names"]]
        self.names = names
        self.models = build_models(model_file, names, robot, a, self.scene)
        self.m, self.mc = self.models.sim, self.models.col
        self.d, self.dc = mujoco.MjData(self.m), mujoco.MjData(self.mc)
        self.q_base = self.m.qpos0.copy()
        jid = [mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names]
        if min(jid) < 0:
            raise MotioncError("the model lacks joints named in the file", model_file)
        self.qadr = np.array([self.m.jnt_qposadr[j] for j in jid])
        self.dadr = np.array([self.m.jnt_dofadr[j] for j in jid])
        self.lower = np.array([self.m.jnt_range[j][0] for j in jid])
        self.upper = np.array([self.m.jnt_range[j][1] for j in jid])
        self.body = {k: mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_BODY, a[k]) for k in
                     [f"{s}_{f}_frame" for s in SIDES for f in ("wrist", "elbow", "shoulder")] if k in a}
        self.body["root"] = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_BODY, a["root_frame"])
        if min(self.body.values()) < 0:
            raise MotioncError("frames of the file are not bodies of the MJCF model", model_file)
        self.env_body = self.models.env_body
        # the video shows the robot whatever geom groups its model uses
        self.vopt = mujoco.MjvOption()
        self.vopt.geomgroup[:] = 1

    def set(self, q, d=None):
        d = self.d if d is None else d
        d.qpos[:] = self.q_base
        d.qpos[self.qadr] = q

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

    def environment_geoms(self) -> int:
        """How many geoms the environment has (world, [validation] environment_bodies, scene obstacles)."""
        return int(self.env_body[self.mc.geom_bodyid].sum())

    def uncovered_arms(self) -> dict[str, str]:
        """Sides whose arm (the shoulder body's subtree) the self-collision check cannot see: no
        collision geometry on it, or every pair it has is excluded. {side: why}."""
        out = {}
        for s in SIDES:
            b = self.body.get(f"{s}_shoulder_frame", self.body[f"{s}_elbow_frame"])
            inside = arm_bodies(self.mc, b)
            if not (self.models.collision_geoms & inside[self.mc.geom_bodyid]).any():
                out[s] = "no collision geometry"
            elif not checked_partners(self.mc, self.models.collision_geoms, inside):
                out[s] = "every collision pair excluded"
        return out

    def contacts(self, Q, tol):
        """Deepest penetration per geom pair over the samples; self and environment pairs apart."""
        mj, m, d = self.mj, self.mc, self.dc
        pairs: dict = {}
        for i, q in enumerate(Q):
            self.set(q, d)
            mj.mj_kinematics(m, d)
            mj.mj_collision(m, d)
            for c in d.contact[: d.ncon]:
                if c.dist >= -tol:
                    continue
                g1, g2 = int(c.geom1), int(c.geom2)
                b1, b2 = int(m.geom_bodyid[g1]), int(m.geom_bodyid[g2])
                kind = "environment" if (self.env_body[b1] or self.env_body[b2]) else "self"
                key = (kind, _geom_name(mj, m, g1), _geom_name(mj, m, g2))
                e = pairs.setdefault(key, {"frames": 0, "first_sample": i, "deepest_m": 0.0})
                e["frames"] += 1
                e["deepest_m"] = max(e["deepest_m"], -float(c.dist))
        return pairs


def _geom_name(mj, m, g: int) -> str:
    return mj.mj_id2name(m, mj.mjtObj.mjOBJ_GEOM, g) or \
        f"{mj.mj_id2name(m, mj.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[g]))}#{g}"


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


def _collision_checks(pb: Playback, Q, cfg) -> tuple[list[Check], dict, list[str]]:
    pairs = pb.contacts(Q, cfg["penetration_tolerance"])
    uncovered = pb.uncovered_arms()
    warnings = []
    checks = []
    for kind in ("self", "environment"):
        ps = {f"{g1}/{g2}": v for (k, g1, g2), v in pairs.items() if k == kind}
        deep = max((v["deepest_m"] for v in ps.values()), default=0.0)
        detail = ", ".join(f"{p} ({v['frames']} samples, {v['deepest_m'] * 1e3:.1f} mm)" for p, v in
                           sorted(ps.items(), key=lambda x: -x[1]["deepest_m"])[:4]) or "none"
        passed = not ps
        if kind == "self" and pb.models.excluded:
            detail += "; excluded: " + ", ".join(f"{'/'.join(e['bodies'])} ({e['reason']})" for e in pb.models.excluded)
        if kind == "self" and uncovered:
            w = ("vacuous: " + "; ".join(f"{why} on the {s} arm" for s, why in uncovered.items())
                 + " (add capsules with [[validation.geoms]] in the robot config, or fewer [validation] exclude)")
            warnings.append(w)
            passed, detail = False, f"{w}; contacts: {detail}"
        if kind == "environment" and not pb.environment_geoms():
            w = ("vacuous: no environment geometry (no geom on the world or the [validation] environment_bodies, "
                 "no scene): nothing to collide with was checked (give a --scene with a floor or table, or add "
                 "one to the model)")
            warnings.append(w)
            passed, detail = False, w
        checks.append(Check(f"{kind}_collision", passed, deep, cfg["penetration_tolerance"], detail))
    return checks, pairs, warnings


def _force_check(pb: Playback, need, cfg, names) -> tuple[Check, dict, tuple]:
    lim = effort_limits(pb.model_file, names, pb.robot.config if pb.robot else None)
    bound = np.where(need >= 0, lim.upper, -lim.lower)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(np.isfinite(bound), np.abs(need) / np.maximum(bound, 1e-12), 0.0)
    rmax = float(ratio.max()) if ratio.size else 0.0
    kj = int(np.argmax(ratio.max(axis=0))) if ratio.size else 0
    unlimited = [names[i] for i in np.flatnonzero(~lim.limited)]
    info = {"limits_upper": lim.upper.tolist(), "limits_lower": lim.lower.tolist(),
            "sources": {n: s for n, s in zip(names, lim.sources, strict=True)},
            "peak_ratio_per_joint": dict(zip(names, ratio.max(axis=0).tolist(), strict=True)) if ratio.size else {}}
    if unlimited:
        detail = (f"cannot be checked: no force limit for {', '.join(unlimited)} (none of actuator forcerange, "
                  "joint actuatorfrcrange, URDF effort, [limits] effort)")
        return Check("force_limits", False, float("inf"), cfg["force_margin"], detail), info, (lim.lower, lim.upper)
    src = sorted({s for ss in lim.sources for s in ss})
    detail = (f"peak required force / limit {rmax:.2f} (joint {names[kj]}, {np.abs(need[:, kj]).max():.3g} "
              f"of {max(abs(lim.lower[kj]), abs(lim.upper[kj])):.3g} N m); limits from {', '.join(src)}")
    return Check("force_limits", rmax <= cfg["force_margin"], rmax, cfg["force_margin"], detail), info, \
        (lim.lower, lim.upper)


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
    for w in (file_warnings := check_trajectory(traj, path, allow_model_change)):
        (on_warning or (lambda m: print(f"motionc: warning: {m}", file=sys.stderr)))(w)
    a = traj.attrs
    inputs = [p for p in (path, a.get("model_file"), a.get("robot_config"), scene or a.get("scene")) if p]
    if scene or a.get("scene"):  # the file may name any path: not a device, not a huge file
        fsio.check_input(scene or a.get("scene"), "scene")
    if out_dir is not None:  # refused before the work, and again when the report is put in place
        fsio.check_replaceable(out_dir, _is_report, inputs, "report folder", " (with files that are not a report)")
    pb = Playback(traj, scene)
    mj, m, d, cfg = pb.mj, pb.m, pb.d, pb.cfg
    names = pb.names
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
                        f"largest excursion {viol:.3g} rad (joint {names[worst]})"))
    col_checks, pairs, warnings = _collision_checks(pb, Q, cfg)
    checks += col_checks
    w_tr = np.percentile(np.concatenate([err_tr[f"{s}_wrist_pos"] for s in SIDES]), 99)
    w_ik = np.percentile(np.concatenate([err_ik[f"{s}_wrist_pos"] for s in SIDES]), 99)
    checks.append(Check("task_error", float(w_tr) <= cfg["max_task_error"], float(w_tr), cfg["max_task_error"],
                        f"wrist position error of the final trajectory, 99th percentile {w_tr * 1e3:.1f} mm "
                        f"(IK solution: {w_ik * 1e3:.2f} mm)"))
    # -- dynamics: required forces (mj_inverse, contacts off) against the force limits
    dt_s = 1.0 / rate
    Qd = traj.datasets.get("qd", np.gradient(Q, dt_s, axis=0) if len(Q) > 1 else np.zeros_like(Q))
    Qdd = traj.datasets.get("qdd", np.gradient(Qd, dt_s, axis=0) if len(Q) > 1 else np.zeros_like(Q))
    need = inverse_dynamics(mj, m, d, pb.q_base, pb.qadr, pb.dadr, Q, Qd, Qdd)
    fcheck, force_info, flim = _force_check(pb, need, cfg, names)
    checks.append(fcheck)
    if "tau" in traj.datasets:  # the file's feed-forward (Pinocchio) against MuJoCo's, for the report
        force_info["file_tau_max_abs_diff"] = float(np.abs(traj["tau"] - need).max())
    # -- dynamic replay: feed-forward + PD through the model's actuators
    dr = drive(mj, m, d, pb.q_base, names, pb.qadr, pb.dadr, cfg)
    sim_T = np.arange(0.0, T[-1] + 1e-12, m.opt.timestep)
    Qs = np.array([np.interp(sim_T, T, Q[:, k]) for k in range(Q.shape[1])]).T
    Qds = np.array([np.interp(sim_T, T, Qd[:, k]) for k in range(Q.shape[1])]).T
    Qdds = np.array([np.interp(sim_T, T, Qdd[:, k]) for k in range(Q.shape[1])]).T
    tau_ff = inverse_dynamics(mj, m, d, pb.q_base, pb.qadr, pb.dadr, Qs, Qds, Qdds)
    rp = replay(mj, m, d, pb.q_base, pb.qadr, pb.dadr, dr, Qs, Qds, tau_ff, flim)
    sim_q = rp.q
    track = np.abs(sim_q - Qs)
    tmax = float(track.max())
    kt = int(np.argmax(track.max(axis=0)))
    checks.append(Check("tracking_error", tmax <= cfg["max_tracking_error"], tmax, cfg["max_tracking_error"],
                        f"largest joint tracking error in simulation {tmax:.4f} rad (joint {names[kt]}); "
                        f"{dr.mode}, inverse-dynamics feed-forward + PD; force or control cut in "
                        f"{int(rp.saturated_dof.max())} steps"))
    sidx = np.clip(np.round((t_frames - T[0]) / m.opt.timestep).astype(int), 0, len(sim_q) - 1)
    err_dyn = _errors(pb.poses(sim_q[sidx]), tgt)
    summary = {
        "file": str(path), "robot": traj.attrs.get("robot"), "model_file": str(traj.attrs.get("model_file")),
        "scene": str(pb.scene.path) if pb.scene else None,
        "passed": all(c.passed for c in checks), "checks": [asdict(c) for c in checks],
        "warnings": list(file_warnings) + warnings + pb.models.notes + dr.notes,
        "model": {"welded_joints": pb.models.welded, "collision_geoms": int(pb.models.collision_geoms.sum()),
                  "excluded_pairs": pb.models.excluded, "integrator": "implicitfast" if m.opt.integrator !=
                  mj.mjtIntegrator.mjINT_IMPLICIT else "implicit",
                  "controller": dr.mode, "kp": dict(zip(names, dr.kp.tolist(), strict=True)),
                  "kd": dict(zip(names, dr.kd.tolist(), strict=True)),
                  "pd_bandwidth_rad_s": dict(zip(names, dr.w.tolist(), strict=True))},
        "kinematic": {"ik": _stats(err_ik), "trajectory": _stats(err_tr)},
        "forces": force_info,
        "dynamic": {"task": _stats(err_dyn), "joint_tracking_max_rad": tmax,
                    "joint_tracking_mean_rad": float(track.mean()), "timestep_s": float(m.opt.timestep),
                    "saturated_steps": {names[i]: int(rp.saturated_dof[i]) for i in range(len(names))
                                        if rp.saturated_dof[i]}},
        "collisions": [{"kind": k, "geoms": [g1, g2], **v} for (k, g1, g2), v in pairs.items()],
        "samples": len(Q), "frames": N, "rate_hz": rate,
    }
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

