"""Task-space retargeting (METHOD.md eqs. 1-4): operator keypoints -> robot targets in the root frame.

Workspaces: the robot's by Monte Carlo over the joint limits (seeded, cached per robot); the operator's
from the clip. Positions map per axis, absolutely (eq. 2), around start positions with a separate
scale on each side of the start (eq. 3 for the upper side, its mirror for the lower side), so motion
below H_s stays inside U_min. Where we differ from the paper, and why:
- H_s is the operator's wrist (elbow) with the arm hanging straight down from the mean shoulder
  position; U_s is the robot's wrist (elbow) in its calibration pose (arms hanging), i.e. the pose
  that corresponds to H_s by construction. Eq. (1) interpolates U_s inside the robot's box instead,
  which puts it far from the robot's real hanging wrist whenever the clip's box and the robot's
  sampled box differ in shape (a clip where the arm moves little sideways maps the hanging
  wrist across the body's midline).
- An axis where the operator barely moves would get an absurd scale from the box ratio alone;
  each scale is capped at `max_scale` times the ratio of robot to operator arm length (with the
  default 1.0 and a robot box larger than the clip's, this is plain proportional scaling about
  the shoulder, which keeps the operator's arm directions).
Targets are then made reachable: eq. (3)'s scales are first reduced (per axis and side) until at
most `max_outside` of the mapped wrists fall outside the sampled reachable volume (not its bounding
box; `fit_scales`, with either clamp below); the mapped targets of eq. (2) are kept
(`RobotTargets.*_mapped`); then wrist targets still outside go to the nearest sampled wrist
position (`reachable_volume = false`: clamped to the shrunk box instead, the paper's way), and all
to the shell of wrist-shoulder distances the robot can reach (`reach_margin` short of full
extension, away from the elbow singularity); elbows are put on the swivel circle of the robot's arm
about the point its upper arm swings about (`sphere_fit`), nearest to the mapped elbow or, with
`elbow = "swivel"`, at the operator's swivel angle (`swivel_keep`). Frames whose wrist targets
moved are counted (`clamped`). The reachable volume (`volume_cells`, `inside`, `fit_scales`,
`reachable`) and the swivel geometry live here too, which takes the module past 400 lines:
eq. (3)'s scales are fitted to the one and the elbow targets are placed by the other, so they read
together with the mapping.
Orientation (eq. 4): R_U(t) = R_H(t) @ R_HU with R_HU = inv(R_H_cal) @ R_U_cal, where the
calibration pose is arms hanging, palms facing the thighs (operator: the anatomical hand frame in
that pose; robot: its `[calibration]` pose). Hand orientations of real clips carry glitches (a 177
degree flip for one frame in CMU 006_15, a hand spinning at 90 rad/s in 131_03) that no wrist can
follow, and bend the hand 125 degrees against the forearm (006_15's last frames), which no wrist
can do: first the hand's direction is held within `max_wrist_bend` (deg) of the operator's forearm
direction (the hand frame is swung towards the forearm, its twist kept), then the target
orientation is rate-limited to `max_hand_angular_speed` (rad/s). Frames where either acted are
counted (`frames_rate_limited`, `frames_bend_limited`).
"""

from __future__ import annotations

import hashlib
import io
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from motionc import so3
from motionc.cache import atomic_write_bytes, cache_dir
from motionc.numeric import median
from motionc.robot import Robot
from motionc.sources.keypoints import SIDES, OperatorKeypoints

if TYPE_CHECKING:
    import casadi as ca

# Anatomical hand frame (columns x: to the fingers, y: to the thumb, z = x cross y) of either hand
# hanging at the side with the palm facing the thigh, in the pelvis frame (x fwd, y left, z up).
R_HAND_HANGING = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class ArmWorkspace:
    """Sampled reach of one arm in the root frame (metres)."""

    wrist_min: np.ndarray  # (3,)
    wrist_max: np.ndarray
    elbow_min: np.ndarray
    elbow_max: np.ndarray
    reach_min: float  # shoulder-to-wrist distance, sampled min
    reach_max: float
    upper_arm: float  # distance of the sampled elbows from `elbow_centre` (mean; the swivel circle's upper arm)
    forearm: float  # elbow-to-wrist distance (mean over samples)
    shoulder: np.ndarray  # (3,) shoulder frame position at calibration
    wrist_cal: np.ndarray  # (3,) wrist position in the calibration pose (U_s of the wrist)
    elbow_cal: np.ndarray  # (3,) elbow position in the calibration pose (U_s of the elbow)
    wrist_rot_cal: np.ndarray  # (3, 3) wrist rotation in the calibration pose (R_U_cal of eq. 4)
    wrist_samples: np.ndarray  # (S, 3) sampled wrist positions: the reachable volume (`reachable`)
    volume: np.ndarray  # (C,) int64 sorted cell keys of the reachable volume (`volume_cells`)
    elbow_centre: np.ndarray  # (3,) the point the upper arm swings about: the sphere fitted to the sampled
    # elbows (`sphere_fit`); the shoulder frame's origin where the shoulder axes meet there, else beside it


@dataclass(frozen=True)
class RobotTargets:
    """What the solver tracks, in the robot's root frame: per side, per frame."""

    wrist_pos: dict[str, np.ndarray]  # (N, 3) m
    wrist_rot: dict[str, np.ndarray]  # (N, 3, 3)
    elbow_pos: dict[str, np.ndarray]  # (N, 3) m
    clamped: np.ndarray  # (N,) bool, a wrist target of this frame had to be clamped
    rate_limited: np.ndarray  # (N,) bool, a wrist orientation of this frame was rate-limited
    bend_limited: np.ndarray  # (N,) bool, a hand bent too far against the forearm was swung back
    elbow_tracked: dict[str, np.ndarray] | None = None  # (N, 3) m, when the solver tracked other elbow
    # targets than `elbow_pos` (eased where the elbow cost wrist accuracy); errors are against elbow_pos
    wrist_pos_mapped: dict[str, np.ndarray] | None = None  # (N, 3) m, eq. (2) before any clamp or repair
    elbow_pos_mapped: dict[str, np.ndarray] | None = None  # (N, 3) m, eq. (2) before the swivel projection

    @property
    def tracked_elbow(self) -> dict[str, np.ndarray]:
        """The elbow targets the solver tracks: `elbow_tracked` where set, else `elbow_pos`."""
        return self.elbow_tracked or self.elbow_pos

    def packed(self) -> np.ndarray:
        """(N, 30) per-frame target vectors of what the solver tracks (motionc.layout)."""
        from motionc.layout import pack

        return pack(self.wrist_pos, self.wrist_rot, self.tracked_elbow)


def _root_frame_function(robot: Robot) -> ca.Function:
    """q -> per side (p_shoulder, p_elbow, p_wrist, R_wrist) in the root frame (only when the
    workspace is not cached: a compile with a cached one loads no CasADi)."""
    import casadi as ca

    from motionc.robot.kinematics import SymbolicKinematics

    k = SymbolicKinematics(robot.model)
    root = k.frame(robot.root_frame)
    outs = []
    for s in SIDES:
        a = robot.arms[s]
        for f in (a.shoulder_frame, a.elbow_frame, a.wrist_frame):
            fp = k.frame(f)
            outs.append(ca.mtimes(root.R.T, fp.p - root.p))
        outs.append(ca.mtimes(root.R.T, k.frame(a.wrist_frame).R))
    return ca.Function("root_poses", [k.q], outs)


def robot_workspace(robot: Robot, samples: int | None = None, seed: int | None = None
                    ) -> dict[str, ArmWorkspace]:
    """Monte Carlo workspace of both arms (cached under the user cache dir, keyed by robot and options)."""
    ws = robot.config.workspace
    samples = int(samples if samples is not None else ws.samples)
    seed = int(seed if seed is not None else ws.seed)
    shrink = ws.shrink
    key = hashlib.sha256(f"{robot.fingerprint()}|{samples}|{seed}|{shrink}|v8".encode()).hexdigest()[:24]
    path = cache_dir("workspace") / f"{robot.name}-{key}.npz"
    if path.is_file():
        try:
            with np.load(path) as z:
                d = {k: z[k] for k in z.files}  # each member read once (an npz reads on every lookup)
            return {s: ArmWorkspace(*[d[f"{s}_{f}"] if d[f"{s}_{f}"].ndim else float(d[f"{s}_{f}"])
                                      for f in ArmWorkspace.__dataclass_fields__]) for s in SIDES}
        except Exception:
            path.unlink(missing_ok=True)  # corrupt cache entry: recompute
    rng = np.random.default_rng(seed)
    lo, hi = robot.limits.lower, robot.limits.upper
    n_all = samples * VOLUME_SAMPLES_FACTOR  # the volume needs more samples than the box
    Q = rng.uniform(lo, hi, size=(n_all, robot.nq))
    f = _root_frame_function(robot)
    out_all = [np.asarray(o) for o in f.map(n_all)(Q.T)]
    out = [o[:, :samples] if o.shape[0] == 3 and o.shape[1] == n_all else o[:, :3 * samples] for o in out_all]
    cal = [np.asarray(o) for o in f(robot.q_calibration)]
    result = {}
    for i, s in enumerate(SIDES):
        sh, el, wr = out[4 * i].T, out[4 * i + 1].T, out[4 * i + 2].T
        def box(P):
            a, b = P.min(axis=0), P.max(axis=0)
            m = shrink * (b - a)
            return a + m, b - m
        wmin, wmax = box(wr)
        emin, emax = box(el)
        reach = np.linalg.norm(wr - sh, axis=1)
        centre, radius = sphere_fit(el, sh[0])
        result[s] = ArmWorkspace(wmin, wmax, emin, emax, float(reach.min()), float(reach.max()), radius,
                                 float(np.linalg.norm(wr - el, axis=1).mean()), cal[4 * i].ravel(),
                                 cal[4 * i + 2].ravel(), cal[4 * i + 1].ravel(), cal[4 * i + 3],
                                 out_all[4 * i + 2].T.copy(), volume_cells(out_all[4 * i + 2].T), centre)
    buf = io.BytesIO()
    np.savez(buf, **{f"{s}_{k}": np.asarray(getattr(result[s], k)) for s in SIDES
                     for k in ArmWorkspace.__dataclass_fields__})
    atomic_write_bytes(path, buf.getvalue())
    return result


VOLUME_SAMPLES_FACTOR = 4  # wrist samples of the reachable volume per workspace sample
VOXEL = 0.03  # m, cell size of the sampled reachable volume
VOLUME_DILATE = 1  # a point in a neighbour of a sampled cell counts as inside
FIT_TOL = 0.02  # m, beyond the sampled reach by more than this counts as outside when fitting the scale


def _voxel_keys(P: np.ndarray) -> np.ndarray:
    k = np.floor(P / VOXEL).astype(np.int64) + (1 << 20)
    return (k[:, 0] << 42) | (k[:, 1] << 21) | k[:, 2]


def volume_cells(samples: np.ndarray) -> np.ndarray:
    """Sorted keys of the VOXEL cells holding a sampled wrist position (S, 3)."""
    return np.unique(_voxel_keys(samples))


_NEIGHBOURS = np.stack(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1]), axis=-1).reshape(-1, 3)


def inside(P: np.ndarray, cells: np.ndarray, dilate: int = VOLUME_DILATE) -> np.ndarray:
    """(N,) whether points P (N, 3) lie in the sampled reachable volume: a cell of `volume_cells`,
    or with `dilate` = 1 one of its neighbours (samples are sparse at the boundary)."""
    offs = _NEIGHBOURS if dilate else np.zeros((1, 3), dtype=int)
    out = np.zeros(len(P), dtype=bool)
    for o in offs:
        k = _voxel_keys(P + o * VOXEL)
        i = np.clip(np.searchsorted(cells, k), 0, len(cells) - 1)
        out |= cells[i] == k
    return out


def fit_scales(U: np.ndarray, U_s: np.ndarray, ws: ArmWorkspace, max_outside: float) -> np.ndarray:
    """Eq. (3)'s scales from the reachable volume: factors (2, 3) on the mapping about U_s, per axis
    and side (row 0: below U_s, row 1: above), so that at most `max_outside` of the mapped wrist
    targets U (N, 3) fall outside the reachable volume or more than FIT_TOL beyond the sampled reach
    (the hanging arm is at nearly full reach, and targets beside it lie just beyond: shrinking the
    motion cannot bring those in, and they need only millimetres). Greedy: the axis side whose
    reduction by 0.05 leaves fewest targets outside, down to 0.5."""
    cells = ws.volume
    d = U - U_s
    up = d >= 0

    def outside(A):
        P = U_s + np.where(up, A[1], A[0]) * d
        r = np.linalg.norm(P - ws.shoulder, axis=1)
        return ~inside(P, cells) | (r < ws.reach_min - FIT_TOL) | (r > ws.reach_max + FIT_TOL)

    A = np.ones((2, 3))
    out = outside(A)
    while out.mean() > max_outside:
        best = None
        for side, ax in np.ndindex(2, 3):
            if A[side, ax] <= 0.5 + 1e-9 or not np.any(out & (up[:, ax] == bool(side)) & (d[:, ax] != 0)):
                continue
            B = A.copy()
            B[side, ax] -= 0.05
            o = outside(B)
            if best is None or o.sum() < best[0]:
                best = (o.sum(), B, o)
        if best is None:
            break
        _, A, out = best
    return A


def reachable(P: np.ndarray, ws: ArmWorkspace) -> tuple[np.ndarray, np.ndarray]:
    """Points P (N, 3) moved into the sampled reachable volume (`inside`): a point outside goes to the
    nearest sample. Returns (points, moved)."""
    samples = ws.wrist_samples
    out = ~inside(P, ws.volume)
    P = P.copy()
    for j in np.flatnonzero(out):  # few: most targets are inside
        P[j] = samples[np.argmin(np.sum((samples - P[j]) ** 2, axis=1))]
    return P, out


def map_axis(H: np.ndarray, H_s: np.ndarray, H_min: np.ndarray, H_max: np.ndarray,
             U_s: np.ndarray, U_min: np.ndarray, U_max: np.ndarray, scale_cap: np.ndarray) -> np.ndarray:
    """Absolute per-axis mapping (eqs. 2-3) with a scale per side of the start position. (N,3) -> (N,3)."""
    up = (U_max - U_s) / np.maximum(H_max - H_s, 1e-9)  # eq. (3)
    down = (U_s - U_min) / np.maximum(H_s - H_min, 1e-9)  # eq. (3), lower side
    up, down = np.minimum(up, scale_cap), np.minimum(down, scale_cap)
    d = H - H_s
    return U_s + np.where(d >= 0, up, down) * d  # eq. (2)


def _shell_clamp(p: np.ndarray, centre: np.ndarray, rmin: float, rmax: float) -> np.ndarray:
    v = p - centre
    r = np.linalg.norm(v, axis=1, keepdims=True)
    rc = np.clip(r, rmin, rmax)
    return centre + v * (rc / np.maximum(r, 1e-12))


def swivel_project(elbow: np.ndarray, shoulder: np.ndarray, wrist: np.ndarray, upper_arm: float,
                   forearm: float) -> np.ndarray:
    """Elbow targets (N, 3) moved to the nearest point of the circle of elbows an arm with these link
    lengths (m) can have with its wrist at `wrist` (N, 3): the swivel circle about the shoulder-wrist
    line. Where the target lies on that line (no nearest point), it is left as it is."""
    sw = wrist - shoulder
    d = np.maximum(np.linalg.norm(sw, axis=1, keepdims=True), 1e-9)
    u = sw / d
    a = np.clip((upper_arm**2 - forearm**2 + d**2) / (2 * d), -upper_arm, upper_arm)
    r = np.sqrt(np.maximum(upper_arm**2 - a**2, 0.0))
    c = shoulder + a * u
    v = elbow - c
    v -= np.sum(v * u, axis=1, keepdims=True) * u
    nv = np.linalg.norm(v, axis=1, keepdims=True)
    ok = nv[:, 0] > 1e-6
    out = elbow.copy()
    out[ok] = (c + r * v / np.maximum(nv, 1e-12))[ok]
    return out


def sphere_fit(P: np.ndarray, fallback: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre (3,) and mean radius (m) of the sphere fitted to points P (S, 3) by linear least squares
    (|p|^2 = 2 p.c + r^2 - |c|^2). The sampled elbows of a shoulder whose axes do not meet in one point
    (H1-2: 62 mm apart) lie near such a sphere, not on one about the shoulder frame. Kept only where it
    fits better than the sphere about `fallback` (3,) (e.g. when the shoulder's ranges sample too small
    a cap to tell a centre), else the sphere about `fallback`."""
    A = np.c_[2.0 * P, np.ones(len(P))]
    x = np.linalg.lstsq(A, np.sum(P * P, axis=1), rcond=None)[0]
    c = x[:3]
    d, d0 = np.linalg.norm(P - c, axis=1), np.linalg.norm(P - fallback, axis=1)
    if not (np.all(np.isfinite(c)) and d.std() < d0.std() and np.linalg.norm(c - fallback) < d0.mean()):
        return np.asarray(fallback, dtype=float), float(d0.mean())
    return c, float(d.mean())


SWIVEL_STRAIGHT = 0.2  # fraction of the upper arm: an operator's elbow closer to the shoulder-wrist line
# than this has a swivel angle that noise decides; towards the line, the nearest point takes over


def swivel_keep(elbow_h: np.ndarray, shoulder_h: np.ndarray, wrist_h: np.ndarray, upper_h: float,
                elbow: np.ndarray, centre: np.ndarray, wrist: np.ndarray, upper_arm: float, forearm: float
                ) -> np.ndarray:
    """Robot elbow targets (N, 3) at the operator's swivel angle: on the robot's swivel circle about
    centre -> wrist (the elbows an arm with these link lengths (m) can have with its wrist at `wrist`
    (N, 3)), in the direction of the operator's elbow (elbow_h; shoulder_h, wrist_h (N, 3), all in the
    operator's pelvis frame, upper arm `upper_h` m) off its shoulder-wrist line, carried over by the
    smallest rotation taking the operator's shoulder-wrist direction onto the robot's. The angle needs
    no reference direction, and the HQP can reach these exactly whenever it reaches the wrist (limits
    permitting). Where the operator's arm is nearly straight (elbow within SWIVEL_STRAIGHT upper arms
    of the line), the direction blends into that of the nearest circle point to `elbow` (N, 3)."""
    def unit(v):
        return v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)

    u_h, u = unit(wrist_h - shoulder_h), unit(wrist - centre)
    v = elbow_h - shoulder_h
    v = v - np.sum(v * u_h, axis=1, keepdims=True) * u_h
    off = np.linalg.norm(v, axis=1, keepdims=True)
    k, c = np.cross(u_h, u), np.sum(u_h * u, axis=1, keepdims=True)  # Rodrigues, u_h -> u
    v = v * c + np.cross(k, v) + k * np.sum(k * v, axis=1, keepdims=True) / np.maximum(1.0 + c, 1e-9)
    near = swivel_project(elbow, centre, wrist, upper_arm, forearm)
    n = near - centre
    n = n - np.sum(n * u, axis=1, keepdims=True) * u
    w = np.clip(off / (SWIVEL_STRAIGHT * upper_h), 0.0, 1.0)
    dirn = w * unit(v) + (1.0 - w) * unit(n)
    ok = np.linalg.norm(dirn, axis=1) > 1e-6
    d = np.maximum(np.linalg.norm(wrist - centre, axis=1, keepdims=True), 1e-9)
    a = np.clip((upper_arm**2 - forearm**2 + d**2) / (2 * d), -upper_arm, upper_arm)
    r = np.sqrt(np.maximum(upper_arm**2 - a**2, 0.0))
    out = near.copy()
    out[ok] = (centre + a * u + r * unit(dirn))[ok]
    return out


def ease_elbow_targets(elbow: np.ndarray, reference: np.ndarray, worse: np.ndarray, lead: int,
                       ramp: int) -> tuple[np.ndarray, np.ndarray]:
    """Blend elbow targets (N, 3) towards `reference` (N, 3) around the frames flagged in `worse` (N,):
    fully from `lead` frames before each flagged frame to 2 frames after it, with cosine ramps of `ramp`
    frames on either side. Returns the new targets and the mask of frames that changed."""
    N = len(elbow)
    beta = np.zeros(N)
    j = np.arange(N)
    for k in np.flatnonzero(worse):
        a, b = k - lead, k + 2
        d = np.where(j < a, a - j, np.where(j > b, j - b, 0))
        w = np.where(d == 0, 1.0, np.where(d < ramp, 0.5 * (1 + np.cos(np.pi * d / max(ramp, 1))), 0.0))
        beta = np.maximum(beta, w)
    out = elbow + beta[:, None] * (reference - elbow)
    return out, beta > 0


def limit_bend(R_hand: np.ndarray, forearm: np.ndarray, max_bend: float) -> tuple[np.ndarray, np.ndarray]:
    """Swing hand frames (N, 3, 3; x along the fingers) so that x is within `max_bend` (rad) of the
    forearm direction (N, 3). Returns the frames and which were changed."""
    f = forearm / np.linalg.norm(forearm, axis=1, keepdims=True)
    x = R_hand[:, :, 0]
    bend = np.arccos(np.clip(np.sum(f * x, axis=1), -1.0, 1.0))
    over = bend > max_bend
    if not np.any(over):
        return R_hand, over
    n = np.cross(x[over], f[over])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    out = R_hand.copy()
    out[over] = so3.exp(n * (bend[over] - max_bend)[:, None]) @ R_hand[over]
    return out, over


def rate_limit_rotations(R: np.ndarray, max_step: float) -> tuple[np.ndarray, np.ndarray]:
    """Rotations (N, 3, 3) whose frame-to-frame angle is at most `max_step` (rad), following R as
    closely as that allows (causal). Returns the limited rotations and which frames were changed.

    Sequential by nature, but only where the limiter is active: elsewhere the output is R itself."""
    step = so3.angle_between(R[:-1], R[1:])
    out = R.copy()
    changed = np.zeros(len(R), dtype=bool)
    k = 0
    for v in np.flatnonzero(step > max_step) + 1:  # frames whose raw step is too large
        if v <= k:
            continue
        k = int(v)
        while k < len(R):  # limit until the output has caught up with R
            E = out[k - 1].T @ R[k]
            w = _log3(E)
            a = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
            if a <= max_step:
                break
            out[k] = out[k - 1] @ _exp3([x * (max_step / a) for x in w])
            changed[k] = True
            k += 1
    return out, changed


def _log3(E: np.ndarray) -> list[float]:
    """Rotation vector of one rotation matrix (plain floats: this runs in a sequential loop)."""
    e = E.tolist()
    s = [0.5 * (e[2][1] - e[1][2]), 0.5 * (e[0][2] - e[2][0]), 0.5 * (e[1][0] - e[0][1])]
    n = math.sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2])
    th = math.atan2(n, 0.5 * (e[0][0] + e[1][1] + e[2][2] - 1.0))
    f = th / n if n > 1e-12 else 1.0
    return [x * f for x in s]


def _exp3(w: list[float]) -> np.ndarray:
    th = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if th < 1e-12:
        return np.eye(3)
    x, y, z = (c / th for c in w)
    c, s = math.cos(th), math.sin(th)
    C = 1.0 - c
    return np.array([[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
                     [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
                     [z * x * C - y * s, z * y * C + x * s, c + z * z * C]])


def retarget(kp: OperatorKeypoints, robot: Robot, workspace: dict[str, ArmWorkspace]) -> RobotTargets:
    """Map operator keypoints (operator pelvis frame) to robot targets (robot root frame)."""
    rcfg = robot.config.retarget
    max_scale, reach_margin = rcfg.max_scale, rcfg.reach_margin
    max_w = rcfg.max_hand_angular_speed
    max_bend = np.radians(rcfg.max_wrist_bend)
    volume, max_outside = rcfg.reachable_volume, rcfg.max_outside
    dt = median(np.diff(kp.time)) if len(kp.time) > 1 else 1.0
    wrist_pos, wrist_rot, elbow_pos, mapped = {}, {}, {}, {"wrist": {}, "elbow": {}}
    clamped = np.zeros(len(kp.frames), dtype=bool)
    rate_limited = np.zeros(len(kp.frames), dtype=bool)
    bend_limited = np.zeros(len(kp.frames), dtype=bool)
    for s in SIDES:
        ws = workspace[s]
        if kp.held[s]:  # a side the source does not cover (a one-arm marker set): the calibration pose
            n = len(kp.frames)
            wrist_pos[s], elbow_pos[s] = np.tile(ws.wrist_cal, (n, 1)), np.tile(ws.elbow_cal, (n, 1))
            wrist_rot[s] = np.tile(ws.wrist_rot_cal, (n, 1, 1))
            mapped["wrist"][s], mapped["elbow"][s] = wrist_pos[s], elbow_pos[s]  # held: mapped there too
            continue
        arm_h = kp.upper_arm[s] + kp.forearm[s]
        ratio = ws.reach_max / arm_h
        # H_s: the operator's wrist/elbow with the arm hanging naturally, from the mean shoulder.
        sh = kp.shoulder_pos[s].mean(axis=0)
        H_s_w = sh + np.array([0.0, 0.0, -arm_h])
        H_s_e = sh + np.array([0.0, 0.0, -kp.upper_arm[s]])
        cap = np.full(3, max_scale * ratio)
        U = {}
        for name, H, Hs, Us, Umin, Umax in (
            ("wrist", kp.wrist_pos[s], H_s_w, ws.wrist_cal, ws.wrist_min, ws.wrist_max),
            ("elbow", kp.elbow_pos[s], H_s_e, ws.elbow_cal, ws.elbow_min, ws.elbow_max),
        ):
            Hmin = np.minimum(H.min(axis=0), Hs)
            Hmax = np.maximum(H.max(axis=0), Hs)
            U[name] = map_axis(H, Hs, Hmin, Hmax, Us, Umin, Umax, cap)
        shell = (ws.reach_min / reach_margin, ws.reach_max * reach_margin)
        if rcfg.fit_scales:  # eq. (3)'s scales from the reachable volume: shrink about U_s until few fall outside
            A = fit_scales(U["wrist"], ws.wrist_cal, ws, max_outside)
            for name, Us in (("wrist", ws.wrist_cal), ("elbow", ws.elbow_cal)):
                d = U[name] - Us
                U[name] = Us + np.where(d >= 0, A[1], A[0]) * d
        mapped["wrist"][s], mapped["elbow"][s] = U["wrist"], U["elbow"]
        # wrists: into the sampled reachable volume (or, the paper's way, the shrunk box), and the shell
        Uc = U["wrist"] if volume else np.clip(U["wrist"], ws.wrist_min, ws.wrist_max)
        Uc = _shell_clamp(Uc, ws.shoulder, *shell)
        if volume:
            Uc, _ = reachable(Uc, ws)
        clamped |= np.linalg.norm(Uc - U["wrist"], axis=1) > 1e-9
        wrist_pos[s] = Uc
        Ue = np.clip(U["elbow"], ws.elbow_min, ws.elbow_max)
        if rcfg.elbow == "swivel":
            elbow_pos[s] = swivel_keep(kp.elbow_pos[s], kp.shoulder_pos[s], kp.wrist_pos[s], kp.upper_arm[s], Ue,
                                       ws.elbow_centre, wrist_pos[s], ws.upper_arm, ws.forearm)
        else:
            elbow_pos[s] = swivel_project(Ue, ws.elbow_centre, wrist_pos[s], ws.upper_arm, ws.forearm)
        R_HU = R_HAND_HANGING.T @ ws.wrist_rot_cal
        R_h, bent = limit_bend(kp.wrist_rot[s], kp.wrist_pos[s] - kp.elbow_pos[s], max_bend)
        wrist_rot[s], changed = rate_limit_rotations(R_h @ R_HU, max_w * dt)
        rate_limited |= changed
        bend_limited |= bent
    return RobotTargets(wrist_pos, wrist_rot, elbow_pos, clamped, rate_limited, bend_limited,
                        wrist_pos_mapped=mapped["wrist"], elbow_pos_mapped=mapped["elbow"])
