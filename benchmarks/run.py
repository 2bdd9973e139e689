"""`make bench`: speed of the whole compile and of the per-frame HQP step. Medians over repeats.

Runs pinned to one core. Writes outputs/bench/bench.json and prints a Markdown table.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from motionc.hqp import SolverOptions  # noqa: E402
from motionc.pipeline import compile_clip, to_trajectory  # noqa: E402
from motionc.robot import load_robot  # noqa: E402
from motionc.trajectory import write_trajectory  # noqa: E402

REPEATS = int(os.environ.get("MOTIONC_BENCH_REPEATS", "5"))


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


def bench_compile(robot, clip: Path, out_dir: Path) -> dict:
    opts = SolverOptions.from_robot(robot)
    compile_clip(clip, robot, opts)  # warm-up: workspace cache, imports
    totals, solves, n = [], [], 0
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        c = compile_clip(clip, robot, opts)
        write_trajectory(out_dir / f"{clip.stem}.h5", to_trajectory(c))
        totals.append(time.perf_counter() - t0)
        solves.append(c.timings["solve_s"])
        n = c.summary["frames"]
    med = statistics.median(totals)
    return {"clip": clip.name, "frames": n, "repeats": REPEATS, "total_s_median": med,
            "frames_per_s": n / med, "solve_us_per_frame_median": statistics.median(solves) / n * 1e6,
            "total_s_all": totals}


def main() -> int:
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
    results = {"machine": machine(), "backend": "interpreted (CasADi VM, mapaccum over frames)", "compile": []}
    for clip in clips:
        results["compile"].append(bench_compile(robot, clip, out))
    (out / "bench.json").write_text(json.dumps(results, indent=2))
    m = results["machine"]
    print(f"machine: {m['cpu']}, {m['cores_online']} cores online, pinned to one core; Python {m['python']}")
    print(f"whole `motionc compile` (parse, retarget, solve, write), median of {REPEATS} runs, backend: "
          f"{results['backend']}")
    print()
    print("| clip | frames | total s (median) | frames/s | HQP solve us/frame |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for r in results["compile"]:
        print(f"| {r['clip']} | {r['frames']} | {r['total_s_median']:.3f} | {r['frames_per_s']:.0f} | "
              f"{r['solve_us_per_frame_median']:.0f} |")
    print(f"\nwritten: {out / 'bench.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
