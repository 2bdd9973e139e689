"""Issue 13 item 3: time parametrisation, our pass (`motionc.smooth.smooth`, time-scale) against toppra.

For each robot (bundled Ruina; H1-2 from tests/robots with MOTIONC_SHARED set) and each clip (the shared
CMU clips and the bundled samples), the IK solution (no smoothing) is retimed at 500 Hz by:
- `motionc`: `smooth(..., policy="time-scale", dynamics=...)` (the compile's default);
- `toppra`: TOPP-RA (toppra 0.6) on the same reference path (the cubic smoothing spline of
  `smooth.spline_knots`, a natural cubic spline through its knots, i.e. the same curve), path
  parameter s = the clip's own time, with joint velocity, acceleration and torque constraints
  (TORQUE_SHARE of the effort limits, as ours) and s' <= 1 (a virtual joint q = s with velocity
  limit 1: never faster than the human); samples at 500 Hz straight from toppra's trajectory;
- `toppra+ruckig`: toppra's timing, then motionc's Ruckig follower (`smooth._follow`) for jerk,
  which toppra cannot limit.
Reported: added duration (s), peaks of |v|, |a|, |j| (finite differences of the samples) and |tau|
(inverse dynamics of the samples) over their limits, position-limit overshoot (rad), compute time.

    MOTIONC_SHARED=../shared nice .venv/bin/python benchmarks/timing.py   # prints the Markdown table
    nice .venv/bin/python benchmarks/timing.py --random 40   # effort limits over random cases

`--random N`: N seeded random cases on Ruina's dynamics with random kinematic and effort limits, two
kinds: mocap-like sines (effort 1.05x the clip's gravity plus 0.5-20 N m) and random walks slammed
into the position limits (1.5x gravity plus 2-20 N m); counts the cases that end over an effort
limit, over a kinematic or position limit, or refused.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from motionc.compiler import compile_clip  # noqa: E402
from motionc.robot import JointLimits, load_robot  # noqa: E402
from motionc.robot.effort import robot_dynamics  # noqa: E402
from motionc.smooth import TORQUE_SHARE, _follow, fd_derivatives, quintic, smooth, spline_knots  # noqa: E402
from motionc.solver.options import SolverOptions  # noqa: E402

RATE = 500.0
GRID = int(os.environ.get("MOTIONC_TOPPRA_GRID", 2))  # toppra gridpoints per frame interval


def measure(q, qd, qdd, lim: JointLimits, dyn, duration0: float, tk=None, q_ik=None) -> dict:
    """Peaks over the limits of the samples (M, n) at RATE; with the times tk at which the output
    passes each IK frame, the largest |q - q_ik| there (rad)."""
    v, a, j = fd_derivatives(q, 1.0 / RATE)
    tau = dyn.inverse(q, qd, qdd)
    b = np.where(tau >= 0, dyn.limits.upper, -dyn.limits.lower)
    tr = np.where(np.isfinite(b), np.abs(tau) / np.maximum(b, 1e-12), 0.0)
    return {"added": (len(q) - 1) / RATE - duration0, "v": float((np.abs(v) / lim.velocity).max()),
            "a": float((np.abs(a) / lim.acceleration).max()), "j": float((np.abs(j) / lim.jerk).max()),
            "tau": float(tr.max()), "pos": float(max(0.0, np.maximum(lim.lower - q, q - lim.upper).max())),
            "dev": deviation(q, tk, q_ik)}


def deviation(q, tk, q_ik) -> float:
    if tk is None:
        return float("nan")
    ts = np.arange(len(q)) / RATE
    inside = tk <= ts[-1]
    qk = np.array([np.interp(tk[inside], ts, q[:, j]) for j in range(q.shape[1])]).T
    return float(np.abs(qk - q_ik[inside]).max())


def ours(t_ik, q_ik, lim, dyn) -> dict:
    t0 = time.perf_counter()
    s = smooth(t_ik, q_ik, lim, RATE, "time-scale", dynamics=dyn)
    el = time.perf_counter() - t0
    return {**measure(s.q, s.qd, s.qdd, lim, dyn, t_ik[-1] - t_ik[0], s.knot_time, q_ik), "s": el}


def toppra_retime(t_ik, q_ik, lim, dyn):
    """toppra's time-optimal parametrisation (s' <= 1) of the reference path: (time function, samples)."""
    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    ta.setup_logging("WARNING")
    t = t_ik - t_ik[0]
    p, _, _ = spline_knots(t, np.clip(q_ik, lim.lower, lim.upper), 0.1, False)
    p = np.clip(p, lim.lower, lim.upper)
    n = p.shape[1]
    path = ta.SplineInterpolator(t, np.column_stack([p, t]), bc_type="natural")
    vl = np.append(lim.velocity, 1.0)
    al = np.append(lim.acceleration, 1e9)
    cons = [constraint.JointVelocityConstraint(np.column_stack([-vl, vl])),
            constraint.JointAccelerationConstraint(np.column_stack([-al, al]))]
    if dyn.limits.limited.any():
        def inv_dyn(q, qd, qdd):
            return np.append(dyn.inverse(q[None, :n], qd[None, :n], qdd[None, :n])[0], 0.0)  # virtual: free

        lo = np.append(np.where(np.isfinite(dyn.limits.lower), dyn.limits.lower, -1e9) * TORQUE_SHARE, -1e9)
        hi = np.append(np.where(np.isfinite(dyn.limits.upper), dyn.limits.upper, 1e9) * TORQUE_SHARE, 1e9)
        cons.append(constraint.JointTorqueConstraint(inv_dyn, np.column_stack([lo, hi]), np.zeros(n + 1),
                                                     constraint.DiscretizationType.Interpolation))
    grid = np.interp(np.arange((len(t) - 1) * GRID + 1) / GRID, np.arange(len(t)), t)  # GRID per frame
    inst = algo.TOPPRA(cons, path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
    traj = None
    for sd0 in (1.0, 0.0):  # the clip's own start speed, else from rest
        traj = inst.compute_trajectory(sd0, 0.0)
        if traj is not None:
            break
    if traj is None:
        raise RuntimeError("toppra found no parametrisation")
    ts = np.arange(int(np.floor(traj.duration * RATE)) + 1) / RATE
    return ts, traj(ts), traj(ts, 1), traj(ts, 2), n


def run_toppra(t_ik, q_ik, lim, dyn) -> tuple[dict, dict]:
    t0 = time.perf_counter()
    ts, Q, Qd, Qdd, n = toppra_retime(t_ik, q_ik, lim, dyn)
    el = time.perf_counter() - t0
    # toppra's timing, Ruckig for jerk: knots at the times toppra reaches each frame (s = t_k)
    t = t_ik - t_ik[0]
    tk = np.interp(t, Q[:, n], ts)
    plain = {**measure(Q[:, :n], Qd[:, :n], Qdd[:, :n], lim, dyn, t[-1], tk, q_ik), "s": el}
    keep = np.concatenate([[True], np.diff(tk) > 1e-9])
    pk, vk, ak = (np.array([np.interp(tk[keep], ts, X[:, j]) for j in range(n)]).T for X in (Q, Qd, Qdd))
    ref = quintic(tk[keep], pk, vk, ak)
    S, _ = _follow(ref, ts, lim, False, np.full(n, 0.002))
    q, qd, qdd = S.rows(0, len(S))
    el2 = time.perf_counter() - t0
    return plain, {**measure(q, qd, qdd, lim, dyn, t[-1], tk, q_ik), "s": el2}


def random_efforts(n_cases: int) -> None:
    from dataclasses import replace

    from motionc.errors import MotioncError

    robot = load_robot("ruina")
    dyn0 = robot_dynamics(robot)
    lo, hi = robot.limits.lower, robot.limits.upper
    for kind in ("sines", "walks"):
        over, broken, refused, peak = 0, 0, 0, 0.0
        for seed in range(n_cases):
            rng = np.random.default_rng(seed)
            n = len(lo)
            lim = JointLimits(lo, hi, rng.uniform(2.0, 30.0, n), rng.uniform(20.0, 500.0, n),
                              10.0 ** rng.uniform(3.0, 5.0, n))
            if kind == "sines":
                N, fps = int(rng.integers(30, 240)), (60.0, 120.0)[seed % 2]
                t = np.arange(N) / fps
                f, ph, amp = rng.uniform(0.2, 3.0, (3, n)), rng.uniform(0, 2 * np.pi, (3, n)), rng.uniform(0, 1, (3, n))
                x = (amp * np.sin(2 * np.pi * f * t[:, None, None] + ph)).sum(1) / np.maximum(amp.sum(0), 1e-9)
                q = (lo + hi) / 2 + x * (hi - lo) / 2 * rng.uniform(0.3, 1.2) + rng.normal(0, 0.002, (N, n))
                head, extra = 1.05, 0.5
            else:
                N, fps = int(rng.integers(10, 90)), (60.0, 120.0)[seed % 2]
                t = np.arange(N) / fps
                q = np.cumsum(rng.normal(0.0, rng.uniform(0.005, 0.08), (N, n)), axis=0) * rng.uniform(0.3, 3.0)
                q = np.clip(q + rng.uniform(lo, hi), lo - 0.3, hi + 0.3)
                head, extra = 1.5, 2.0
            e = np.abs(dyn0.gravity(np.clip(q, lo, hi))).max(axis=0) / TORQUE_SHARE * head + rng.uniform(extra, 20.0, n)
            dyn = replace(dyn0, limits=replace(dyn0.limits, lower=-e, upper=e))
            try:
                s = smooth(t, q, lim, RATE, "time-scale", rest_ends=seed % 3 == 0, dynamics=dyn)
            except MotioncError:
                refused += 1
                continue
            m = measure(s.q, s.qd, s.qdd, lim, dyn, t[-1])
            over += m["tau"] > 1 + 1e-6
            broken += max(m["v"], m["a"], m["j"]) > 1 + 1e-6 or m["pos"] > 0
            peak = max(peak, m["tau"])
        print(f"{kind}: {n_cases} cases, {over} over an effort limit (peak {peak:.2f}x), "
              f"{broken} over a kinematic or position limit, {refused} refused", flush=True)


def main() -> None:
    if sys.argv[1:2] == ["--random"]:
        return random_efforts(int(sys.argv[2]))
    shared = Path(os.environ.get("MOTIONC_SHARED", ROOT.parent / "shared"))
    clips = sorted((shared / "mocap").glob("*.bvh")) + sorted((ROOT / "mocap").glob("*.bvh"))
    robots = ["ruina"] + ([str(ROOT / "tests" / "robots" / "unitree_h1_2_mjcf.toml")]
                         if (shared / "robots").is_dir() else [])
    print("| robot | clip | method | added s | v | a | j | tau | pos over rad | dev from IK rad | compute s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for spec in robots:
        robot = load_robot(spec)
        dyn = robot_dynamics(robot)
        for clip in clips:
            c = compile_clip(clip, robot, SolverOptions.from_robot(robot))
            t_ik, q_ik = c.keypoints.time, c.solution.q
            rows = {"motionc": ours(t_ik, q_ik, robot.limits, dyn)}
            try:
                rows["toppra"], rows["toppra+ruckig"] = run_toppra(t_ik, q_ik, robot.limits, dyn)
            except Exception as exc:  # a failed toppra run is a result of the comparison too
                print(f"| {robot.name} | {clip.stem} | toppra | failed: {str(exc).splitlines()[0]} |")
            for m, r in rows.items():
                print(f"| {robot.name} | {clip.stem} | {m} | {r['added']:.2f} | {r['v']:.2f} | {r['a']:.2f} | "
                      f"{r['j']:.2f} | {r['tau']:.2f} | {r['pos']:.1e} | {r['dev']:.3f} | {r['s']:.2f} |", flush=True)


if __name__ == "__main__":
    main()
