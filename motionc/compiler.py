"""`compile_clip`: clip file -> keypoints -> targets -> HQP joint solution -> Trajectory.

Each arrow is a module: bvh (parse, FK), operator (keypoints in the pelvis frame), retarget
(workspace mapping), hqp + solve (per-frame HQP), metrics, trajectory (file).
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from motionc import __version__
from motionc.errors import MotioncError
from motionc.export.trajectory import FORMAT, FORMAT_VERSION, Trajectory
from motionc.metrics import achieved_poses, summarise, tracking_errors
from motionc.retarget import RobotTargets, ease_elbow_targets, retarget, robot_workspace
from motionc.robot import Robot
from motionc.smooth import Smoothed, fd_derivatives, smooth
from motionc.solver.backends import stepper
from motionc.solver.options import SolverOptions
from motionc.solver.tracking import IKSolution, solve_clip, static_ik
from motionc.sources import load_clip
from motionc.sources.bvh import Clip
from motionc.sources.keypoints import (
    SIDES,
    JointMap,
    OperatorKeypoints,
    detect_joint_map,
    infer_scale,
    load_joint_map,
    operator_keypoints,
)

# /ik/status flags (a frame may carry several)
STATUS_CLAMPED = 1  # a wrist target was clamped into the workspace / reach
STATUS_REPAIRED = 2  # a hand orientation glitch was repaired (bend or rate limit)
STATUS_UNREACHABLE = 4  # the robot could not reach the targets: replaced by the nearest pose reached
STATUS_STEP_FAILED = 8  # the HQP step failed (QP setup, non-finite result): the configuration was held
STATUS_AT_LIMIT = 16  # a joint is at its position limit
STATUS_SLACK = 32  # a collision constraint needed its slack of last resort
STATUS_ELBOW_EASED = 64  # the elbow target was eased towards the wrist-only solution (wrist first)


@dataclass
class Compiled:
    clip: Clip
    robot: Robot
    options: SolverOptions
    joint_map: JointMap
    scale: float  # m per file unit
    units: str
    keypoints: OperatorKeypoints
    targets: RobotTargets
    solution: IKSolution
    achieved: dict
    errors: dict
    summary: dict
    notes: list[str] = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    smoothed: Smoothed | None = None
    codegen: dict = field(default_factory=dict)  # backend, and for "compiled": cached, codegen_s, key
    status: np.ndarray | None = None  # (N,) uint8 per-frame status flags (STATUS_*)


def parse_frames(spec: str | None, n: int) -> slice:
    """'A:B' (Python slice semantics, either side optional) -> slice over n frames."""
    if spec is None:
        return slice(0, n)
    parts = spec.split(":")
    if len(parts) != 2:
        raise MotioncError(f"expected A:B, got '{spec}'", "--frames")
    try:
        a = int(parts[0]) if parts[0].strip() else None
        b = int(parts[1]) if parts[1].strip() else None
    except ValueError:
        raise MotioncError(f"expected integers A:B, got '{spec}'", "--frames") from None
    s = slice(a, b)
    idx = range(n)[s]
    if len(idx) < 1:
        raise MotioncError(f"'{spec}' selects no frames of the clip's {n}", "--frames")
    return slice(idx.start, idx.stop)


def compile_clip(clip_path: str | Path, robot: Robot, options: SolverOptions, frames: str | None = None,
                 units: str | None = None, joint_map: str | Path | None = None,
                 progress: Callable[[int], None] | None = None, on_start: Callable[[int], None] | None = None,
                 backend: str = "compiled", smoothing: dict | None = None) -> Compiled:
    """The whole compile. `smoothing`: None for the IK solution only, else keyword arguments of
    `smooth.smooth` (rate, policy, rest_ends, window); rate defaults to the robot's control rate."""
    t0 = time.perf_counter()
    clip = load_clip(clip_path)
    if clip.n_frames < 2:
        raise MotioncError(f"clip has {clip.n_frames} frame(s); at least 2 are needed", clip.path)
    jmap = load_joint_map(joint_map) if joint_map else detect_joint_map(clip)
    scale, unit_name = infer_scale(clip, jmap, units)
    sl = parse_frames(frames, clip.n_frames)
    sub = replace(clip, motion=clip.motion[sl])
    kp, notes = operator_keypoints(sub, jmap, scale, drop_rest_frame=(sl.start == 0))
    kp = replace(kp, frames=kp.frames + sl.start)
    if len(kp.frames) < 2:
        raise MotioncError("fewer than 2 frames left to compile", clip.path)
    t_parse = time.perf_counter()
    ws = robot_workspace(robot)
    targets = retarget(kp, robot, ws)
    t_ret = time.perf_counter()
    st = stepper(robot, options, backend)
    T = targets.packed()
    t_build = time.perf_counter()
    if on_start:
        on_start(T.shape[0])
    sol = solve_clip(st, T, clip.frame_time, progress)
    ach = achieved_poses(st, sol.q)
    err = tracking_errors(ach, targets)
    # Reachability: frames tracked worse than `reach_tol` get a static IK (no velocity limits) from
    # where the tracker was; if even that cannot reach the wrist targets, the robot cannot, and those
    # targets are replaced by the nearest pose it reaches (clamped), and the clip is tracked again.
    rcfg = robot.config.get("retarget", {})
    tol = float(rcfg.get("reach_tol", 1e-3))
    bad = np.flatnonzero(np.max([err[f"{s}_wrist_pos"] for s in SIDES], axis=0) > tol)
    n_unreachable = 0
    if bad.size:
        # from the tracked configuration, near the solution: 15 iterations converge (shared clips:
        # the same frames and poses as 40 iterations)
        Qs = static_ik(st, T[bad], sol.q[bad], iterations=15)
        ach_s = achieved_poses(st, Qs)
        sub = replace(targets, wrist_pos={s: targets.wrist_pos[s][bad] for s in SIDES},
                      wrist_rot={s: targets.wrist_rot[s][bad] for s in SIDES},
                      elbow_pos={s: targets.elbow_pos[s][bad] for s in SIDES})
        err_s = tracking_errors(ach_s, sub)
        unreachable = np.max([err_s[f"{s}_wrist_pos"] for s in SIDES], axis=0) > tol
        if np.any(unreachable):
            idx = bad[unreachable]
            wp = {s: targets.wrist_pos[s].copy() for s in SIDES}
            wr = {s: targets.wrist_rot[s].copy() for s in SIDES}
            for s in SIDES:
                wp[s][idx] = ach_s[f"{s}_wrist_pos"][unreachable]
                wr[s][idx] = ach_s[f"{s}_wrist_rot"][unreachable]
            clamped = targets.clamped.copy()
            clamped[idx] = True
            targets = replace(targets, wrist_pos=wp, wrist_rot=wr, clamped=clamped)
            n_unreachable = int(idx.size)
            T = targets.packed()
            sol = solve_clip(st, T, clip.frame_time, None)
            ach = achieved_poses(st, sol.q)
            err = tracking_errors(ach, targets)
            notes.append(f"{n_unreachable} frame(s) had wrist targets the robot could not reach from its "
                         "tracked configuration, even without velocity limits"
                         + (" (nor without touching itself: collision avoidance is on)" if options.collision else "")
                         + "; clamped to the nearest pose reached")
    eased = np.zeros(len(kp.frames), dtype=bool)
    if options.solver != "qp" and rcfg.get("wrist_first", True):
        targets, sol, ach, err, eased = _wrist_first(robot, options, backend, st, targets, sol, ach, err,
                                                     clip.frame_time, rcfg)
        if eased.any():
            notes.append(f"{int(eased.sum())} frame(s): elbow targets eased towards the wrist-only solution, "
                         "where following the elbow cost wrist accuracy (here or a few frames later)")
    t_solve = time.perf_counter()
    if not np.all(np.isfinite(sol.q)):  # cannot happen: failed steps hold the configuration
        raise MotioncError("solver produced non-finite joint positions", clip.path)
    unreachable_mask = np.zeros(len(kp.frames), dtype=bool)
    if n_unreachable:
        unreachable_mask[bad[unreachable]] = True
    lim_tol = 1e-6
    at_limit = np.any((sol.q <= robot.limits.lower + lim_tol) | (sol.q >= robot.limits.upper - lim_tol), axis=1)
    status = ((targets.clamped & ~unreachable_mask) * STATUS_CLAMPED
              + (targets.rate_limited | targets.bend_limited) * STATUS_REPAIRED
              + unreachable_mask * STATUS_UNREACHABLE + sol.failed * STATUS_STEP_FAILED
              + at_limit * STATUS_AT_LIMIT + (sol.slack > 1e-6) * STATUS_SLACK
              + eased * STATUS_ELBOW_EASED).astype(np.uint8)
    summ = summarise(err, sol.q, robot)
    n = len(kp.frames)
    summ.update({
        "frames": n, "frames_clamped": int(targets.clamped.sum()),
        "frames_rate_limited": int(targets.rate_limited.sum()),
        "frames_bend_limited": int(targets.bend_limited.sum()),
        "frames_unreachable": n_unreachable,
        "frames_step_failed": int(sol.failed.sum()),
        "frames_elbow_eased": int(eased.sum()),
        "collision_avoidance": bool(options.collision),
        "frames_collision_slack": int((sol.slack > 1e-6).sum()), "collision_slack_max_m": float(sol.slack.max()),
        "solve_time_s": t_solve - t_build, "solve_time_per_frame_s": (t_solve - t_build) / n,
    })
    t_end = time.perf_counter()
    b = getattr(st, "build", None)
    codegen_info = {"backend": st.backend}
    if b is not None:
        codegen_info.update({"cached": b.cached, "codegen_s": b.seconds, "key": b.key, "library": str(b.library)})
    timings = {"parse_s": t_parse - t0, "retarget_s": t_ret - t_parse, "build_s": t_build - t_ret,
               "solve_s": t_solve - t_build, "metrics_s": t_end - t_solve, "total_s": t_end - t0}
    sm = None
    if smoothing is not None:
        t_s = time.perf_counter()
        opts_s = {"rate": robot.control_rate, **{k: v for k, v in smoothing.items() if v is not None}}
        sm = smooth(kp.time, sol.q, robot.limits, **opts_s)
        timings["smooth_s"] = time.perf_counter() - t_s
        timings["total_s"] += timings["smooth_s"]
        v, a, j = fd_derivatives(sm.q, 1.0 / sm.rate)
        lim = robot.limits
        summ.update({
            "control_rate": sm.rate, "limits_policy": sm.policy, "duration_s": float(sm.time[-1]),
            "time_added_s": sm.time_added, "max_deviation_rad": sm.max_deviation,
            "ruckig_fraction": sm.ruckig_fraction,
            "peak_velocity_ratio": float((np.abs(v) / lim.velocity).max()) if len(v) else 0.0,
            "peak_acceleration_ratio": float((np.abs(a) / lim.acceleration).max()) if len(a) else 0.0,
            "peak_jerk_ratio": float((np.abs(j) / lim.jerk).max()) if len(j) else 0.0,
        })
    summ["total_time_s"] = timings["total_s"]
    return Compiled(clip, robot, options, jmap, scale, unit_name, kp, targets, sol, ach, err, summ, notes, timings,
                    sm, codegen_info, status)


def _wrist_errors(err: dict) -> tuple[np.ndarray, np.ndarray]:
    """Per side (2, N): wrist position error (m) and orientation error (rad)."""
    return (np.stack([err[f"{s}_wrist_pos"] for s in SIDES]), np.stack([err[f"{s}_wrist_rot"] for s in SIDES]))


def _wrist_first(robot: Robot, options: SolverOptions, backend: str, st, targets: RobotTargets,
                 sol: IKSolution, ach: dict, err: dict, frame_time: float, rcfg: dict):
    """Strict priority across frames. The elbow level lives in the wrist level's null space at every
    frame, but it can lead an arm where, some frames later, joint position and velocity limits cost
    wrist accuracy that the wrist-only solver keeps. This tool sees the whole clip, so it looks ahead:
    when a wrist is tracked worse than `wrist_first_abs` m / `wrist_first_abs_rot` rad somewhere, it
    runs the wrist-only QP from the same start; around each stretch of frames where ours tracks a
    wrist worse than that (by `wrist_first_tol` m or `wrist_first_rot_tol` rad), it eases that side's
    elbow target towards the wrist-only solution's elbow, from `wrist_first_lead` s before (then twice,
    four times that), and keeps the easing only if the wrist error from there to the end drops.
    Returns (targets, solution, achieved, errors, eased mask); errors stay against the retargeted
    elbow (`targets.elbow_pos`), the eased ones are `targets.elbow_tracked`."""
    tol_p = float(rcfg.get("wrist_first_tol", 1e-4))
    tol_r = float(rcfg.get("wrist_first_rot_tol", 1e-3))
    lead_s = float(rcfg.get("wrist_first_lead", 0.2))
    N = len(sol.q)
    eased = np.zeros(N, dtype=bool)
    ep, er = _wrist_errors(err)
    if ep.max() <= float(rcfg.get("wrist_first_abs", 1e-4)) and \
            er.max() <= float(rcfg.get("wrist_first_abs_rot", 1e-3)):
        return targets, sol, ach, err, eased
    qp = stepper(robot, replace(options, solver="qp"), backend)
    Q_qp = qp.run(sol.q_start, targets.packed(), frame_time)
    ach_qp = achieved_poses(qp, Q_qp)
    ep_qp, er_qp = _wrist_errors(tracking_errors(ach_qp, targets))
    w_rot = options.orientation_weight
    worse = (ep > ep_qp + tol_p) | (er > er_qp + tol_r)  # (2, N)
    any_worse = worse.any(axis=0)
    elbow = {s: targets.tracked_elbow[s].copy() for s in SIDES}
    Q = sol.q.copy()
    failed, slack = sol.failed.copy(), sol.slack.copy()
    lead = max(1, int(round(lead_s / frame_time)))
    k = 0
    while k < N:
        bad = np.flatnonzero(any_worse[k:])
        if not bad.size:
            break
        k0 = k + int(bad[0])
        # the stretch: flagged frames closer than the lead to one another
        k1 = k0
        while k1 + 1 < N and any_worse[k1 + 1:min(N, k1 + 1 + lead)].any():
            k1 += 1 + int(np.argmax(any_worse[k1 + 1:min(N, k1 + 1 + lead)]))
        for r in range(3):
            L = lead * 2**r
            a = max(0, k0 - 2 * L)
            base_cost = float(np.sum(ep[:, a:] + w_rot * er[:, a:]))
            mask = np.zeros((2, N), dtype=bool)
            mask[:, k0:k1 + 1] = worse[:, k0:k1 + 1]
            trial = {}
            changed_any = np.zeros(N, dtype=bool)
            for i, s in enumerate(SIDES):
                trial[s], changed = ease_elbow_targets(elbow[s], ach_qp[f"{s}_elbow_pos"], mask[i], L, L)
                changed_any |= changed
            new = replace(targets, elbow_tracked=trial)
            q_from = Q[a - 1] if a else sol.q_start
            Qn = Q.copy()
            Qn[a:] = st.run(q_from, new.packed()[a:], frame_time)
            e_new = tracking_errors(achieved_poses(st, Qn[a:]), _frames(new, slice(a, N)))
            ep_n, er_n = _wrist_errors(e_new)
            cost = float(np.sum(ep_n + w_rot * er_n))
            if cost < base_cost - 1e-12:
                elbow, Q = trial, Qn
                failed[a:], slack[a:] = st.last_failed, st.last_slack
                ep[:, a:], er[:, a:] = ep_n, er_n
                eased |= changed_any
                worse = (ep > ep_qp + tol_p) | (er > er_qp + tol_r)
                any_worse = worse.any(axis=0)
                break
        k = k1 + 1
    if not eased.any():
        return targets, sol, ach, err, eased
    targets = replace(targets, elbow_tracked=elbow)
    sol = IKSolution(Q, sol.q_start, sol.start_error, failed, slack)
    ach = achieved_poses(st, Q)
    return targets, sol, ach, tracking_errors(ach, targets), eased


def _frames(t: RobotTargets, sl: slice) -> RobotTargets:
    """The targets of frames `sl`."""
    def cut(d):
        return None if d is None else {s: v[sl] for s, v in d.items()}
    return RobotTargets(cut(t.wrist_pos), cut(t.wrist_rot), cut(t.elbow_pos), t.clamped[sl], t.rate_limited[sl],
                        t.bend_limited[sl], cut(t.elbow_tracked))


def to_trajectory(c: Compiled) -> Trajectory:
    """The file image of a compiled clip (docs/trajectory-format.md)."""
    r = c.robot
    t_ik = c.keypoints.time
    d: dict[str, np.ndarray] = {
        "joint_names": np.array(r.joint_names, dtype=object),
        "time": t_ik if c.smoothed is None else c.smoothed.time,
        "q": c.solution.q if c.smoothed is None else c.smoothed.q,
        "ik/time": t_ik, "ik/q": c.solution.q, "ik/frames": c.keypoints.frames.astype(np.int64),
        "ik/status": c.status if c.status is not None else np.zeros(len(t_ik), dtype=np.uint8),
        "ik/q_start": c.solution.q_start,
        "limits/lower": r.limits.lower, "limits/upper": r.limits.upper, "limits/velocity": r.limits.velocity,
        "limits/acceleration": r.limits.acceleration, "limits/jerk": r.limits.jerk,
    }
    for s in SIDES:
        d[f"targets/{s}_wrist_pos"] = c.targets.wrist_pos[s]
        d[f"targets/{s}_wrist_rot"] = c.targets.wrist_rot[s]
        d[f"targets/{s}_elbow_pos"] = c.targets.elbow_pos[s]
        d[f"targets/{s}_elbow_tracked"] = c.targets.tracked_elbow[s]
        for k in ("wrist_pos", "wrist_rot", "elbow_pos"):
            d[f"ik/errors/{s}_{k}"] = c.errors[f"{s}_{k}"]
    if c.smoothed is not None:
        d["qd"], d["qdd"] = c.smoothed.qd, c.smoothed.qdd
        d["ik/time_in_output"] = c.smoothed.knot_time
    d["targets/clamped"] = c.targets.clamped
    d["targets/rate_limited"] = c.targets.rate_limited
    d["targets/bend_limited"] = c.targets.bend_limited
    attrs = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "motionc_version": __version__,
        "robot": r.name, "model_file": str(r.model_file),
        "model_sha256": hashlib.sha256(r.model_file.read_bytes()).hexdigest(),
        "robot_config": str(r.config_file), "root_frame": r.root_frame,
        "clip": str(c.clip.path), "clip_sha256": c.clip.sha256, "clip_fps": c.clip.fps,
        "clip_frames": c.clip.n_frames, "joint_map": c.joint_map.name, "units": c.units,
        "metres_per_unit": c.scale, "solver": c.options.solver, "qp_solver": c.options.qpsol,
        "backend": c.codegen.get("backend", ""),
        "solver_options": {k: v for k, v in c.options.__dict__.items()},
        "locked_joints": r.locked, "locked_q_full": r.q_locked_full.tolist(),
        "notes": c.notes,
        "smoothed": c.smoothed is not None,
    }
    if c.options.scene:
        from motionc.robot.scene import load_scene

        attrs.update({"scene": str(c.options.scene), "scene_sha256": load_scene(c.options.scene).sha256})
    if c.smoothed is not None:
        attrs.update({"control_rate": c.smoothed.rate, "limits_policy": c.smoothed.policy})
    for s in SIDES:
        a = r.arms[s]
        attrs[f"{s}_wrist_frame"] = a.wrist_frame
        attrs[f"{s}_elbow_frame"] = a.elbow_frame
        attrs[f"{s}_shoulder_frame"] = a.shoulder_frame
    return Trajectory(attrs=attrs, datasets=d, summary=dict(c.summary))


__all__ = ["Compiled", "compile_clip", "to_trajectory", "parse_frames"]
