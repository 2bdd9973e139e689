"""Why the raw frame loop's elbow level does little on some robots and clips (issue 18, "loops" columns).

For one robot and clip (configs from `motionc robot init`, as `benchmarks/robots.py`): the whole HQP
compile gives the final targets and the start pose; the raw HQP frame loop (`hqp-nullspace`, no
passes) runs on them from that start, with the generated C step and with the interpreter (both
compared, the whole loop and step by step from the same configuration). Then, per frame and arm,
at the loop's configuration q_k against frame k's targets (the tracked ones: where wrist first eased an
elbow target, Ruina, the eased one; the headline means are against the retargeted elbows, as
`benchmarks/robots.py`'s):

- `null`: the dimension of the null space of [level-1 rows; the rows of the joints at a position
  limit] in that arm's joints (0: the higher level and the limits leave the elbow no direction);
- `rate`: the largest first-order decrease of the elbow error (m per rad of joint motion) over the
  feasible cone {d : J1 d = 0, d_i >= 0 at a lower limit, d_i <= 0 at an upper} (the norm of the
  projection of the elbow's descent direction onto the cone); `rate_free`: the same without the
  limits (null space of J1 only); `rate2`: the same for the whole level the elbow is in (with the
  wrist orientation, where `robot.toml` merges the two);
- `local`: the elbow error after 40 static HQP iterations from q_k on frame k's targets (no velocity
  limits): what descent from the loop's configuration reaches;
- IPOPT (an independent local optimiser, within `NLP_BOX` of its start): from q_k with level 1's
  error no larger, and from the static HQP's fixed point with level 1 no worse than there;
- `best`: the lowest elbow error over a multi-start static IK (q_k, the calibration pose and random
  configurations inside the limits; 40 iterations each) among the starts whose level-1 error is
  within 1 mm of the loop's; `elbow_at_l2_best`: the elbow of the one with the lowest level-2 error
  among them: what the frame allows at all.

Each arm-frame whose elbow is more than 20 mm off is then classified by `rate2` (the level the elbow
is in: the strict priority trades the elbow only against the tasks of its own level):
  limits      rate2 < 1 mm/rad and rate2_free >= 1 mm/rad: the limits block every descent of that
              level (a local minimum at the limits; `null` = 0 where they leave no direction at all);
  stationary  rate2_free < 1 mm/rad: no descent even without the limits;
  descent     rate2 >= 1 mm/rad: a descent direction the loop has not (yet) taken: a defect if
              `local` and IPOPT go much lower from there, lag behind a nearby optimum if not.
`local`, IPOPT and `best` say how much each class leaves on the table. Also: the loop with 10
iterations per frame and without velocity limits (does it lag?), with the elbow alone on its level
where it shares one (does that level's other task hold it?), failed steps.

    MOTIONC_SHARED=../shared nice .venv/bin/python benchmarks/loop_elbow.py "H1-2 MJCF" cmu_iclone_006_15.bvh
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.robots import robots  # noqa: E402
from motionc.compiler import compile_clip  # noqa: E402
from motionc.metrics import achieved_poses, tracking_errors  # noqa: E402
from motionc.robot import SIDES  # noqa: E402
from motionc.solver.backends import stepper  # noqa: E402
from motionc.solver.options import SolverOptions  # noqa: E402
from motionc.solver.tasks import task_rows  # noqa: E402

LIMIT_TOL = 1e-4  # rad: a joint this close to a position limit counts as on it
RATE_TOL = 1e-3  # m/rad
FAR = 0.02  # m: elbows this far off are classified
STATIC_ITER = 40
STARTS = 12
NLP_EVERY = 5  # IPOPT's independent local check on every 5th frame's far elbows
NLP_BOX = 0.25  # rad: IPOPT stays within this of its start on every joint (local; unboxed, it jumps 2-3.6 rad
# of shoulder yaw or wrist roll into another branch: H1-2 URDF cmu_max_131_03 left frames 185, 330, 450)


def side_rows(st, opts, side: str):
    """CasADi Function (q, t) -> (J1, e1, J2, e2, Je, ee) of one side (gain 1: the actual errors)."""
    T = st.hqp.tasks
    t = ca.SX.sym("t", 30)
    out = []
    for tasks in (opts.levels[0], opts.levels[1] if len(opts.levels) > 1 else ()):
        rows = [task_rows(T, k, side, t, 1.0, opts.orientation_weight) for k in tasks]
        out += [ca.vertcat(*[r[0] for r in rows]), ca.vertcat(*[r[1] for r in rows])] if rows else \
            [ca.SX(0, T.q.shape[0]), ca.SX(0, 1)]
    out += list(task_rows(T, "elbow_position", side, t, 1.0, opts.orientation_weight))
    return ca.Function(f"rows_{side}", [T.q, t], out)


def cone_rate(g, A, at_lo, at_hi, qp) -> float:
    """max g.d over {A d = 0, d_i >= 0 where at_lo, d_i <= 0 where at_hi, |d| <= 1} = |P_C(g)|."""
    n = len(g)
    lbx = np.where(at_lo, 0.0, -np.inf)
    ubx = np.where(at_hi, 0.0, np.inf)
    if A.shape[0]:
        r = qp(h=np.eye(n), g=-g, a=A, lba=np.zeros(A.shape[0]), uba=np.zeros(A.shape[0]), lbx=lbx, ubx=ubx)
    else:
        r = qp(h=np.eye(n), g=-g, lbx=lbx, ubx=ubx)
    return float(np.linalg.norm(np.asarray(r["x"]).ravel()))


def variants(robot, opts, q0, T, dt, targets) -> dict:
    """The HQP loop's elbow and wrist errors (mm, deg; both arms) with more iterations per frame, no velocity
    limits, and the elbow alone on its level: whether the loop lags (iterations, velocity limit), or
    the tasks sharing the elbow's level hold it."""
    out = {}
    runs = [("as_is", opts.iterations, 1.0, opts.levels), ("10_iterations", 10, 1.0, opts.levels),
            ("no_velocity_limit", opts.iterations, 1e6, opts.levels),
            ("10_iterations_no_velocity_limit", 10, 1e6, opts.levels)]
    lv = [i for i, g in enumerate(opts.levels) if "elbow_position" in g]
    if lv and len(opts.levels[lv[0]]) > 1:  # the elbow shares its level: also with the elbow alone there
        i = lv[0]
        rest = tuple(t for t in opts.levels[i] if t != "elbow_position")
        runs.append(("elbow_alone_on_its_level", opts.iterations, 1.0,
                     (*opts.levels[:i], ("elbow_position",), rest, *opts.levels[i + 1:])))
    for name, it, vs, levels in runs:
        st = stepper(robot, replace(opts, iterations=it, levels=levels))
        e = tracking_errors(achieved_poses(st, st.run(q0, T, dt, vs)), targets)
        out[name] = {k: 1e3 * float(np.concatenate([e[f"{s}_{k}"] for s in SIDES]).mean())
                     for k in ("elbow_pos", "wrist_pos")}
        out[name]["wrist_rot_deg"] = float(np.degrees(np.concatenate([e[f"{s}_wrist_rot"] for s in SIDES]).mean()))
    return out


def local_nlp(f, n: int, idx: list[int]):
    """IPOPT from q_k over one arm's joints: min |level-2 error|^2 with level 1's error no larger than at
    q_k and the position limits: an independent local optimum (not the HQP's machinery)."""
    x, pq, pt, cap = ca.SX.sym("x", len(idx)), ca.SX.sym("q", n), ca.SX.sym("t", 30), ca.SX.sym("cap")
    qf = ca.vertcat(*[x[idx.index(i)] if i in idx else pq[i] for i in range(n)])
    _, e1, _, e2, _, _ = f(qf, pt)
    nlp = {"x": x, "p": ca.vertcat(pq, pt, cap), "f": ca.sumsqr(e2), "g": ca.sumsqr(e1) - cap}
    return ca.nlpsol("local", "ipopt", nlp, {"ipopt.print_level": 0, "print_time": False,
                                             "ipopt.max_iter": 200, "ipopt.tol": 1e-10})


def analyse(robot, clip: Path) -> dict:
    opts = SolverOptions.from_robot(robot, solver="hqp-nullspace")
    t0 = time.perf_counter()
    c = compile_clip(clip, robot, SolverOptions.from_robot(robot))
    T, q0, dt = c.targets.packed(), c.solution.q_start, c.clip.frame_time
    st, si = stepper(robot, opts), stepper(robot, opts, "interpreted")
    Q = st.run(q0, T, dt)
    failed = int(st.last_failed.sum())
    Qi = si.run(q0, T, dt)
    prev = np.vstack([q0, Q[:-1]])
    step_diff = 0.0
    for k in range(len(T)):  # the generated step against the interpreter from the same configuration
        a = np.asarray(st.step(prev[k], T[k], dt, 1.0)[0]).ravel()
        b = np.asarray(si.step(prev[k], T[k], dt, 1.0)[0]).ravel()
        step_diff = max(step_diff, float(np.abs(a - b).max()))
    e = tracking_errors(achieved_poses(st, Q), c.targets)
    qp_opts = opts.wrist_only()
    sq = stepper(robot, qp_opts)
    eq = tracking_errors(achieved_poses(sq, sq.run(q0, T, dt)), c.targets)
    lo, hi, vmax = robot.limits.lower, robot.limits.upper, robot.limits.velocity
    names = robot.joint_names
    # static descent from the loop's configuration, and a multi-start, on each frame's targets
    N = len(T)
    Tl = np.repeat(T[:, None, :], STATIC_ITER, axis=1)
    Q_local = st.run_last(Q, np.ascontiguousarray(Tl), 1.0, 1e6)
    rng = np.random.default_rng(0)
    seeds = np.concatenate([Q[:, None], np.broadcast_to(robot.q_calibration, (N, 1, robot.nq)),
                            rng.uniform(lo, hi, (N, STARTS - 2, robot.nq))], axis=1)
    Qm = st.run_last(seeds.reshape(-1, robot.nq), np.repeat(Tl, STARTS, axis=0), 1.0, 1e6).reshape(N, STARTS, -1)
    e_local = tracking_errors(achieved_poses(st, Q_local), c.targets)
    pm = achieved_poses(st, Qm.reshape(-1, robot.nq))
    out = {"robot": robot.name, "clip": clip.name, "frames": N, "elbow_hqp_mm": {}, "elbow_qp_mm": {},
           "loop_c_vs_interp_rad": float(np.abs(Q - Qi).max()), "step_c_vs_interp_rad": step_diff,
           "failed_steps": failed, "variants_elbow_mm": variants(robot, opts, q0, T, dt, c.targets),
           "levels": [list(lv) for lv in opts.levels]}
    qp_cache, nlps = {}, {}
    margin = st.clearance(Q) if st.has_clearance else None  # m, smallest d - d_safe over the pairs
    per = []
    for s in SIDES:
        idx = [names.index(j) for j in robot.arms[s].joints]
        f = side_rows(si, opts, s)
        lv2_has_orient = any("orientation" in k for k in (opts.levels[1] if len(opts.levels) > 1 else ()))
        # the multi-start's elbow and wrist errors of this side, per frame and start
        ep = pm[f"{s}_elbow_pos"].reshape(N, STARTS, 3)
        te = c.targets.tracked_elbow[s][:, None]
        ee_m = np.linalg.norm(ep - te, axis=2)
        fm = f.map(N * STARTS)(Qm.reshape(-1, robot.nq).T, np.repeat(T, STARTS, axis=0).T)
        l2_m = np.linalg.norm(np.asarray(fm[3]), axis=0).reshape(N, STARTS)  # level 2's error
        l1_m = np.linalg.norm(np.asarray(fm[1]), axis=0).reshape(N, STARTS)  # level 1's (as the stack weighs it)
        fl = f.map(N)(Q_local.T, T.T)
        l2_local = np.linalg.norm(np.asarray(fl[3]), axis=0)
        el_local = np.linalg.norm(np.asarray(fl[5]), axis=0)  # against the tracked elbow, as `elbow` and `best`
        for k in range(N):
            q = Q[k]
            J1, e1, J2, e2, Je, ee = (np.asarray(x) for x in f(q, T[k]))
            J1, J2, Je = J1[:, idx], J2[:, idx], Je[:, idx]
            ee = ee.ravel()
            e_el = float(np.linalg.norm(ee))
            at_lo = q[idx] - lo[idx] <= LIMIT_TOL
            at_hi = hi[idx] - q[idx] <= LIMIT_TOL
            act = at_lo | at_hi
            A = np.vstack([J1, np.eye(len(idx))[act]])
            sv = np.linalg.svd(A, compute_uv=False)
            sv1 = np.linalg.svd(J1, compute_uv=False)
            rank = int((sv > 1e-6 * max(sv.max(), 1e-12)).sum())
            null = len(idx) - rank
            key = (len(idx), J1.shape[0])
            if key not in qp_cache:
                qp_cache[key] = ca.conic(f"cone_{key[0]}_{key[1]}", "qpoases",
                                         {"h": ca.Sparsity.dense(key[0], key[0]),
                                          "a": ca.Sparsity.dense(key[1], key[0])},
                                         {"printLevel": "none", "error_on_fail": False})
            qpk = qp_cache[key]
            g = Je.T @ ee / max(e_el, 1e-12)
            rate = cone_rate(g, J1, at_lo, at_hi, qpk)
            rate_free = cone_rate(g, J1, np.zeros_like(at_lo), np.zeros_like(at_hi), qpk)
            e2v = e2.ravel()
            n2 = float(np.linalg.norm(e2v))
            g2 = J2.T @ e2v / max(n2, 1e-12)
            rate2 = cone_rate(g2, J1, at_lo, at_hi, qpk) if n2 > 0 else 0.0
            rate2_free = cone_rate(g2, J1, np.zeros_like(at_lo), np.zeros_like(at_hi), qpk) if n2 > 0 else 0.0
            w_loop = float(e[f"{s}_wrist_pos"][k])
            ok = l1_m[k] <= float(np.linalg.norm(e1)) + 1e-3  # level 1 no worse than the loop's (+ 1 mm)
            best = float(ee_m[k][ok].min()) if ok.any() else np.nan
            jb = int(np.flatnonzero(ok)[np.argmin(l2_m[k][ok])]) if ok.any() else 0
            vel = np.abs(Q[k, idx] - (Q[k - 1, idx] if k else q0[idx])) >= vmax[idx] * dt * (1 - 1e-6)
            nlp = nlp_fix = None
            if e_el > FAR and k % NLP_EVERY == 0:
                solver = nlps.setdefault(s, local_nlp(f, robot.nq, idx))
                cap = float(np.sum(np.asarray(e1) ** 2)) + 1e-10
                r = solver(x0=q[idx], p=np.r_[q, T[k], cap], lbx=np.maximum(lo[idx], q[idx] - NLP_BOX),
                           ubx=np.minimum(hi[idx], q[idx] + NLP_BOX), lbg=-np.inf, ubg=0.0)
                nlp = float(np.sqrt(float(r["f"])))
                # from the static HQP's fixed point, level 1 held to the error it reached there: if IPOPT
                # lowers level 2 from there, the HQP's lower level stopped short of its optimum
                ql = Q_local[k]
                _, e1l, _, e2l, _, _ = (np.asarray(x) for x in f(ql, T[k]))
                r = solver(x0=ql[idx], p=np.r_[ql, T[k], float(np.sum(e1l ** 2)) + 1e-10],
                           lbx=np.maximum(lo[idx], ql[idx] - NLP_BOX), ubx=np.minimum(hi[idx], ql[idx] + NLP_BOX),
                           lbg=-np.inf, ubg=0.0)
                nlp_fix = (float(np.linalg.norm(e2l)), float(np.sqrt(float(r["f"]))))
            per.append({"side": s, "k": k, "l2_nlp": nlp, "l2_fix_nlp": nlp_fix,
                        "elbow": e_el, "wrist": w_loop, "null": null, "rate": rate,
                        "rate_free": rate_free, "rate2": rate2, "rate2_free": rate2_free,
                        "l2": n2, "l2_local": float(l2_local[k]), "l2_best": float(l2_m[k, jb]),
                        "elbow_at_l2_best": float(ee_m[k, jb]), "local": float(el_local[k]),
                        "local_wrist": float(e_local[f"{s}_wrist_pos"][k]), "best": best,
                        "at_limit": [names[idx[i]] for i in np.flatnonzero(act)],
                        "vel_bound": int(vel.sum()),
                        "j1_rank_deficient": bool(sv1.min() < 1e-6 * sv1.max()),
                        "j1_cond": float(sv1.max() / max(sv1.min(), 1e-300)),
                        "clearance": float(margin[k]) if margin is not None else None,
                        "orient_in_level2": lv2_has_orient})
        out["elbow_hqp_mm"][s] = 1e3 * float(e[f"{s}_elbow_pos"].mean())
        out["elbow_qp_mm"][s] = 1e3 * float(eq[f"{s}_elbow_pos"].mean())
    out["seconds"] = time.perf_counter() - t0
    return out, per


def nlp_pair(sel: list[dict]) -> list[float]:
    """Mean level-2 error at the loop's configuration and at IPOPT's local optimum from it, the sampled
    arm-frames, and how many."""
    s = [p for p in sel if p["l2_nlp"] is not None]
    if not s:
        return []
    return [float(np.mean([p["l2"] for p in s])), float(np.mean([p["l2_nlp"] for p in s])), len(s)]


def fix_pair(sel: list[dict]) -> list[float]:
    """Mean level-2 error at the static HQP's fixed point and at IPOPT's optimum from there (level 1 no
    worse), and the share of sampled arm-frames where IPOPT is more than 5 % (and 1 mm) lower."""
    s = [p["l2_fix_nlp"] for p in sel if p["l2_fix_nlp"] is not None]
    if not s:
        return []
    a, b = np.array(s).T
    return [float(a.mean()), float(b.mean()), float(100.0 * np.mean((b < 0.95 * a) & (a - b > 1e-3))), len(s)]


def summary(out: dict, per: list[dict]) -> dict:
    far = [p for p in per if p["elbow"] > FAR]
    n_all = len(per)

    def cls(p):  # by the level the elbow is in (with the orientation where merged)
        if p["rate2"] >= RATE_TOL:
            return "descent"
        return "limits" if p["rate2_free"] >= RATE_TOL else "stationary"

    res = {"wrist_mm": {sd: 1e3 * float(np.mean([p["wrist"] for p in per if p["side"] == sd])) for sd in SIDES},
           "far_by_side": {sd: sum(p["side"] == sd for p in far) for sd in SIDES},
           "arm_frames": n_all,
           # every arm-frame's elbow (mm): the loop, static descent from it, the multi-start at its best level 2
           "elbow_loop_local_best_mm": [1e3 * float(np.mean([p[k] for p in per]))
                                        for k in ("elbow", "local", "elbow_at_l2_best")],
           "far": len(far), "elbow_mean_mm": 1e3 * np.mean([p["elbow"] for p in per]),
           "null_empty_pct_all": 100.0 * np.mean([p["null"] == 0 for p in per]),
           "at_limit_pct_all": 100.0 * np.mean([bool(p["at_limit"]) for p in per]),
           "vel_bound_pct_all": 100.0 * np.mean([p["vel_bound"] > 0 for p in per]),
           "j1_rank_deficient_all": int(sum(p["j1_rank_deficient"] for p in per)),
           "j1_cond_over_1e3_all": int(sum(p["j1_cond"] > 1e3 for p in per))}
    for name in ("limits", "stationary", "descent"):
        sel = [p for p in far if cls(p) == name]
        d = {"n": len(sel), "pct_of_far": 100.0 * len(sel) / max(len(far), 1)}
        if sel:
            d.update({"elbow_mm": 1e3 * np.mean([p["elbow"] for p in sel]),
                      "local_mm": 1e3 * np.mean([p["local"] for p in sel]),
                      "best_mm": 1e3 * np.nanmean([p["best"] for p in sel]),
                      "level2_loop_local_best": [float(np.mean([p[k] for p in sel]))
                                                 for k in ("l2", "l2_local", "l2_best")],
                      "elbow_at_level2_best_mm": 1e3 * float(np.mean([p["elbow_at_l2_best"] for p in sel])),
                      "elbow_rate_ge_tol": int(sum(p["rate"] >= RATE_TOL for p in sel)),
                      "nlp_sample_level2_loop_nlp": nlp_pair(sel),
                      "nlp_from_fixed_point_level2_hqp_nlp": fix_pair(sel),
                      "share_of_elbow_sum_pct": 100.0 * sum(p["elbow"] for p in sel) / sum(p["elbow"] for p in per),
                      "null_empty": int(sum(p["null"] == 0 for p in sel)),
                      "collision_active": int(sum(p["clearance"] is not None and p["clearance"] <= 1e-3
                                                  for p in sel)),
                      "rate_mm_per_rad_median": 1e3 * float(np.median([p["rate"] for p in sel])),
                      "rate2_mm_per_rad_median": 1e3 * float(np.median([p["rate2"] for p in sel]))})
            joints = {}
            for p in sel:
                for j in p["at_limit"]:
                    joints[j] = joints.get(j, 0) + 1
            d["joints_at_limit"] = dict(sorted(joints.items(), key=lambda x: -x[1])[:6])
        res[name] = d
    return res


def markdown_row(out: dict, rname: str) -> str:
    """One row of docs/benchmarks.md's table of this analysis."""
    S, h, q, v = out["summary"], out["elbow_hqp_mm"], out["elbow_qp_mm"], out["variants_elbow_mm"]
    lim, des = S["limits"], S["descent"]

    def cls(d):
        if not d["n"]:
            return "0"
        return (f"{d['pct_of_far']:.0f} % ({d['null_empty']}): {d['elbow_mm']:.0f} / {d['local_mm']:.0f} / "
                f"{d['best_mm']:.0f}")

    top = ", ".join(f"{j} {n}" for j, n in list(lim.get("joints_at_limit", {}).items())[:2])
    return (f"| {rname} | {out['clip'].removesuffix('.bvh')} | " + " / ".join(
        f"{h[sd]:.0f} vs {q[sd]:.0f} ({S['wrist_mm'][sd]:.1f})" for sd in SIDES)
        + f" | {out['failed_steps']} / {out['step_c_vs_interp_rad']:.0e} | {S['far']} of {S['arm_frames']} | "
        f"{cls(lim)} | {cls(des)} | {S['stationary']['n']} | {top} | "
        + " / ".join(f"{x:.0f}" for x in S["elbow_loop_local_best_mm"]) + " | "
        + " / ".join(f"{v[k]['elbow_pos']:.0f}" for k in ("as_is", "10_iterations", "no_velocity_limit")) + " |")


def main() -> int:
    shared = Path(os.environ.get("MOTIONC_SHARED", "../shared"))
    rname, clip = sys.argv[1], sys.argv[2]
    os.environ["MOTIONC_BENCH_ROBOTS"] = rname
    with tempfile.TemporaryDirectory() as tmp:
        robot = robots(shared, Path(tmp))[rname]
        out, per = analyse(robot, shared / "mocap" / clip)
    out["summary"] = summary(out, per)
    print(json.dumps(out, indent=1, default=float))
    print(markdown_row(out, rname))
    dest = Path(os.environ.get("MOTIONC_LOOP_DUMP", ""))
    if dest.name:
        dest.write_text(json.dumps(per, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
