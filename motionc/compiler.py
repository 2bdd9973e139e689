"""`Compiler` (a session: one robot and solver options, many clips) and `compile_clip`: clip file ->
keypoints -> targets -> HQP joint solution -> Trajectory.

Each arrow is a module: sources (parse, keypoints in the pelvis frame), retarget (workspace
mapping), solver (per-frame HQP, tracking passes), metrics, export (file). This module only
orchestrates; the algorithms live in those packages.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from motionc import __version__, bounds
from motionc.errors import MotioncError
from motionc.export.trajectory import FORMAT, FORMAT_VERSION, Column, Stream, Trajectory, stored_dtype
from motionc.metrics import mapped_errors, summarise, summarise_mapped
from motionc.retarget import RobotTargets, retarget, robot_workspace, swivel_project
from motionc.robot import Robot
from motionc.robot.effort import Dynamics, robot_dynamics
from motionc.smooth import STRETCH_MAX, TORQUE_SHARE, Smoothed, smooth
from motionc.solver import global_ik, passes, reach_orientation
from motionc.solver.backends import InterpretedStepper, stepper
from motionc.solver.options import SolverOptions
from motionc.solver.tracking import IKSolution
from motionc.sources import load_keypoints
from motionc.sources.bvh import Clip
from motionc.sources.keypoints import SIDES, JointMap, OperatorKeypoints

if TYPE_CHECKING:
    from motionc.sources import MarkerClip, MarkerMap

# /ik/status flags (a frame may carry several)
STATUS_CLAMPED = 1  # a wrist target was clamped into the workspace / reach
STATUS_REPAIRED = 2  # a hand orientation glitch was repaired (bend or rate limit), or the orientation
# target projected onto one reachable at the wrist position (solver.reach_orientation)
STATUS_UNREACHABLE = 4  # the robot could not reach the targets: replaced by the nearest pose reached
STATUS_STEP_FAILED = 8  # the HQP step failed (QP setup, non-finite result): the configuration was held
STATUS_AT_LIMIT = 16  # a joint is at its position limit
STATUS_SLACK = 32  # a collision constraint needed its slack of last resort
STATUS_ELBOW_EASED = 64  # the elbow target was eased towards the wrist-only solution (wrist first)
STATUS_MARKER_GAP = 128  # C3D: a marker gap longer than the marker map's max_gap_s was interpolated here


@dataclass
class Compiled:
    clip: Clip | MarkerClip
    robot: Robot
    options: SolverOptions
    joint_map: JointMap | MarkerMap  # how the clip was read (BVH joint map / C3D marker map)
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


def _without_samples(clip):
    """The clip without its per-frame arrays (each becomes a zero-width (F, 0) array, so its frame
    count stays): path, hash, timing and frame count are all the file needs once the keypoints exist."""
    import dataclasses

    n = clip.n_frames
    big = {f.name: np.empty((n, 0)) for f in dataclasses.fields(clip)
           if isinstance(v := getattr(clip, f.name), np.ndarray) and v.ndim >= 2 and v.shape[0] == n and v.size}
    out = dataclasses.replace(clip, **big) if big else clip
    return out if out.n_frames == n else clip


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


class Compiler:
    """A compile session for one robot and solver options: the workspace (`retarget.robot_workspace`),
    the stepper and, when the wrist-first pass needs it, the wrist-only QP stepper are built once (on
    first use) and shared by every clip it compiles."""

    def __init__(self, robot: Robot, options: SolverOptions, backend: str = "compiled"):
        self.robot, self.options, self.backend = robot, options, backend
        self._workspace: dict | None = None
        self._stepper: InterpretedStepper | None = None
        self._wrist_only: InterpretedStepper | None = None
        self._position_first: InterpretedStepper | None = None
        self._dynamics: Dynamics | None = None
        self._clearance = None

    @property
    def workspace(self) -> dict:
        if self._workspace is None:
            self._workspace = robot_workspace(self.robot)
        return self._workspace

    @property
    def stepper(self) -> InterpretedStepper:
        if self._stepper is None:
            self._stepper = stepper(self.robot, self.options, self.backend)
        return self._stepper

    @property
    def dynamics(self) -> Dynamics:
        """Inverse dynamics and effort limits of the driven joints (`robot.effort`)."""
        if self._dynamics is None:
            self._dynamics = robot_dynamics(self.robot)
        return self._dynamics

    @property
    def clearance(self):
        """`robot.collision.clearance_function` of the pairs the stepper keeps apart, or None; the
        compiled stepper's generated one when it has it (same pairs, no symbolic set-up)."""
        o = self.options
        if self._clearance is None and (o.collision or o.scene) and getattr(self.stepper, "has_clearance", False):
            self._clearance = self.stepper.clearance
        if self._clearance is None and (o.collision or o.scene):
            from motionc.robot.collision import clearance_function, load_collision
            from motionc.robot.scene import load_scene

            cc = load_collision(self.robot, load_scene(o.scene) if o.scene else None, self_pairs=o.collision)
            self._clearance = False if cc is None else clearance_function(self.robot, cc)
        return self._clearance or None

    def wrist_only(self) -> InterpretedStepper:
        """The wrist-only QP stepper (`SolverOptions.wrist_only`), built on first use."""
        if self._wrist_only is None:
            self._wrist_only = stepper(self.robot, self.options.wrist_only(), self.backend)
        return self._wrist_only

    def position_first(self) -> InterpretedStepper | None:
        """The stepper of `reach_orientation.position_first` of the levels (hqp-nullspace), built on
        first use; None where level 1 does not hold the whole wrist pose, or the solver keeps no strict
        priority (qp, wqp: the paper's single-QP baselines stay as they are)."""
        hqp = self.options.solver.startswith("hqp")
        lv = reach_orientation.position_first(self.options.levels) if hqp else None
        if lv is not None and self._position_first is None:
            self._position_first = stepper(self.robot, replace(self.options, solver="hqp-nullspace", levels=lv),
                                           self.backend)
        return None if lv is None else self._position_first

    def compile(self, clip_path: str | Path, frames: str | None = None, units: str | None = None,
                joint_map: str | Path | None = None, progress: Callable[[int], None] | None = None,
                on_start: Callable[[int], None] | None = None, smoothing: dict | None = None) -> Compiled:
        """One clip. `smoothing`: None for the IK solution only, else keyword arguments of
        `smooth.smooth` (rate, policy, rest_ends, window); rate defaults to the robot's control rate."""
        robot, options = self.robot, self.options
        t0 = time.perf_counter()
        src = load_keypoints(clip_path, units, joint_map, lambda n: parse_frames(frames, n))
        clip, jmap, scale, unit_name, kp, notes = src.clip, src.mapping, src.scale, src.units, src.keypoints, \
            list(src.notes)
        clip, src = _without_samples(clip), None  # the keypoints are all that is used from here (long clips)
        bounds.check_frames(len(kp.frames), robot.nq)  # memory bounds, before anything is allocated
        if smoothing is not None:
            bounds.check_samples(float(kp.time[-1] - kp.time[0]), smoothing.get("rate") or robot.control_rate, robot.nq)
        t_parse = time.perf_counter()
        targets = retarget(kp, robot, self.workspace)
        t_ret = time.perf_counter()
        st = self.stepper
        t_build = time.perf_counter()
        if on_start:
            on_start(len(kp.frames))
        tr = passes.track(st, targets, clip.frame_time, progress, self.clearance)
        rcfg = robot.config.retarget
        reach_tol = rcfg.reach_tol
        ws = self.workspace

        def elbow_for(side, elbow, wrist):
            w = ws[side]
            return swivel_project(elbow, w.elbow_centre, wrist, w.upper_arm, w.forearm)

        N = len(kp.frames)
        eased = np.zeros(N, dtype=bool)
        # wrist first "auto": only with avoidance on; without it, the global pass below repairs lagging wrists
        # and keeps the elbows (issue 18: easing cost the HQP its elbow advantage on every robot)
        wrist_first = rcfg.wrist_first is True or (rcfg.wrist_first == "auto" and options.collision)
        if options.solver != "qp" and wrist_first:
            params = passes.WristFirstParams(
                abs_pos=rcfg.wrist_first_abs, abs_rot=rcfg.wrist_first_abs_rot,
                tol_pos=rcfg.wrist_first_tol, tol_rot=rcfg.wrist_first_rot_tol, lead=rcfg.wrist_first_lead)
            tr, eased = passes.wrist_first(st, self.wrist_only, tr, clip.frame_time, options.orientation_weight, params)
            if eased.any():
                notes.append(f"{int(eased.sum())} frame(s): elbow targets eased towards the wrist-only solution, "
                             "where following the elbow cost wrist accuracy (here or a few frames later)")
        # frames where a wrist lags: solved globally (motionc.solver.global_ik), last, so that no later
        # pass re-tracks through the frames it repaired; with collision avoidance (or a scene) only
        # through configurations the HQP's collision pairs allow
        tr_before = tr
        tr, rep = global_ik.reachability(st, tr, clip.frame_time, reach_tol, elbow_for, self.clearance)
        projected = np.zeros(N, dtype=bool)
        if rcfg.project_orientation and rep.unreachable.any() and self.position_first() is not None:
            tr, rep, projected = reach_orientation.reproject(st, self.position_first(), tr_before, tr, rep,
                                                             clip.frame_time, reach_tol, elbow_for, self.clearance)
            if projected.any():
                notes.append(f"{int(projected.sum())} frame(s): wrist orientation targets no configuration reaches at "
                             "the wrist position projected onto the orientation reached with the position first")
        unreachable_mask, solved_globally = rep.unreachable, rep.repaired
        n_blocked = 0 if rep.blocked is None else int(rep.blocked.sum())
        n_unreachable = int(unreachable_mask.sum())
        if solved_globally.any():
            notes.append(f"{int(solved_globally.sum())} frame(s) where a wrist lagged its target (or the elbows "
                         "were far off) were solved globally")
        if n_unreachable:
            notes.append(f"{n_unreachable} frame(s) had wrist targets that no configuration found inside the joint "
                         "limits reaches (global multi-start IK)"
                         + (f", {n_blocked} of them only because of the collision pairs" if n_blocked else "")
                         + "; clamped to the nearest pose reached"
                         + (" without collision" if self.clearance else ""))
        targets, sol, ach, err = tr.targets, tr.solution, tr.achieved, tr.errors
        t_solve = time.perf_counter()
        if not np.all(np.isfinite(sol.q)):  # cannot happen: failed steps hold the configuration
            raise MotioncError("solver produced non-finite joint positions", clip.path)
        lim_tol = 1e-6
        at_limit = np.any((sol.q <= robot.limits.lower + lim_tol) | (sol.q >= robot.limits.upper - lim_tol), axis=1)
        status = ((targets.clamped & ~unreachable_mask) * STATUS_CLAMPED
                  + (targets.rate_limited | targets.bend_limited | projected) * STATUS_REPAIRED
                  + unreachable_mask * STATUS_UNREACHABLE + sol.failed * STATUS_STEP_FAILED
                  + at_limit * STATUS_AT_LIMIT + (sol.slack > 1e-6) * STATUS_SLACK
                  + eased * STATUS_ELBOW_EASED
                  + (kp.gap if kp.gap is not None else 0) * STATUS_MARKER_GAP).astype(np.uint8)
        summ = summarise(err, sol.q, robot)
        summ.update(summarise_mapped(mapped_errors(ach, targets)))
        n = len(kp.frames)
        summ.update({
            "frames": n, "frames_clamped": int(targets.clamped.sum()),
            "frames_rate_limited": int(targets.rate_limited.sum()),
            "frames_bend_limited": int(targets.bend_limited.sum()),
            "frames_orientation_projected": int(projected.sum()),
            "frames_unreachable": n_unreachable, "frames_unreachable_collision": n_blocked,
            "frames_solved_globally": int(solved_globally.sum()),
            "frames_step_failed": int(sol.failed.sum()),
            "frames_elbow_eased": int(eased.sum()),
            **({} if kp.gap is None else {"frames_marker_gap": int(kp.gap.sum()),
                                          "frames_marker_filled": int(kp.gap_filled.sum()),
                                          "arms_held": [s for s in SIDES if kp.held[s]]}),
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
            sm = smooth(kp.time, sol.q, robot.limits, dynamics=self.dynamics, **opts_s)
            timings["smooth_s"] = time.perf_counter() - t_s
            timings["total_s"] += timings["smooth_s"]
            pv, pa, pj = sm.peak_ratios(robot.limits)
            summ.update({
                "control_rate": sm.rate, "limits_policy": sm.policy, "duration_s": float(sm.time[-1]),
                "time_added_s": sm.time_added, "max_deviation_rad": sm.max_deviation,
                "ruckig_fraction": sm.ruckig_fraction,
                "peak_velocity_ratio": pv, "peak_acceleration_ratio": pa, "peak_jerk_ratio": pj,
                "peak_torque_ratio": sm.peak_torque_ratio, "samples_static_overload": sm.static_overload,
                "force_limits_met": bool(not np.isfinite(sm.peak_torque_ratio) or sm.peak_torque_ratio <= 1.0),
                "time_stretch": sm.time_stretch, "samples_over_effort_limit": sm.samples_force_over,
                "samples_gravity_over_effort_limit": sm.samples_gravity_over,
            })
            if sm.static_overload:
                notes.append(f"{sm.static_overload} reference sample(s) where gravity alone exceeds "
                             f"{TORQUE_SHARE:.0%} of a joint's effort limit (the share the timing plans for)")
            if sm.time_stretch > 1.0:
                notes.append(f"joint forces: the whole clip was slowed down by {sm.time_stretch:.3f}x after the local "
                             "time scaling left forces over the effort limits")
            if np.isfinite(sm.peak_torque_ratio) and sm.peak_torque_ratio > 1.0:
                why = (": timing cannot slow it down" if sm.policy == "track" else
                       f": {sm.samples_gravity_over} of the {sm.samples_force_over} sample(s) over are where gravity "
                       "alone exceeds the limit, which no timing can help" if sm.samples_gravity_over else
                       f": {sm.samples_force_over} sample(s) over; a uniform slow-down would need more than "
                       f"{STRETCH_MAX:.0f}x" if sm.samples_force_over else "")
                notes.append(f"joint forces reach {sm.peak_torque_ratio:.2f} of the effort limits, over them: the "
                             f"robot cannot execute this trajectory ({sm.policy} policy{why})")
        summ["total_time_s"] = timings["total_s"]
        return Compiled(clip, robot, options, jmap, scale, unit_name, kp, targets, sol, ach, err, summ, notes,
                        timings, sm, codegen_info, status)


def compile_clip(clip_path: str | Path, robot: Robot, options: SolverOptions, frames: str | None = None,
                 units: str | None = None, joint_map: str | Path | None = None,
                 progress: Callable[[int], None] | None = None, on_start: Callable[[int], None] | None = None,
                 backend: str = "compiled", smoothing: dict | None = None) -> Compiled:
    """The whole compile of one clip (a one-clip `Compiler` session). `smoothing`: None for the IK
    solution only, else keyword arguments of `smooth.smooth`; rate defaults to the robot's control rate."""
    return Compiler(robot, options, backend).compile(clip_path, frames, units, joint_map, progress, on_start,
                                                     smoothing)


def to_trajectory(c: Compiled) -> Trajectory:
    """The file image of a compiled clip (docs/trajectory-format.md)."""
    r = c.robot
    t_ik = c.keypoints.time
    d: dict[str, np.ndarray] = {
        "joint_names": np.array(r.joint_names, dtype=object),
        "time": t_ik, "q": c.solution.q,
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
        kp = c.keypoints  # the operator's keypoints (pelvis frame), for the validation video and players
        for k in ("shoulder", "elbow", "wrist"):
            d[f"operator/{s}_{k}_pos"] = getattr(kp, f"{k}_pos")[s]
        d[f"operator/{s}_wrist_rot"] = kp.wrist_rot[s]
        if c.targets.wrist_pos_mapped is not None:  # eq. (2) before any clamp or repair
            d[f"targets/{s}_wrist_pos_mapped"] = c.targets.wrist_pos_mapped[s]
            d[f"targets/{s}_elbow_pos_mapped"] = c.targets.elbow_pos_mapped[s]
            for k, v in mapped_errors(c.achieved, c.targets).items():
                if k.startswith(s):
                    d[f"ik/errors/{k}_mapped"] = v
    if c.smoothed is not None:
        sm = c.smoothed
        # the control-rate samples are computed and written chunk by chunk (a `Stream`), never held whole;
        # /tau: feed-forward joint forces (N m), inverse dynamics of (q, qd, qdd), base and locked joints held
        dyn = sm.dynamics or robot_dynamics(r)
        n = len(r.joint_names)
        # a file that stores /tau as float32 gets the forces the smoother's last whole-clip check computed
        # (the same inverse dynamics of the same samples, rounded as the file rounds them): not a second pass
        f32_tau = stored_dtype("tau", float) == np.float32
        st = Stream(len(sm.time), {"time": ((), float), "q": ((n,), float), "qd": ((n,), float),
                                   "qdd": ((n,), float), "tau": ((n,), float)},
                    lambda a, b: sm.rows(a, b, dyn, stored_tau=f32_tau))
        for k in ("time", "q", "qd", "qdd", "tau"):
            d[k] = Column(st, k)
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
        if "force_limits_met" in c.summary:  # False: a force over its effort limit (the notes say where and why)
            attrs.update({k: c.summary[k] for k in ("force_limits_met", "time_stretch", "samples_over_effort_limit",
                                                     "samples_gravity_over_effort_limit")})
    for s in SIDES:
        a = r.arms[s]
        attrs[f"{s}_wrist_frame"] = a.wrist_frame
        attrs[f"{s}_elbow_frame"] = a.elbow_frame
        attrs[f"{s}_shoulder_frame"] = a.shoulder_frame
    return Trajectory(attrs=attrs, datasets=d, summary=dict(c.summary))


__all__ = ["Compiled", "Compiler", "compile_clip", "to_trajectory", "parse_frames"]
