"""Issue 18's acceptance, per robot and shared clip: configs written by `motionc robot init` (no edits).

For each robot (H1-2 MJCF, H1-2 URDF, RB-Y1 from ../shared, each onboarded into a temporary folder,
and the bundled Ruina) and each shared clip: the whole compile (IK solution, no smoothing), its file
re-checked with Pinocchio from the file alone (tests/recompute.py): wrist error to the tracked target
(mean, p99, max), frames with a wrist over 50 mm from the mapped target (eq. 2), joint limit
violations, compile time per frame; then the paper's comparison on the same final targets from the
same start (raw frame loops): HQP elbow error / wrist-only QP elbow error, and both wrist errors;
and the same for whole compiles with each solver (every pass, the global IK included), the wrist
measured against the mapped targets (the tracked ones differ where a pass clamped). Issue 18's "wrist
no worse" reads the last column: the mean over both wrists and every frame of the distance from the
achieved wrist (FK of the IK solution) to the mapped target, HQP compile minus wrist-only QP compile
(same config, clip, start-pose search and passes; only the solver differs).

    MOTIONC_SHARED=../shared nice .venv/bin/python benchmarks/robots.py   # prints the Markdown table

`MOTIONC_BENCH_TREE=/path/to/other/checkout` measures another checkout's code (Ruina only when it
has no `robot init`), for the "no worse than today" rows. `MOTIONC_BENCH_ROBOTS` and
`MOTIONC_BENCH_CLIPS` (comma-separated names as in the table) measure a subset:

    MOTIONC_BENCH_ROBOTS="H1-2 MJCF" MOTIONC_BENCH_CLIPS=cmu_iclone_006_15.bvh python benchmarks/robots.py

`MOTIONC_BENCH_ROBOTS=tiny_humanoid` adds the tests' made-up humanoid (not in the default rows).
`MOTIONC_EXTRA_ROBOTS="NAME=MODEL,..."` adds models that are not in ../shared, each onboarded by
`robot init` like the others (e.g. the URDFs of the example-robot-data wheel, unzipped; not measured
unless set):

    R=/tmp/erd/cmeel.prefix/share/example-robot-data/robots
    MOTIONC_EXTRA_ROBOTS="G1=$R/g1_description/urdf/g1_29dof_rev_1_0.urdf" python benchmarks/robots.py
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(os.environ.get("MOTIONC_BENCH_TREE", Path(__file__).resolve().parent.parent)).resolve()
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # tests.recompute from this checkout
sys.path.insert(0, str(ROOT))  # first: motionc from the measured checkout

import numpy as np  # noqa: E402

from motionc.compiler import compile_clip, to_trajectory  # noqa: E402
from motionc.export.trajectory import write_trajectory  # noqa: E402
from motionc.metrics import achieved_poses, tracking_errors  # noqa: E402
from motionc.robot import SIDES, load_robot  # noqa: E402
from motionc.robot.model import _quiet_stderr  # noqa: E402
from motionc.solver.backends import stepper  # noqa: E402
from motionc.solver.options import SolverOptions  # noqa: E402
from tests.recompute import recompute  # noqa: E402

SHARED_MODELS = {"H1-2 MJCF": "unitree_h1_2/h1_2_handless_nomesh.xml", "H1-2 URDF": "unitree_h1_2/h1_2_handless.urdf",
                 "RB-Y1": "rainbow_rby1/rby1a_1.2_nomesh.xml"}
# measured only when MOTIONC_BENCH_ROBOTS names them: the tests' made-up humanoid (this checkout's file)
EXTRA_MODELS = {"tiny_humanoid": Path(__file__).resolve().parent.parent / "tests" / "robots" / "tiny_humanoid"
                / "tiny_humanoid.xml"}
CLIPS = ["cmu_mb_01_01.bvh", "cmu_max_131_03.bvh", "cmu_iclone_006_15.bvh"]
REPEATS = int(os.environ.get("MOTIONC_BENCH_REPEATS", "1"))


def _extra_models() -> dict[str, Path]:
    """`MOTIONC_EXTRA_ROBOTS`: comma-separated NAME=MODEL pairs (a missing model file stops the run)."""
    out = {}
    if not os.environ.get("MOTIONC_EXTRA_ROBOTS", "").strip():
        print("note: MOTIONC_EXTRA_ROBOTS not set: no robots beyond ../shared and Ruina (docs/benchmarks.md, "
              "\"Unseen humanoids\")", file=sys.stderr)
    for item in filter(None, (w.strip() for w in os.environ.get("MOTIONC_EXTRA_ROBOTS", "").split(","))):
        name, sep, path = item.partition("=")
        if not sep or not Path(path).is_file():
            raise SystemExit(f"MOTIONC_EXTRA_ROBOTS: '{item}' is not NAME=MODEL with an existing model file")
        out[name.strip()] = Path(path)
    return out


def _subset(var: str, names: list[str]) -> list[str]:
    """`names` restricted to the comma-separated list in environment variable `var` (all when unset)."""
    want = [w.strip() for w in os.environ.get(var, "").split(",") if w.strip()]
    unknown = sorted(set(want) - set(names))
    if unknown:
        raise SystemExit(f"{var}: unknown {unknown}; choose from {names}")
    return [n for n in names if not want or n in want]


def robots(shared: Path, work: Path) -> dict:
    extra = _extra_models()
    chosen = _subset("MOTIONC_BENCH_ROBOTS", ["Ruina", *SHARED_MODELS, *EXTRA_MODELS, *extra])
    if not os.environ.get("MOTIONC_BENCH_ROBOTS"):
        chosen = [c for c in chosen if c not in EXTRA_MODELS]
    out = {"Ruina": load_robot("ruina")} if "Ruina" in chosen else {}
    try:
        from motionc.robot.onboard import init_robot
    except ImportError:  # a checkout without `robot init`
        return out
    models = {**{k: shared / "robots" / v for k, v in SHARED_MODELS.items()}, **EXTRA_MODELS, **extra}
    for name, path in models.items():
        if name not in chosen:
            continue
        folder = work / name.replace(" ", "_")
        init_robot(path, folder)
        out[name] = load_robot(folder)
    return out


def measure(robot, clip: Path, work: Path) -> dict:
    opts = SolverOptions.from_robot(robot)
    times, cpu = [], []
    for _ in range(REPEATS):
        t0, c0 = time.perf_counter(), time.process_time()
        c = compile_clip(clip, robot, opts)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    path = write_trajectory(work / f"{robot.name}-{clip.stem}.h5", to_trajectory(c))
    with _quiet_stderr():  # urdfdom complains about unnamed materials
        r = recompute(path)
    w = np.concatenate([r[f"{s}_wrist_pos"] for s in SIDES])
    n = len(r["left_wrist_pos"])
    row = {"frames": n, "wrist_mean_mm": 1e3 * w.mean(), "wrist_p99_mm": 1e3 * np.percentile(w, 99),
           "wrist_max_mm": 1e3 * w.max(), "limit_violation_rad": r["limit_violation"],
           "frames_clamped": c.summary["frames_clamped"], "frames_unreachable": c.summary["frames_unreachable"],
           "compile_s": statistics.median(times), "compile_ms_per_frame": 1e3 * statistics.median(times) / n,
           "compile_cpu_ms_per_frame": 1e3 * statistics.median(cpu) / n}
    if "left_wrist_pos_mapped" in r:
        far = np.maximum(r["left_wrist_pos_mapped"], r["right_wrist_pos_mapped"]) > 0.05
        wm = np.concatenate([r[f"{s}_wrist_pos_mapped"] for s in SIDES])
        row.update({"far_from_mapped_pct": 100.0 * far.mean(), "wrist_mapped_mean_mm": 1e3 * wm.mean()})
    # the paper's comparison on the final targets, same start, raw frame loops
    T = c.targets.packed()
    res = {}
    # the wrist-only QP is the paper's baseline: one QP on the whole wrist pose (position and orientation,
    # `SolverOptions.wrist_only`), whatever the levels (with [wrist position] > [wrist orientation] > ...,
    # solver "qp" alone would solve level 1, the position, and leave the orientation free)
    for name, o in (("hqp", SolverOptions.from_robot(robot, solver="hqp-nullspace")), ("qp", opts.wrist_only())):
        st = stepper(robot, o)
        Q = st.run(c.solution.q_start, T, c.clip.frame_time)
        e = tracking_errors(achieved_poses(st, Q), c.targets)
        res[name] = {k: float(np.concatenate([e[f"{s}_{k}"] for s in SIDES]).mean())
                     for k in ("wrist_pos", "elbow_pos", "wrist_rot")}
    row.update({"hqp_elbow_mm": 1e3 * res["hqp"]["elbow_pos"], "qp_elbow_mm": 1e3 * res["qp"]["elbow_pos"],
                "hqp_wrist_mm": 1e3 * res["hqp"]["wrist_pos"], "qp_wrist_mm": 1e3 * res["qp"]["wrist_pos"],
                "hqp_rot_deg": np.degrees(res["hqp"]["wrist_rot"]), "qp_rot_deg": np.degrees(res["qp"]["wrist_rot"]),
                "frames_elbow_eased": c.summary["frames_elbow_eased"]})
    # and whole compiles (every pass, global IK included): wrist-only QP against the HQP above
    cq = compile_clip(clip, robot, opts.wrist_only())
    row.update({"full_hqp_elbow_mm": 1e3 * c.summary["elbow_pos_err_mean"],
                "full_qp_elbow_mm": 1e3 * cq.summary["elbow_pos_err_mean"],
                "full_hqp_wrist_mm": 1e3 * c.summary["wrist_pos_err_mean"],
                "full_qp_wrist_mm": 1e3 * cq.summary["wrist_pos_err_mean"],
                "full_hqp_wrist_mapped_mm": 1e3 * c.summary.get("wrist_pos_err_mapped_mean", np.nan),
                "full_qp_wrist_mapped_mm": 1e3 * cq.summary.get("wrist_pos_err_mapped_mean", np.nan),
                "full_hqp_wrist_mapped_p99_mm": 1e3 * c.summary.get("wrist_pos_err_mapped_p99", np.nan),
                "full_qp_wrist_mapped_p99_mm": 1e3 * cq.summary.get("wrist_pos_err_mapped_p99", np.nan)})
    return row


def markdown(rows: list[dict]) -> str:
    L = ["| robot | clip | frames | wrist mean / p99 / max mm | >50 mm from mapped | limit viol. rad | clamped | "
         "unreachable | ms/frame (CPU) | loops: HQP/QP elbow mm | loops: HQP/QP wrist mm | loops: HQP/QP wrist deg | "
         "eased | compiles: HQP/QP elbow mm | compiles: HQP/QP wrist to mapped mm (HQP - QP) |",
         "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in rows:
        far = f"{r['far_from_mapped_pct']:.1f} %" if "far_from_mapped_pct" in r else "n/a"
        L.append(f"| {r['robot']} | {r['clip']} | {r['frames']} | {r['wrist_mean_mm']:.3f} / {r['wrist_p99_mm']:.2f} / "
                 f"{r['wrist_max_mm']:.2f} | {far} | {r['limit_violation_rad']:.1e} | {r['frames_clamped']} | "
                 f"{r['frames_unreachable']} | {r['compile_ms_per_frame']:.2f} "
                 f"({r.get('compile_cpu_ms_per_frame', np.nan):.2f}) | "
                 f"{r['hqp_elbow_mm']:.1f} / "
                 f"{r['qp_elbow_mm']:.1f} ({r['hqp_elbow_mm'] / max(r['qp_elbow_mm'], 1e-9):.2f}) | "
                 f"{r['hqp_wrist_mm']:.2f} / {r['qp_wrist_mm']:.2f} | {r['hqp_rot_deg']:.2f} / {r['qp_rot_deg']:.2f} | "
                 f"{r['frames_elbow_eased']} | {r['full_hqp_elbow_mm']:.1f} / "
                 f"{r['full_qp_elbow_mm']:.1f} ({r['full_hqp_elbow_mm'] / max(r['full_qp_elbow_mm'], 1e-9):.2f}) | "
                 f"{r['full_hqp_wrist_mapped_mm']:.2f} / {r['full_qp_wrist_mapped_mm']:.2f} "
                 f"({r['full_hqp_wrist_mapped_mm'] - r['full_qp_wrist_mapped_mm']:+.3f}) |")
    return "\n".join(L)


def bench_robots(shared: Path) -> list[dict]:
    """Every robot x shared clip (`measure`); configs from `robot init` in a temporary folder."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        clips = _subset("MOTIONC_BENCH_CLIPS", CLIPS)
        for rname, robot in robots(shared, work).items():
            for clip in clips:
                row = {"robot": rname, "clip": clip, **measure(robot, shared / "mocap" / clip, work)}
                rows.append(row)
                print(json.dumps(row), file=sys.stderr, flush=True)
    return rows


def main() -> int:
    shared = Path(os.environ.get("MOTIONC_SHARED", ROOT.parent / "shared"))
    if not shared.is_dir():
        print("note: ../shared not found (set MOTIONC_SHARED): nothing to measure")
        return 0
    rows = bench_robots(shared)
    out = Path(__file__).resolve().parent.parent / "outputs" / "bench"
    out.mkdir(parents=True, exist_ok=True)
    (out / f"robots{os.environ.get('MOTIONC_BENCH_TAG', '')}.json").write_text(json.dumps(rows, indent=1))
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
