"""Issue 17's acceptance: corpus runs, long clips, start-up. `python benchmarks/corpus.py [NAME...]`
(NAMEs: folder, long, startup, sigkill; default all); `benchmarks/run.py` calls `main()`.

Every figure is a real `motionc` subprocess (wall clock, peak RSS from wait4), run on every core
the machine has (run.py pins itself to one; these children are unpinned). "Today" is the code of
git revision $MOTIONC_BENCH_BASE (default: the commit before issue 17's work) exported with
`git archive`, run with the same Python. Long clips are cmu_mb_01_01 / cmu_iclone_006_15 played
forwards and backwards (continuous), cut to N frames.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BASE_REV = os.environ.get("MOTIONC_BENCH_BASE", "811c6e8")
ALL_CPUS = set(range(os.cpu_count() or 1))
# `python -m` puts the working directory (ROOT) first on sys.path, ahead of PYTHONPATH: without -P
# a run meant for the exported "today" tree imports ROOT's motionc instead
SAFE_PATH = ["-P"]


def _unpin() -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, ALL_CPUS)


def motionc(args: list[str], pythonpath: Path = ROOT, env: dict | None = None, check: bool = False,
            unset: tuple[str, ...] = ()) -> dict:
    """Run `python -m motionc.cli ARGS` (environment: ours plus `env`, less `unset`): wall s, exit code, output."""
    import resource

    e = {k: v for k, v in {**os.environ, "PYTHONPATH": str(pythonpath), **(env or {})}.items() if k not in unset}
    u0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, *SAFE_PATH, "-m", "motionc.cli", *args], cwd=ROOT, env=e, capture_output=True,
                       text=True, preexec_fn=_unpin)
    u1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    res = {"wall_s": time.perf_counter() - t0, "rc": p.returncode, "stdout": p.stdout, "stderr": p.stderr,
           "cpu_s": u1.ru_utime + u1.ru_stime - u0.ru_utime - u0.ru_stime}  # the child's user + system CPU
    if check and p.returncode != 0:
        raise RuntimeError(f"motionc {' '.join(args)} failed: {p.stderr.strip()[-400:]}")
    return res


def motionc_rss(args: list[str], pythonpath: Path = ROOT, env: dict | None = None) -> dict:
    """As `motionc`, with the child's peak RSS (MB) and CPU time (user + system, s) from wait4."""
    e = {**os.environ, "PYTHONPATH": str(pythonpath), **(env or {})}
    t0 = time.perf_counter()
    with tempfile.TemporaryFile("w+") as fo, tempfile.TemporaryFile("w+") as fe:
        p = subprocess.Popen([sys.executable, *SAFE_PATH, "-m", "motionc.cli", *args], cwd=ROOT, env=e, stdout=fo,
                             stderr=fe,
                             preexec_fn=_unpin)
        _, status, ru = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        fo.seek(0), fe.seek(0)
        out, err = fo.read(), fe.read()
    if p.returncode != 0:
        raise RuntimeError(f"motionc {' '.join(args)} failed: {err.strip()[-400:]}")
    return {"wall_s": wall, "cpu_s": ru.ru_utime + ru.ru_stime, "rss_mb": ru.ru_maxrss / 1024, "rc": p.returncode,
            "stdout": out, "stderr": err}


def today_tree(work: Path) -> Path | None:
    """The code of BASE_REV, exported (None outside a git checkout)."""
    d = work / "today"
    if d.is_dir():
        return d
    d.mkdir(parents=True)
    try:
        arc = subprocess.run(["git", "-C", str(ROOT), "archive", BASE_REV, "motionc"], check=True,
                             capture_output=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    subprocess.run(["tar", "-x", "-C", str(d)], input=arc, check=True)
    return d


def long_clip(src: Path, n: int, dst: Path) -> Path:
    """`src` played forwards then backwards (continuous; a CMU frame-0 T-pose kept once), cut to n frames."""
    text = src.read_text().replace("\r\n", "\n").replace("\r", "\n")
    i = text.index("MOTION")
    body = text[i:].split("\n")
    k = next(j for j, ln in enumerate(body) if ln.startswith("Frame Time"))
    rows = [ln for ln in body[k + 1:] if ln.strip()]
    out, fwd, rev = [rows[0]], rows[1:], False
    while len(out) < n:
        out.extend((fwd[::-1] if rev else fwd)[1:])
        rev = not rev
    dst.write_text(text[:i] + f"MOTION\nFrames: {n}\n{body[k]}\n" + "\n".join(out[:n]) + "\n")
    return dst


def _outputs_q(d: Path) -> dict[str, bytes]:
    import h5py

    res = {}
    for p in sorted(d.rglob("*.h5")):
        with h5py.File(p) as f:
            res[p.relative_to(d).as_posix()] = f["q"][()].tobytes()
    return res


def bench_folder(shared: Path, work: Path) -> dict:
    """12 clips (3 CMU + 3 own, twice) and a malformed one: --jobs 1 vs 2, rerun, identical /q."""
    src = work / "folder"
    for sub in ("a", "b"):
        (src / sub).mkdir(parents=True, exist_ok=True)
        for c in [shared / "mocap" / n for n in ("cmu_mb_01_01.bvh", "cmu_max_131_03.bvh", "cmu_iclone_006_15.bvh")] \
                + [ROOT / "mocap" / n for n in ("box_lift.bvh", "cross_chest.bvh", "ellipse.bvh")]:
            shutil.copy(c, src / sub / c.name)
    (src / "malformed.bvh").write_text((ROOT / "mocap" / "ellipse.bvh").read_text()[:9000])
    motionc(["compile", str(src / "a" / "box_lift.bvh"), "-o", str(work / "warm.h5"), "--force"], check=True)
    r1 = motionc(["compile", str(src), "-o", str(work / "j1"), "--jobs", "1"])
    r2 = motionc(["compile", str(src), "-o", str(work / "j2"), "--jobs", "2"])
    rr = motionc(["compile", str(src), "-o", str(work / "j2"), "--jobs", "2"])
    rows = json.loads((work / "j2" / "summary.json").read_text())
    q1, q2 = _outputs_q(work / "j1"), _outputs_q(work / "j2")
    failed_lines = [ln for ln in r2["stderr"].splitlines() if "failed:" in ln]
    return {"jobs1_s": r1["wall_s"], "jobs2_s": r2["wall_s"], "ratio": r2["wall_s"] / r1["wall_s"],
            "rerun_s": rr["wall_s"], "rerun_ratio": rr["wall_s"] / r2["wall_s"],
            "rerun_skipped": sum(r["status"] == "skipped" for r in rows), "complete": len(q2),
            "summary_rows": len(rows), "malformed_reported": len(failed_lines) == 1 and "malformed" in failed_lines[0],
            "rc": [r1["rc"], r2["rc"], rr["rc"]], "identical_q": q1 == q2 and len(q1) == 12}


def bench_long(shared: Path, work: Path, sizes=(2752, 50_000, 200_000), ic_sizes=(2730, 100_000)) -> dict:
    """Wall, peak RSS and file size of long clips, default and --no-smooth; per-frame time."""
    res = {"mb": [], "ic": []}
    for key, name, ns in (("mb", "cmu_mb_01_01.bvh", sizes), ("ic", "cmu_iclone_006_15.bvh", ic_sizes)):
        for n in ns:
            clip = long_clip(shared / "mocap" / name, n, work / f"{key}_{n}.bvh")
            row = {"frames": n}
            for mode, extra in (("default", []), ("no_smooth", ["--no-smooth"])):
                if key == "ic" and mode == "no_smooth":
                    continue
                out = work / f"{key}_{n}.{mode}.h5"
                r = motionc_rss(["compile", str(clip), "-o", str(out), "--force", *extra])
                row[mode] = {"wall_s": r["wall_s"], "cpu_s": r["cpu_s"], "rss_mb": r["rss_mb"],
                             "file_mb": out.stat().st_size / 1e6, "us_per_frame": r["wall_s"] / n * 1e6,
                             "cpu_us_per_frame": r["cpu_s"] / n * 1e6}
                m = re.search(r"(\d+) frame\(s\): elbow targets eased", r["stdout"])
                row["eased_frames"] = int(m.group(1)) if m else 0
                if mode == "default":  # the same file with today's writer (contiguous, uncompressed, float64)
                    t0 = time.perf_counter()
                    subprocess.run([sys.executable, "-c", "import sys; from motionc.export import trajectory as t; "
                                    "t.COMPRESSION = 'none'; t.FLOAT32 = (); t.write_trajectory(sys.argv[2], "
                                    "t.read_trajectory(sys.argv[1]))", str(out), str(work / "plain.h5")],
                                   check=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
                    row[mode]["uncompressed_mb"] = (work / "plain.h5").stat().st_size / 1e6
                    row[mode]["rewrite_s"] = time.perf_counter() - t0
                out.unlink()
            clip.unlink()
            res[key].append(row)
    return res


def bench_startup(shared: Path, work: Path, repeats: int = 5) -> dict:
    """`motionc --version`, and the CLI on cmu_mb_01_01 today vs now (interleaved, medians of `repeats`):
    as this environment runs Python, and with bytecode caching (PYTHONDONTWRITEBYTECODE unset, after a
    run that writes the .pyc files), as an installed package has it. Both trees are fresh copies (no
    .pyc of an earlier run in either)."""
    import statistics

    today = today_tree(work)
    now_tree = work / "now"
    if not now_tree.is_dir():
        shutil.copytree(ROOT / "motionc", now_tree / "motionc", ignore=shutil.ignore_patterns("__pycache__"))
    clip = shared / "mocap" / "cmu_mb_01_01.bvh"
    ver = [motionc(["--version"], pythonpath=now_tree)["wall_s"] for _ in range(repeats)]
    args = ["compile", str(clip), "-o", str(work / "mb.h5"), "--force"]
    res = {"version_s": statistics.median(ver), "repeats": repeats}
    for tag, unset in (("", ()), ("_pyc", ("PYTHONDONTWRITEBYTECODE",))):
        def run(path, unset=unset):
            return motionc(args, pythonpath=path, check=True, unset=unset)

        for tree in (now_tree, today) if today else (now_tree,):  # each run imports its own tree's code
            where = subprocess.run([sys.executable, *SAFE_PATH, "-c", "import motionc; print(motionc.__file__)"],
                                   cwd=ROOT, env={**os.environ, "PYTHONPATH": str(tree)}, capture_output=True,
                                   text=True, check=True).stdout.strip()
            if not Path(where).is_relative_to(tree):
                raise RuntimeError(f"a run meant for {tree} imports {where}")

        run(now_tree)
        if today:
            run(today)  # its own build of the step, cached (and its .pyc written)
        now, old = [], []
        for _ in range(repeats):
            now.append(run(now_tree))
            if today:
                old.append(run(today))
        res[f"cli_now{tag}_s"] = statistics.median(r["wall_s"] for r in now)
        res[f"cli_now{tag}_cpu_s"] = statistics.median(r["cpu_s"] for r in now)
        if old:
            res[f"cli_today{tag}_s"] = statistics.median(r["wall_s"] for r in old)
            res[f"cli_today{tag}_cpu_s"] = statistics.median(r["cpu_s"] for r in old)
            res[f"speedup{tag}"] = res[f"cli_today{tag}_s"] / res[f"cli_now{tag}_s"]
            res[f"speedup{tag}_cpu"] = res[f"cli_today{tag}_cpu_s"] / res[f"cli_now{tag}_cpu_s"]
    return res


def bench_sigkill(work: Path, n: int = 8) -> dict:
    """SIGKILL a corpus run after two outputs, rerun the same command: only the missing are compiled."""
    src = work / "kill"
    src.mkdir(exist_ok=True)
    for i in range(n):
        shutil.copy(ROOT / "mocap" / ("box_lift.bvh" if i % 2 else "ellipse.bvh"), src / f"clip{i}.bvh")
    out = work / "kill_out"
    args = [sys.executable, "-m", "motionc.cli", "compile", str(src), "-o", str(out), "--jobs", "2"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen(args, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         start_new_session=True, preexec_fn=_unpin)
    while len(list(out.rglob("*.h5"))) < 2 and p.poll() is None:
        time.sleep(0.02)
    os.killpg(p.pid, signal.SIGKILL)
    p.wait()
    time.sleep(0.5)
    have = len(list(out.rglob("*.h5")))
    r = motionc(["compile", str(src), "-o", str(out), "--jobs", "2"])
    m = re.search(r"(\d+) already compiled, (\d+) to compile", r["stderr"])
    rows = json.loads((out / "summary.json").read_text())
    return {"clips": n, "complete_after_kill": have, "skipped": int(m.group(1)), "compiled": int(m.group(2)),
            "rows_compiled": sum(r["status"] == "compiled" for r in rows), "rc": r["rc"],
            "ok": int(m.group(2)) == n - have and sum(r["status"] == "compiled" for r in rows) == n - have}


def markdown(res: dict) -> str:
    lines = ["Issue 17 (corpus scale), real `motionc` subprocesses on every core; the machine is shared and "
             "noisy, so every time here is one run unless stated (medians where stated):", ""]
    if "folder" in res:
        f = res["folder"]
        lines += ["| 12 clips + 1 malformed | value | criterion |", "| --- | ---: | --- |",
                  f"| --jobs 1 wall | {f['jobs1_s']:.1f} s | |", f"| --jobs 2 wall | {f['jobs2_s']:.1f} s | |",
                  f"| ratio jobs 2 / jobs 1 | {f['ratio']:.2f} | <= 0.7 |",
                  f"| rerun (skips {f['rerun_skipped']}) | {f['rerun_s']:.2f} s = {f['rerun_ratio']:.2f} x | < 0.2 x |",
                  f"| complete / summary rows / malformed reported | {f['complete']} / {f['summary_rows']} / "
                  f"{f['malformed_reported']} | 12 / 13 / True |",
                  f"| /q identical, --jobs 1 vs 2 | {f['identical_q']} | True |", ""]
    if "long" in res:
        lines += ["| clip | frames | default wall s | us/frame | CPU us/frame | --no-smooth wall s | "
                  "default / no-smooth (wall, CPU) | peak RSS MB | file MB | uncompressed MB | eased frames |",
                  "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for key, name in (("mb", "cmu_mb_01_01"), ("ic", "cmu_iclone_006_15")):
            for r in res["long"][key]:
                d, ns = r["default"], r.get("no_smooth")
                cpu = d.get("cpu_us_per_frame", float("nan"))
                lines.append(f"| {name} | {r['frames']} | {d['wall_s']:.1f} | {d['us_per_frame']:.0f} | {cpu:.0f} | "
                             + (f"{ns['wall_s']:.1f} | {d['wall_s'] / ns['wall_s']:.2f}, "
                                f"{d.get('cpu_s', float('nan')) / ns.get('cpu_s', float('nan')):.2f} | "
                                if ns else "- | - | "))
                lines[-1] += (f"{d['rss_mb']:.0f} | {d['file_mb']:.1f} | {d['uncompressed_mb']:.1f} | "
                              f"{r['eased_frames']} |")
        lines.append("")
    if "startup" in res:
        s = res["startup"]
        n = s.get("repeats", 5)
        lines += [f"`motionc --version`: {s['version_s']:.3f} s (median of {n}; criterion < 0.15 s). CLI on "
                  f"cmu_mb_01_01: {s['cli_now_s']:.2f} s now"
                  + (f", {s['cli_today_s']:.2f} s today ({BASE_REV}): {s['speedup']:.2f}x (criterion >= 2x)"
                     if "speedup" in s else "") + f" (medians of {n}, interleaved)"
                  + (f"; CPU {s['cli_now_cpu_s']:.2f} s now, {s['cli_today_cpu_s']:.2f} s today, "
                     f"{s['speedup_cpu']:.2f}x" if "speedup_cpu" in s else "")
                  + (f"; with bytecode caching (.pyc, as installed): {s['cli_now_pyc_s']:.2f} s now, "
                     f"{s['cli_today_pyc_s']:.2f} s today, {s['speedup_pyc']:.2f}x" if "speedup_pyc" in s else "")
                  + (f" (CPU {s['cli_now_pyc_cpu_s']:.2f} / {s['cli_today_pyc_cpu_s']:.2f} s, "
                     f"{s['speedup_pyc_cpu']:.2f}x)" if "speedup_pyc_cpu" in s else "")
                  + ".", ""]
    if "sigkill" in res:
        k = res["sigkill"]
        lines += [f"SIGKILL of a {k['clips']}-clip corpus run after {k['complete_after_kill']} outputs, then the "
                  f"same command: {k['skipped']} skipped, {k['compiled']} compiled (only the missing: {k['ok']}).", ""]
    return "\n".join(lines)


def main(names: list[str] | None = None) -> dict:
    names = names or ["folder", "long", "startup", "sigkill"]
    shared = Path(os.environ.get("MOTIONC_SHARED", ROOT.parent / "shared"))
    res: dict = {}
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        if "folder" in names:
            res["folder"] = bench_folder(shared, work)
        if "long" in names:
            res["long"] = bench_long(shared, work)
        if "startup" in names:
            res["startup"] = bench_startup(shared, work)
        if "sigkill" in names:
            res["sigkill"] = bench_sigkill(work)
    return res


if __name__ == "__main__":
    r = main(sys.argv[1:])
    out = ROOT / "outputs" / "bench"
    out.mkdir(parents=True, exist_ok=True)
    (out / "corpus.json").write_text(json.dumps(r, indent=1))
    print(markdown(r))
