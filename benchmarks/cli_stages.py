"""Where the wall and CPU time of one `motionc compile CLIP` process goes, stage by stage (issue 17).

Run as `python -P benchmarks/cli_stages.py CLIP -o OUT.h5 [compile options]` with the tree to measure
first on PYTHONPATH (works on this tree and on 811c6e8, issue 17's "today"): it runs the CLI's own
`compile` command in this process with timers wrapped around the functions each stage is (whichever
of them the tree has) and prints a table (`--json` first: one JSON object) of wall and CPU seconds
(`time.process_time`) per stage: imports (everything loaded before the command starts; what a stage
loads on first use, e.g. ruckig in smoothing, counts in that stage and is listed), and the process
totals from its start (interpreter start-up included: `--compare` passes the launch time in
MOTIONC_T0). `--compare TREE_A TREE_B REPEATS CLIP -o OUT.h5 [options]` runs two trees, interleaved
(a first round warms the caches and is dropped), and prints the medians.
"""

from __future__ import annotations

import json
import os
import sys
import time

T0_CPU = time.process_time()  # CPU since the process started (interpreter start-up included)
T0_WALL = time.time()

STAGES = [  # (stage, module, attribute): the function that is that stage, where a tree has it
    ("robot load", "motionc.robot.model", "load_robot"),
    ("parse", "motionc.sources", "load_clip"),
    ("keypoints", "motionc.sources.keypoints", "operator_keypoints"),
    ("workspace load", "motionc.retarget", "robot_workspace"),
    ("retarget", "motionc.retarget", "retarget"),
    ("step library load", "motionc.solver.backends", "stepper"),
    ("track", "motionc.solver.passes", "track"),
    ("reachability", "motionc.solver.global_ik", "reachability"),
    ("reachability", "motionc.solver.passes", "reachability"),
    ("dynamics set-up", "motionc.robot.effort", "robot_dynamics"),
    ("smoothing", "motionc.smooth", "smooth"),
    ("file image", "motionc.compiler", "to_trajectory"),
    ("write (incl. /tau)", "motionc.export.trajectory", "write_trajectory"),
]
NESTED = [("  /tau rows", "motionc.smooth", "Smoothed", "rows")]  # inside write: samples + inverse dynamics


def _packages() -> set[str]:
    return {m.split(".")[0] for m in sys.modules}


def main(argv: list[str]) -> dict:
    import importlib

    acc: dict[str, list[float]] = {}
    loaded: dict[str, list[str]] = {}
    before = _packages()
    import motionc.cli as cli  # the CLI module and what it imports at the top

    for mod in ("motionc.compiler", "motionc.export.trajectory", "motionc.export.formats", "motionc.robot",
                "motionc.robot.model", "motionc.bounds"):  # what `compile` imports before its first stage
        try:
            importlib.import_module(mod)
        except ImportError:
            pass
    t_imp = (time.time() - T0_WALL, time.process_time() - T0_CPU)
    loaded["imports"] = sorted(_packages() - before)

    def timed(stage, f):
        def wrapper(*a, **k):
            if getattr(wrapper, "depth", 0):  # recursive or nested in itself: timed once
                return f(*a, **k)
            wrapper.depth = 1
            pk, w, c = _packages(), time.perf_counter(), time.process_time()
            try:
                return f(*a, **k)
            finally:
                wrapper.depth = 0
                s = acc.setdefault(stage, [0.0, 0.0])
                s[0] += time.perf_counter() - w
                s[1] += time.process_time() - c
                new = sorted(_packages() - pk)
                if new:
                    loaded.setdefault(stage, []).extend(new)
        return wrapper

    originals = {}
    for stage, mod, attr in STAGES:
        try:
            m = importlib.import_module(mod)
        except ImportError:
            continue
        if not hasattr(m, attr):
            continue
        f = getattr(m, attr)
        w = timed(stage, f)
        originals[(mod, attr)] = f
        for other in list(sys.modules.values()):  # every `from mod import attr` binding of it
            if getattr(other, "__name__", "").startswith("motionc") and getattr(other, attr, None) is f:
                setattr(other, attr, w)
    for stage, mod, cls, attr in NESTED:
        try:
            c = getattr(importlib.import_module(mod), cls)
            setattr(c, attr, timed(stage, getattr(c, attr)))
        except (ImportError, AttributeError):
            pass
    w0, c0 = time.perf_counter(), time.process_time()
    import io
    from contextlib import redirect_stdout

    out = io.StringIO()
    with redirect_stdout(out):
        try:
            cli.main(["compile", *argv], standalone_mode=False)
        except SystemExit as e:
            if e.code:
                raise
    cmd = (time.perf_counter() - w0, time.process_time() - c0)
    launch = os.environ.get("MOTIONC_T0")
    total = (time.time() - (float(launch) if launch else T0_WALL), time.process_time())
    stages = {"imports": list(t_imp)}
    for k, v in acc.items():
        stages[k] = v
    inner = sum(v[0] for k, v in acc.items() if not k.startswith(" ") and k != "robot load"), \
        sum(v[1] for k, v in acc.items() if not k.startswith(" ") and k != "robot load")
    rl = acc.get("robot load", [0.0, 0.0])
    stages["rest of the command (options, checks, metrics, summary)"] = [cmd[0] - inner[0] - rl[0],
                                                                        cmd[1] - inner[1] - rl[1]]
    stages["interpreter start-up (before this script)"] = [total[0] - t_imp[0] - cmd[0] if launch else float("nan"),
                                                          T0_CPU]
    return {"total_wall_s": total[0], "total_cpu_s": total[1], "stages": stages, "imported": loaded,
            "heavy_imported": sorted(p for p in ("scipy", "casadi", "pinocchio", "mujoco", "h5py", "ruckig", "click")
                                     if p in sys.modules)}


def compare(trees: list[str], args: list[str], repeats: int) -> dict:
    """Run this script in each tree `repeats` times, interleaved; medians per stage."""
    import statistics
    import subprocess

    runs: dict[str, list[dict]] = {t: [] for t in trees}
    for r in range(repeats + 1):  # the first round warms caches (and is dropped)
        for t in trees:
            env = {**os.environ, "PYTHONPATH": t, "MOTIONC_T0": repr(time.time())}
            p = subprocess.run([sys.executable, "-P", __file__, "--json", *args], env=env, capture_output=True,
                               text=True)
            if p.returncode:
                raise RuntimeError(p.stderr[-2000:])
            if r:
                runs[t].append(json.loads(p.stdout.strip().splitlines()[-1]))
    out = {}
    for t, rs in runs.items():
        keys = list(dict.fromkeys(k for r in rs for k in r["stages"]))
        out[t] = {"total_wall_s": statistics.median(r["total_wall_s"] for r in rs),
                  "total_cpu_s": statistics.median(r["total_cpu_s"] for r in rs),
                  "stages": {k: [statistics.median(r["stages"].get(k, [0, 0])[i] for r in rs) for i in (0, 1)]
                             for k in keys},
                  "imported": rs[0]["imported"], "heavy_imported": rs[0]["heavy_imported"]}
    return out


if __name__ == "__main__":
    if sys.argv[1:2] == ["--compare"]:  # --compare TREE_A TREE_B REPEATS CLIP OUT [options]
        a, b, n = sys.argv[2], sys.argv[3], int(sys.argv[4])
        res = compare([a, b], sys.argv[5:], n)
        keys = list(dict.fromkeys(k for t in res.values() for k in t["stages"]))
        print(f"| stage | {a} wall / CPU s | {b} wall / CPU s |\n| --- | ---: | ---: |")
        for k in keys:
            print(f"| {k} | " + " | ".join(f"{res[t]['stages'].get(k, [0, 0])[0]:.3f} / "
                                        f"{res[t]['stages'].get(k, [0, 0])[1]:.3f}" for t in (a, b)) + " |")
        print("| **process total** | " + " | ".join(f"**{res[t]['total_wall_s']:.3f} / {res[t]['total_cpu_s']:.3f}**"
                                                 for t in (a, b)) + " |")
        print(json.dumps(res))
    elif sys.argv[1:2] == ["--json"]:
        print(json.dumps(main(sys.argv[2:])))
    else:
        res = main(sys.argv[1:])
        print("| stage | wall s | CPU s |\n| --- | ---: | ---: |")
        for k, (w, c) in res["stages"].items():
            print(f"| {k} | {w:.3f} | {c:.3f} |")
        print(f"| **process total** | **{res['total_wall_s']:.3f}** | **{res['total_cpu_s']:.3f}** |")
        print(f"heavy packages loaded: {', '.join(res['heavy_imported'])}")
