"""`make bench`: speed of the whole compile and of the per-frame HQP step. Medians over repeats.

Runs pinned to one core. Writes outputs/bench/bench.json and prints Markdown tables:
1. whole `compile_clip` + write (parse, retarget, solve, write) per clip, compiled (cached build)
   and interpreted backends;
2. the HQP step timed in C over a whole clip (the embeddable bundle's example program);
3. one-off generation plus compilation of the step (fresh cache);
4. the whole compile with the robot's default self-collision avoidance against without it
   (`benchmarks/run.py avoidance` runs only this entry).
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / 'benchmarks'))

from motionc.compiler import compile_clip, to_trajectory  # noqa: E402
from motionc.export.trajectory import write_trajectory  # noqa: E402
from motionc.robot import load_robot  # noqa: E402
from motionc.solver.options import SolverOptions  # noqa: E402

REPEATS = int(os.environ.get("MOTIONC_BENCH_REPEATS", "7"))


def machine() -> dict:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores_online": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform(), "pinned_to_one_core": hasattr(os, "sched_setaffinity")}


def shared_dir() -> Path | None:
    p = Path(os.environ.get("MOTIONC_SHARED", ROOT.parent / "shared"))
    return p if p.is_dir() else None


def bench_compile(robot, clip: Path, out_dir: Path, backend: str) -> dict:
    opts = SolverOptions.from_robot(robot)
    compile_clip(clip, robot, opts, backend=backend)  # warm-up: caches (workspace, build), imports
    totals, solves, n = [], [], 0
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        c = compile_clip(clip, robot, opts, backend=backend)
        write_trajectory(out_dir / f"{clip.stem}.h5", to_trajectory(c))
        totals.append(time.perf_counter() - t0)
        solves.append(c.timings["solve_s"])
        n = c.summary["frames"]
    med = statistics.median(totals)
    return {"clip": clip.name, "backend": backend, "frames": n, "repeats": REPEATS, "total_s_median": med,
            "frames_per_s": n / med, "solve_s_median": statistics.median(solves), "total_s_all": totals}


def bench_c_step(clip: Path, work: Path) -> dict | None:
    """The bundle's example: median over whole-clip runs, timed inside C."""
    if shutil.which("cmake") is None:
        return None
    b = work / "bundle"
    subprocess.run([sys.executable, "-m", "motionc.cli", "codegen", "-o", str(b), "--clip", str(clip), "--force"],
                   check=True, capture_output=True, cwd=ROOT)
    subprocess.run(["cmake", "-S", str(b), "-B", str(work / "build")], check=True, capture_output=True)
    subprocess.run(["cmake", "--build", str(work / "build")], check=True, capture_output=True)
    from motionc.sources.bvh import read_bvh

    dt = read_bvh(clip).frame_time
    r = subprocess.run([str(work / "build" / "motionc_example"), str(b / "targets.csv"), str(b / "q0.csv"), repr(dt),
                        str(work / "q.csv"), str(max(REPEATS, 9))], capture_output=True, text=True, check=True)
    us = float(r.stderr.split("time per frame")[1].split("us")[0])
    frames = int(r.stderr.split("frames")[1].split()[0])
    return {"clip": clip.name, "frames": frames, "us_per_frame_median": us, "runs": max(REPEATS, 9)}


def bench_smooth(robot, clip: Path) -> dict:
    """One minute of 120 Hz data for 14 joints resampled to 500 Hz with limits, both policies."""
    import numpy as np

    from motionc.smooth import smooth

    c = compile_clip(clip, robot, SolverOptions.from_robot(robot))
    q = c.solution.q
    reps = int(np.ceil(7200 / len(q)))
    q = np.concatenate([q if k % 2 == 0 else q[::-1] for k in range(reps)])[:7200]  # mirrored: no jumps
    t = np.arange(len(q)) / 120.0
    out = {"frames": len(q), "rate_in": 120.0, "rate_out": 500.0, "joints": q.shape[1]}
    for policy in ("time-scale", "track"):
        times = []
        for _ in range(REPEATS):
            t0 = time.perf_counter()
            s = smooth(t, q, robot.limits, 500.0, policy)
            times.append(time.perf_counter() - t0)
        out[policy] = {"seconds_median": statistics.median(times), "samples": len(s.time),
                       "time_added_s": s.time_added, "ruckig_fraction": s.ruckig_fraction}
    return out


def bench_codegen(robot) -> dict:
    """Generation plus compilation into an empty cache, median of 3."""
    from motionc.solver.backends import CompiledStepper

    times = []
    for _ in range(3):
        with tempfile.TemporaryDirectory() as d:
            os.environ["MOTIONC_CACHE"] = d
            t0 = time.perf_counter()
            s = CompiledStepper(robot, SolverOptions.from_robot(robot))
            times.append(time.perf_counter() - t0)
            assert not s.build.cached
    os.environ.pop("MOTIONC_CACHE", None)
    return {"seconds_median": statistics.median(times), "seconds_all": times}


def bench_collision(robot, clips: list[Path], work: Path, counted: tuple[str, ...]) -> list[dict]:
    """Per-frame cost of self-collision avoidance: the compiled frame loop with and without it, on the
    same targets and start (the pipeline's, avoidance on). Wall clock: medians of 15 interleaved runs.
    Where valgrind is installed, also callgrind's instruction count per frame for the clips in
    `counted` (deterministic: this machine's clock rate wanders)."""
    import struct

    import numpy as np

    from motionc.solver.backends import CompiledStepper

    steppers = {on: CompiledStepper(robot, SolverOptions.from_robot(robot, collision=on)) for on in (False, True)}
    drv = None
    if shutil.which("valgrind") and shutil.which("cc"):
        drv = work / "run_clip"
        subprocess.run(["cc", "-O2", "-o", str(drv), str(ROOT / "benchmarks" / "run_clip.c"), "-ldl"], check=True)
    out = []
    for clip in clips:
        c = compile_clip(clip, robot, SolverOptions.from_robot(robot, collision=True))
        T, q0, dt = c.targets.packed(), c.solution.q_start, c.clip.frame_time
        N = len(T)
        ts = {False: [], True: []}
        for _ in range(15):
            for on in (False, True):
                t0 = time.perf_counter()
                steppers[on].run(q0, T, dt)
                ts[on].append(time.perf_counter() - t0)
        r = {"clip": clip.name, "frames": N, "us_off": statistics.median(ts[False]) / N * 1e6,
             "us_on": statistics.median(ts[True]) / N * 1e6,
             "frames_with_slack": int(c.summary["frames_collision_slack"])}
        r["ratio"] = r["us_on"] / r["us_off"]
        if drv is not None and clip.name in counted:
            b = work / "clip.bin"
            b.write_bytes(struct.pack("iid", N, robot.nq, dt) + q0.astype(np.float64).tobytes()
                          + np.ascontiguousarray(T, dtype=np.float64).tobytes())
            ir = {}
            for on in (False, True):
                p = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={work / 'cg.out'}",
                                    "--toggle-collect=motionc_run_clip", str(drv), str(steppers[on].build.library),
                                    str(b)], capture_output=True, text=True, check=True)
                ir[on] = int(p.stderr.split("Collected : ")[1].split()[0]) / N
            r.update({"kinstr_off": ir[False] / 1e3, "kinstr_on": ir[True] / 1e3, "instr_ratio": ir[True] / ir[False]})
        out.append(r)
    return out


def bench_avoidance_compile(robot, clips: list[Path], out_dir: Path, repeats: int = 3) -> list[dict]:
    """Issue 13: the whole compile as `motionc compile CLIP` runs it (smoothing to the control rate,
    write) with the robot's default self-collision avoidance against without it, same process,
    interleaved, warm caches; medians of `repeats`, wall clock and CPU time (`time.process_time`: less
    sensitive to other load on the machine)."""
    opts = {on: SolverOptions.from_robot(robot, collision=on) for on in (False, True)}
    out = []
    for clip in clips:
        for on in (False, True):
            compile_clip(clip, robot, opts[on], smoothing={})  # warm-up: builds, workspace
        ts, cpu, solve = {False: [], True: []}, {False: [], True: []}, {False: [], True: []}
        for _ in range(repeats):
            for on in (False, True):
                t0, c0 = time.perf_counter(), time.process_time()
                c = compile_clip(clip, robot, opts[on], smoothing={})
                write_trajectory(out_dir / f"{clip.stem}.avoid{int(on)}.h5", to_trajectory(c))
                ts[on].append(time.perf_counter() - t0)
                cpu[on].append(time.process_time() - c0)
                solve[on].append(c.timings["solve_s"])
        r = {"clip": clip.name, "frames": c.summary["frames"], "repeats": repeats,
             "total_s_off": statistics.median(ts[False]), "total_s_on": statistics.median(ts[True]),
             "cpu_s_off": statistics.median(cpu[False]), "cpu_s_on": statistics.median(cpu[True]),
             "solve_s_off": statistics.median(solve[False]), "solve_s_on": statistics.median(solve[True])}
        r["ratio"] = r["total_s_on"] / r["total_s_off"]
        r["cpu_ratio"] = r["cpu_s_on"] / r["cpu_s_off"]
        out.append(r)
    return out


def print_avoidance(rows: list[dict]) -> None:
    print("Whole compile (as `motionc compile CLIP`: solve, smoothing, write) with the default self-collision "
          f"avoidance against without it, same run, interleaved, median of {rows[0]['repeats'] if rows else 0}:\n")
    print("| clip | frames | total s off | total s on | ratio | CPU s off / on | CPU ratio | solve s off "
          "| solve s on |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        print(f"| {r['clip']} | {r['frames']} | {r['total_s_off']:.3f} | {r['total_s_on']:.3f} | {r['ratio']:.2f} | "
              f"{r['cpu_s_off']:.3f} / {r['cpu_s_on']:.3f} | {r['cpu_ratio']:.2f} | "
              f"{r['solve_s_off']:.3f} | {r['solve_s_on']:.3f} |")


def main(argv: list[str]) -> int:
    """`benchmarks/run.py [avoidance]`: everything, or only the avoidance compile-time entry."""
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    out = ROOT / "outputs" / "bench"
    out.mkdir(parents=True, exist_ok=True)
    robot = load_robot("ruina")
    clips = [ROOT / "mocap" / "box_lift.bvh", ROOT / "mocap" / "ellipse.bvh"]
    sh = shared_dir()
    if sh is not None:
        clips = [sh / "mocap" / "cmu_mb_01_01.bvh", sh / "mocap" / "cmu_max_131_03.bvh",
                 sh / "mocap" / "cmu_iclone_006_15.bvh"] + clips
    else:
        print("note: ../shared not found (set MOTIONC_SHARED): benchmarking the bundled clips only")
    if argv == ["avoidance"]:
        res = {"machine": machine(), "avoidance_compile": bench_avoidance_compile(robot, clips, out)}
        (out / "bench_avoidance.json").write_text(json.dumps(res, indent=2))
        print_avoidance(res["avoidance_compile"])
        return 0
    res = {"machine": machine(), "compile": [], "c_step": None, "codegen": None}
    for backend in ("compiled", "interpreted"):
        for clip in clips:
            res["compile"].append(bench_compile(robot, clip, out, backend))
    with tempfile.TemporaryDirectory() as d:
        res["c_step"] = bench_c_step(clips[0], Path(d))
    res["codegen"] = bench_codegen(robot)
    with tempfile.TemporaryDirectory() as d:
        res["collision"] = bench_collision(robot, clips + [ROOT / "mocap" / "cross_chest.bvh"], Path(d),
                                           counted=("box_lift.bvh", "cmu_max_131_03.bvh", "cross_chest.bvh"))
    res["smooth"] = bench_smooth(robot, clips[0])
    res["avoidance_compile"] = bench_avoidance_compile(robot, clips, out)
    from compare import charts, compare_clip, criteria, markdown

    res["compare"] = [compare_clip(robot, clip, repeats=3) for clip in clips]
    res["compare_charts"] = [p.name for p in charts(res["compare"], out)]
    import corpus as corpus_bench  # issue 17: corpus runs, long clips, start-up (subprocesses on every core)

    res["corpus"] = corpus_bench.main()
    if sh is not None:  # issue 18: every robot onboarded by `robot init`, every shared clip
        from robots import bench_robots

        res["robots"] = bench_robots(sh)
    (out / "bench.json").write_text(json.dumps(res, indent=2))

    m = res["machine"]
    print(f"machine: {m['cpu']}, {m['cores_online']} cores online, benchmark pinned to one core; "
          f"Python {m['python']}\n")
    print(f"Whole compile (parse, retarget, solve, write; in-process, warm caches), median of {REPEATS} runs:\n")
    print("| clip | frames | backend | total s | frames/s | solve s |")
    print("| --- | ---: | --- | ---: | ---: | ---: |")
    for r in res["compile"]:
        print(f"| {r['clip']} | {r['frames']} | {r['backend']} | {r['total_s_median']:.3f} | "
              f"{r['frames_per_s']:.0f} | {r['solve_s_median']:.3f} |")
    if res["c_step"]:
        c = res["c_step"]
        print(f"\nHQP step in C (bundle example, {c['clip']}, {c['frames']} frames): "
              f"{c['us_per_frame_median']:.2f} us/frame (median of {c['runs']} whole-clip runs)")
    print(f"One-off generation + compilation of the step: {res['codegen']['seconds_median']:.2f} s (median of 3)")
    print("\nSelf-collision avoidance, cost per frame (compiled frame loop, same targets and start; wall clock: "
          "median of 15 interleaved runs; instructions: callgrind):\n")
    print("| clip | frames | us/frame off | us/frame on | ratio | k instructions/frame off / on | ratio |"
          " frames using slack |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for r in res["collision"]:
        ins = (f"{r['kinstr_off']:.1f} / {r['kinstr_on']:.1f} | {r['instr_ratio']:.2f}" if "instr_ratio" in r
               else "- | -")
        print(f"| {r['clip']} | {r['frames']} | {r['us_off']:.1f} | {r['us_on']:.1f} | {r['ratio']:.2f} | {ins} | "
              f"{r['frames_with_slack']} |")
    sm = res["smooth"]
    for policy in ("time-scale", "track"):
        p = sm[policy]
        print(f"Smoothing {sm['frames']} frames (one minute at 120 Hz, {sm['joints']} joints) to 500 Hz, {policy}: "
              f"{p['seconds_median']:.3f} s (median of {REPEATS}; Ruckig planned {p['ruckig_fraction']:.0%} of the "
              f"intervals, {p['time_added_s']:+.1f} s)")
    print()
    print_avoidance(res["avoidance_compile"])
    print("\nThe paper's comparison: same targets, same start, same limits, 2 iterations per frame "
          "(errors against the tracked targets; time: the frame loop alone):\n")
    print(markdown(res["compare"]))
    print("\nIssue 6's acceptance, from the table above (elbow: HQP under half of QP's):\n")
    print(criteria(res["compare"]))
    print("\n" + corpus_bench.markdown(res["corpus"]))
    if "robots" in res:
        from robots import markdown as robots_markdown

        print("\nIssue 18, per robot (configs from `motionc robot init`, unedited) and shared clip "
              "(errors re-checked with Pinocchio from the file):\n")
        print(robots_markdown(res["robots"]))
    print(f"\nwritten: {out / 'bench.json'} and charts {', '.join(res['compare_charts'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
