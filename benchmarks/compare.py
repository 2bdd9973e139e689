"""The paper's comparison (METHOD.md): our four solvers, and mink and pink, on the same targets.

For each clip the targets come once from the default pipeline (hqp-nullspace, with its reachability
clamps); every solver then starts from the same configuration and tracks the same targets with the
same hard limits (joint positions, velocities per frame) and the same 2 iterations per frame. Errors
are measured against those targets. Per-frame times are the frame loop alone: our compiled C step
and CasADi's interpreter; mink and pink as their Python APIs run (one `solve_ik` + integrate per
iteration, daqp as their QP solver).
"""

from __future__ import annotations

import statistics
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from motionc.compiler import compile_clip
from motionc.metrics import achieved_poses, tracking_errors
from motionc.robot import SIDES
from motionc.solver.backends import CompiledStepper, InterpretedStepper
from motionc.solver.options import SOLVERS, SolverOptions

ITERATIONS = 2


def _errors(robot, stepper, Q, targets) -> dict:
    e = tracking_errors(achieved_poses(stepper, Q), targets)
    w = np.concatenate([e[f"{s}_wrist_pos"] for s in SIDES])
    el = np.concatenate([e[f"{s}_elbow_pos"] for s in SIDES])
    o = np.concatenate([e[f"{s}_wrist_rot"] for s in SIDES])
    lo, hi = robot.limits.lower, robot.limits.upper
    return {"wrist_max_cm": float(w.max() * 100), "wrist_mean_cm": float(w.mean() * 100),
            "elbow_max_cm": float(el.max() * 100), "elbow_mean_cm": float(el.mean() * 100),
            "wrist_rot_mean_deg": float(np.degrees(o.mean())),
            "limit_violation_rad": float(max(0.0, (lo - Q).max(), (Q - hi).max()))}


def _time(fn, repeats) -> tuple[float, object]:
    ts, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


def _world_targets(robot, targets, k):
    """World-frame SE3 targets of frame k (root frame is fixed in the world)."""
    import pinocchio as pin

    d = robot.model.createData()
    pin.framesForwardKinematics(robot.model, d, robot.q_calibration)
    T_root = d.oMf[robot.model.getFrameId(robot.root_frame)]
    out = {}
    for s in SIDES:
        out[f"{s}_wrist"] = T_root * pin.SE3(targets.wrist_rot[s][k], targets.wrist_pos[s][k])
        out[f"{s}_elbow"] = T_root * pin.SE3(np.eye(3), targets.elbow_pos[s][k])
    return out


def run_pink(robot, targets, q0, dt, vs_weights):
    import pink
    from pink.tasks import FrameTask

    model = robot.model.copy()
    model.velocityLimit = robot.limits.velocity.copy()
    data = model.createData()
    conf = pink.Configuration(model, data, q0.copy())
    wo, we = vs_weights
    tasks = {}
    for s in SIDES:
        a = robot.arms[s]
        tasks[f"{s}_wrist"] = FrameTask(a.wrist_frame, position_cost=1.0, orientation_cost=wo)
        tasks[f"{s}_elbow"] = FrameTask(a.elbow_frame, position_cost=we, orientation_cost=0.0)
    N = len(targets.clamped)
    world = [_world_targets(robot, targets, k) for k in range(N)]
    Q = np.empty((N, model.nq))

    def loop():
        conf.update(q0.copy())
        for k in range(N):
            for name, t in tasks.items():
                t.set_target(world[k][name])
            for _ in range(ITERATIONS):
                v = pink.solve_ik(conf, list(tasks.values()), dt / ITERATIONS, solver="daqp", damping=1e-6)
                conf.integrate_inplace(v, dt / ITERATIONS)
            Q[k] = conf.q
        return Q.copy()

    return loop


def _mink_model(robot, tmp: Path):
    """The robot's MJCF with the locked joints removed (Ruina locks them at 0: same kinematics)."""
    import mujoco

    if any(abs(v) > 0 for v in robot.locked.values()):
        raise RuntimeError("mink comparison needs locked joints at 0")
    tree = ET.parse(robot.model_file)
    root = tree.getroot()
    for parent in root.iter():
        for child in list(parent):
            if child.tag == "joint" and child.get("name") in robot.locked:
                parent.remove(child)
            if child.tag == "position" and child.get("joint") in robot.locked:
                parent.remove(child)
    p = tmp / "mink_model.xml"
    tree.write(p)
    return mujoco.MjModel.from_xml_path(str(p))


def run_mink(robot, targets, q0, dt, weights, tmp: Path):
    import mink
    import mujoco

    model = _mink_model(robot, tmp)
    conf = mink.Configuration(model)
    adr = np.array([model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)]
                    for n in robot.joint_names])
    wo, we = weights
    tasks = {}
    for s in SIDES:
        a = robot.arms[s]
        tasks[f"{s}_wrist"] = mink.FrameTask(a.wrist_frame, "body", position_cost=1.0, orientation_cost=wo)
        tasks[f"{s}_elbow"] = mink.FrameTask(a.elbow_frame, "body", position_cost=we, orientation_cost=0.0)
    limits = [mink.ConfigurationLimit(model),
              mink.VelocityLimit(model, {n: float(v) for n, v in zip(robot.joint_names, robot.limits.velocity,
                                                                       strict=True)})]
    N = len(targets.clamped)
    world = [_world_targets(robot, targets, k) for k in range(N)]
    se3 = [{n: mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(T.rotation), T.translation)
            for n, T in w.items()} for w in world]
    Q = np.empty((N, len(adr)))

    def loop():
        q = model.qpos0.copy()
        q[adr] = q0
        conf.update(q)
        for k in range(N):
            for name, t in tasks.items():
                t.set_target(se3[k][name])
            for _ in range(ITERATIONS):
                v = mink.solve_ik(conf, list(tasks.values()), dt / ITERATIONS, solver="daqp", damping=1e-6,
                                  limits=limits)
                conf.integrate_inplace(v, dt / ITERATIONS)
            Q[k] = conf.q[adr]
        return Q.copy()

    return loop


def compare_clip(robot, clip: Path, repeats: int = 3, peers: bool = True) -> dict:
    base = SolverOptions.from_robot(robot)
    ref = compile_clip(clip, robot, base)
    targets = ref.targets
    T = targets.packed()
    q0, dt, N = ref.solution.q_start, ref.clip.frame_time, T.shape[0]
    rows = {}
    for solver in SOLVERS:
        opts = SolverOptions.from_robot(robot, solver=solver)
        comp = CompiledStepper(robot, opts)
        t_c, Q = _time(lambda c=comp: c.run(q0, T, dt), repeats)
        interp = InterpretedStepper(robot, opts)
        t_i, Qi = _time(lambda s=interp: s.run(q0, T, dt), 1)
        rows[solver] = {**_errors(robot, comp, Q, targets), "us_per_frame_compiled": t_c / N * 1e6,
                        "us_per_frame_interpreted": t_i / N * 1e6,
                        "compiled_equals_interpreted": bool(np.abs(Q - Qi).max() < 1e-9)}
    if peers:
        weights = (base.orientation_weight, base.elbow_weight)
        stepper = CompiledStepper(robot, base)
        try:
            loop = run_pink(robot, targets, q0, dt, weights)
            t_p, Q = _time(loop, 1)
            rows["pink"] = {**_errors(robot, stepper, Q, targets), "us_per_frame_compiled": t_p / N * 1e6}
        except ImportError as exc:
            rows["pink"] = {"error": f"not installed ({exc.name}); pip install -e .[bench]"}
        try:
            with tempfile.TemporaryDirectory() as d:
                loop = run_mink(robot, targets, q0, dt, weights, Path(d))
                t_m, Q = _time(loop, 1)
            rows["mink"] = {**_errors(robot, stepper, Q, targets), "us_per_frame_compiled": t_m / N * 1e6}
        except ImportError as exc:
            rows["mink"] = {"error": f"not installed ({exc.name}); pip install -e .[bench]"}
    return {"clip": clip.name, "frames": N, "solvers": rows, "frames_elbow_eased": ref.summary["frames_elbow_eased"]}


def markdown(results: list[dict]) -> str:
    lines = ["| clip | solver | wrist max / mean (cm) | elbow max / mean (cm) | wrist rot mean (deg) | "
             "us/frame compiled | us/frame interpreted | vs ours (compiled) |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in results:
        ours = r["solvers"]["hqp-nullspace"]["us_per_frame_compiled"]
        for name, s in r["solvers"].items():
            if "error" in s:
                lines.append(f"| {r['clip']} | {name} | {s['error']} | | | | | |")
                continue
            interp = f"{s['us_per_frame_interpreted']:.0f}" if "us_per_frame_interpreted" in s else "-"
            ratio = f"{s['us_per_frame_compiled'] / ours:.0f}x" if name in ("mink", "pink") else ""
            lines.append(f"| {r['clip']} | {name} | {s['wrist_max_cm']:.2f} / {s['wrist_mean_cm']:.3f} | "
                         f"{s['elbow_max_cm']:.2f} / {s['elbow_mean_cm']:.2f} | {s['wrist_rot_mean_deg']:.3f} | "
                         f"{s['us_per_frame_compiled']:.1f} | {interp} | {ratio} |")
    return "\n".join(lines)


def criteria(results: list[dict]) -> str:
    """Issue 6's acceptance per clip: hqp-nullspace's wrist error no worse than qp's (at a resolution of
    0.01 mm for the mean, 0.05 mm for the max, 0.01 deg for the orientation mean), elbow clearly lower."""
    lines = ["| clip | wrist mean hqp / qp (mm) | wrist max hqp / qp (mm) | rot mean hqp / qp (deg) | "
             "elbow mean hqp / qp (cm) | elbow targets eased (frames) | wrist no worse, elbow lower |",
             "| --- | ---: | ---: | ---: | ---: | ---: | --- |"]
    for r in results:
        h, q = r["solvers"]["hqp-nullspace"], r["solvers"]["qp"]
        ok = (h["wrist_mean_cm"] <= q["wrist_mean_cm"] + 1e-3 and h["wrist_max_cm"] <= q["wrist_max_cm"] + 5e-3
              and h["wrist_rot_mean_deg"] <= q["wrist_rot_mean_deg"] + 0.01
              and h["elbow_mean_cm"] < 0.5 * q["elbow_mean_cm"])
        lines.append(f"| {r['clip']} | {h['wrist_mean_cm'] * 10:.4f} / {q['wrist_mean_cm'] * 10:.4f} | "
                     f"{h['wrist_max_cm'] * 10:.3f} / {q['wrist_max_cm'] * 10:.3f} | "
                     f"{h['wrist_rot_mean_deg']:.4f} / {q['wrist_rot_mean_deg']:.4f} | "
                     f"{h['elbow_mean_cm']:.2f} / {q['elbow_mean_cm']:.2f} | {r['frames_elbow_eased']} | "
                     f"{'yes' if ok else 'NO'} |")
    return "\n".join(lines)


def charts(results: list[dict], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [n for n in results[0]["solvers"] if "error" not in results[0]["solvers"][n]]
    files = []
    for metric, label in (("elbow_mean_cm", "elbow error mean (cm)"), ("wrist_mean_cm", "wrist error mean (cm)"),
                          ("us_per_frame_compiled", "time per frame (us, log)")):
        fig, ax = plt.subplots(figsize=(10, 4))
        w = 0.8 / len(names)
        for i, n in enumerate(names):
            vals = [r["solvers"][n].get(metric, np.nan) for r in results]
            ax.bar(np.arange(len(results)) + i * w, vals, w, label=n)
        ax.set_xticks(np.arange(len(results)) + 0.4 - w / 2, [r["clip"] for r in results], fontsize=8)
        ax.set_ylabel(label)
        if metric.startswith("us"):
            ax.set_yscale("log")
        ax.legend(fontsize=8)
        fig.tight_layout()
        p = out / f"compare_{metric}.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        files.append(p)
    return files


