"""Corpus compiles: many clips in one command, on every core or on a cluster, resumable.

`discover(paths)` turns clips, folders (recursive) and text manifests into `Job`s whose outputs mirror
the input tree; `select_shard` splits them deterministically; `run_corpus` compiles the jobs not done
yet in a process pool (each worker loads the robot, workspace and compiled step once: one `Session`
per process) or on a Dask cluster, and yields one summary row per clip, failures included. Outputs
are written atomically (`write_trajectory`), so an interrupted or killed run leaves only complete
files, and a rerun skips them. Light at import: numpy and the solver load in the workers.
Over 400 lines (about 460): the corpus flow (discover, skip, run, summarise, report) reads best in one place.
"""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path

from motionc.errors import MotioncError

CLIP_SUFFIXES = (".bvh", ".c3d")  # what `motionc.sources.load_keypoints` reads
MANIFEST_SUFFIXES = (".txt", ".list")
SUMMARY_FIELDS = ("clip", "status", "error", "frames", "duration_s", "wrist_pos_err_mean", "wrist_pos_err_max",
                  "wrist_rot_err_mean", "wrist_rot_err_max", "elbow_pos_err_mean", "elbow_pos_err_max",
                  "frames_clamped", "frames_unreachable", "frames_at_limit", "validation", "compile_s", "output")


@dataclass(frozen=True)
class Job:
    clip: Path  # the clip file
    rel: str  # its path relative to the folder or manifest it came from (POSIX), names the output
    output: Path  # OUTDIR / rel, suffix replaced by .<robot>.h5


@dataclass(frozen=True)
class CorpusConfig:
    """Everything a worker needs to compile any clip of the corpus (picklable)."""

    robot: str = "ruina"
    solver: dict = field(default_factory=dict)  # solver, qpsol, avoid, scene (the CLI's options)
    backend: str = "compiled"
    smoothing: dict | None = field(default_factory=dict)  # smooth.smooth kwargs; None: --no-smooth
    units: str | None = None
    joint_map: str | None = None
    frames: str | None = None
    validate: bool = False
    exports: tuple[str, ...] = ()  # export format names (motionc.export.formats), written beside each output


def _clip_file(p: Path) -> bool:
    return p.suffix.lower() in CLIP_SUFFIXES


def _manifest(p: Path) -> list[Path]:
    """Paths listed in a text manifest, one per line ('#' comments, blank lines skipped), relative
    paths taken from the manifest's folder."""
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise MotioncError(f"cannot read manifest: {exc}", p) from None
    out = []
    for ln, line in enumerate(text.splitlines(), 1):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        q = Path(s).expanduser()
        q = q if q.is_absolute() else p.parent / q
        if not q.exists():
            raise MotioncError(f"listed path does not exist: {s}", p, ln)
        out.append(q)
    return out


def discover(paths: list[Path], outdir: Path, robot_name: str, _depth: int = 0) -> list[Job]:
    """Jobs for clips, folders (every readable clip below, recursively) and manifests, sorted by
    output. Output = OUTDIR / path relative to the folder (or manifest's folder) / <stem>.<robot>.h5.
    Two inputs mapping to one output are refused."""
    found: list[tuple[Path, str]] = []
    for p in map(Path, paths):
        if p.is_dir():
            for q in sorted(p.rglob("*")):
                if q.is_file() and _clip_file(q) and not any(x.startswith(".") for x in q.relative_to(p).parts):
                    found.append((q, q.relative_to(p).as_posix()))
        elif p.is_file() and _clip_file(p):
            found.append((p, p.name))
        elif p.is_file() and (p.suffix.lower() in MANIFEST_SUFFIXES or _depth == 0 and not _clip_file(p)):
            if _depth > 4:
                raise MotioncError("manifests nested too deeply", p)
            for q in _manifest(p):
                for j in discover([q], outdir, robot_name, _depth + 1):
                    base = p.parent.resolve()
                    try:
                        rel = j.clip.resolve().relative_to(base).as_posix()
                    except ValueError:
                        rel = j.rel
                    found.append((j.clip, rel))
        elif not p.exists():
            raise MotioncError("no such file or folder", p)
        else:
            raise MotioncError(f"not a clip motionc reads ({', '.join(CLIP_SUFFIXES)}), a folder or a manifest", p)
    jobs: dict[Path, Job] = {}
    for clip, rel in found:
        out = outdir / Path(rel).with_suffix(f".{robot_name}.h5")
        if out in jobs and jobs[out].clip.resolve() != clip.resolve():
            raise MotioncError(f"two inputs map to one output {out}: {jobs[out].clip} and {clip}", clip)
        jobs[out] = Job(clip, rel, out)
    return sorted(jobs.values(), key=lambda j: j.rel)


def parse_shard(spec: str) -> tuple[int, int]:
    """'K/N' (0 <= K < N) -> (K, N)."""
    try:
        k, n = (int(x) for x in spec.split("/"))
    except ValueError:
        raise MotioncError(f"expected K/N with integers, got '{spec}'", "--shard") from None
    if not (n >= 1 and 0 <= k < n):
        raise MotioncError(f"expected 0 <= K < N, got '{spec}'", "--shard")
    return k, n


def select_shard(jobs: list[Job], k: int, n: int) -> list[Job]:
    """Shard k of n: every n-th job of the list sorted by relative path (deterministic, balanced,
    independent of the order PATHs were found in)."""
    return [j for i, j in enumerate(sorted(jobs, key=lambda j: j.rel)) if i % n == k]


# -- the per-clip task (runs in workers) -------------------------------------------------------------

class Session:
    """One per process: the robot, solver options and a `compiler.Compiler` (workspace, compiled step,
    wrist-only stepper), loaded once and shared by every clip the process compiles."""

    def __init__(self, cfg: CorpusConfig):
        from motionc.cli import _solver_options
        from motionc.compiler import Compiler
        from motionc.robot import load_robot

        self.cfg = cfg
        self.robot = load_robot(cfg.robot)
        s = cfg.solver
        self.options = _solver_options(self.robot, s.get("solver"), s.get("qpsol"), s.get("avoid"), s.get("scene"))
        self.compiler = Compiler(self.robot, self.options, cfg.backend)  # builds what it needs on first use

    def prepare(self) -> Session:
        """Build the workspace and the compiled step now (before forking workers that share them)."""
        self.compiler.workspace, self.compiler.stepper  # noqa: B018
        return self

    def compile(self, job: Job) -> dict:
        from motionc.compiler import to_trajectory
        from motionc.export.trajectory import write_trajectory

        c = self.compiler.compile(job.clip, frames=self.cfg.frames, units=self.cfg.units,
                                  joint_map=self.cfg.joint_map, smoothing=self.cfg.smoothing)
        job.output.parent.mkdir(parents=True, exist_ok=True)
        write_trajectory(job.output, to_trajectory(c))
        write_exports(self.cfg, job)
        return dict(c.summary)


def write_exports(cfg: CorpusConfig, job: Job) -> None:
    """The `--export` formats of one output, beside it (as a single-clip compile writes them)."""
    if not cfg.exports:
        return
    from motionc.export.formats import default_output, get_format, write_motion
    from motionc.export.motion import load_motion

    motion = load_motion(job.output)
    for name in cfg.exports:
        fmt = get_format(name)
        write_motion(motion, fmt, default_output(job.output, fmt), True, [job.clip, job.output])


_SESSIONS: dict[str, Session] = {}


def session(cfg: CorpusConfig) -> Session:
    """This process's session for `cfg` (built on first use, kept for the next clips)."""
    key = json.dumps(asdict(cfg), sort_keys=True)
    if key not in _SESSIONS:
        _SESSIONS.clear()
        _SESSIONS[key] = Session(cfg)
    return _SESSIONS[key]


def _row(job: Job, status: str, summary: dict | None = None, error: str = "", validation: str = "",
         seconds: float | None = None) -> dict:
    s = summary or {}
    row = {"clip": job.rel, "status": status, "error": error, "validation": validation,
           "output": str(job.output) if status in ("compiled", "skipped") else "",
           "compile_s": "" if seconds is None else round(seconds, 3)}
    for k in SUMMARY_FIELDS:
        if k not in row:
            row[k] = s.get(k, "")
    if not row["duration_s"] and s.get("frames") and s.get("clip_fps"):
        row["duration_s"] = s["frames"] / s["clip_fps"]
    return row


def _validate(job: Job) -> str:
    from motionc.validate import validate

    out = job.output.with_name(job.output.stem + ".report")
    return "passed" if validate(job.output, out, video=False)["passed"] else "failed"


def compile_job(cfg: CorpusConfig, job: Job) -> dict:
    """Compile one clip to its output; a summary row. Never raises for a bad clip: the row says
    `failed` with the one-line error (KeyboardInterrupt and SystemExit still propagate)."""
    t0 = time.perf_counter()
    try:
        summary = session(cfg).compile(job)
        verdict = _validate(job) if cfg.validate else ""
        return _row(job, "compiled", summary, validation=verdict, seconds=time.perf_counter() - t0)
    except MotioncError as exc:
        return _row(job, "failed", error=str(exc).splitlines()[0][:300], seconds=time.perf_counter() - t0)
    except Exception as exc:  # a bug or a library failure on this clip: reported, the corpus goes on
        msg = (str(exc).strip().splitlines() or [type(exc).__name__])[-1]
        return _row(job, "failed", error=f"{job.clip}: internal error ({type(exc).__name__}): {msg[:300]}",
                    seconds=time.perf_counter() - t0)


def options_differ(cfg: CorpusConfig, attrs: dict) -> str:
    """What an existing output's attributes say was compiled differently from the options given
    (only options given explicitly; robot defaults are not known without loading the robot); ''."""
    want = {"solver": cfg.solver.get("solver"), "qp_solver": cfg.solver.get("qpsol"), "backend": cfg.backend,
            "smoothed": cfg.smoothing is not None}
    if cfg.smoothing:
        want["control_rate"] = cfg.smoothing.get("rate")
        want["limits_policy"] = cfg.smoothing.get("policy")
    out = []
    for k, v in want.items():
        if v is None or k not in attrs:
            continue
        have = attrs[k].item() if hasattr(attrs[k], "item") else attrs[k]
        if type(v)(have) != v:  # bool, float or str: the attribute read as the option's type
            out.append(f"{k} {have} here, {v} asked")
    return ", ".join(out)


def done_row(cfg: CorpusConfig, job: Job) -> dict | None:
    """The row of a job whose output exists already (read from the file's summary), else None."""
    if not job.output.is_file():
        return None
    import h5py

    try:
        with h5py.File(job.output, "r") as f:
            s = {k: (v.item() if hasattr(v, "item") else v) for k, v in f["summary"].attrs.items()}
            s["clip_fps"] = float(f.attrs.get("clip_fps", 0) or 0)
            differs = options_differ(cfg, dict(f.attrs))
    except (OSError, KeyError):
        return None  # not a complete trajectory file: compile it again
    if differs:  # never skipped as done, never overwritten without --force
        return _row(job, "failed", error=f"{job.output}: compiled with other options ({differs}); "
                                         "--force recompiles it")
    if cfg.exports:
        from motionc.export.formats import default_output, get_format

        missing = [n for n in cfg.exports if not default_output(job.output, get_format(n)).is_file()]
        if missing:
            try:
                write_exports(CorpusConfig(**{**asdict(cfg), "exports": tuple(missing)}), job)
            except MotioncError:
                return None  # compile it again (its row then carries the error)
    verdict = ""
    if cfg.validate:
        rep = job.output.with_name(job.output.stem + ".report") / "summary.json"
        try:
            verdict = "passed" if json.loads(rep.read_text())["passed"] else "failed"
        except (OSError, ValueError, KeyError):
            verdict = _validate(job)
    return _row(job, "skipped", s, validation=verdict)


def _remove_stale_temps(job: Job) -> None:
    """Temporary files a killed run left beside the job's output (`fsio.tmp_path` names: the writer's
    pid after the name); those of a process still alive are left alone."""
    from motionc.fsio import TMP_SUFFIX

    if not job.output.parent.is_dir():
        return
    for t in job.output.parent.glob(f".{job.output.name[:200]}.*{TMP_SUFFIX}"):
        pid = t.name[len(job.output.name[:200]) + 2:].split("-", 1)[0]
        try:
            os.kill(int(pid), 0)
            continue  # its writer is running
        except (ValueError, ProcessLookupError):
            pass
        except PermissionError:
            continue
        t.unlink(missing_ok=True)


# -- executors --------------------------------------------------------------------------------------

def _worker_init(cfg: CorpusConfig) -> None:
    """Pool worker: die with the parent (Linux), leave Ctrl-C to the parent, load the session."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _exit_on_term)  # a clip in flight removes its temporary file
    session(cfg).prepare()


def _exit_on_term(signum, frame):
    """Pool worker's SIGTERM (the parent stops the clips in flight): remove this process's temporary
    files and end at once. Not an exception: landing in a finaliser (h5py's, a weakref callback),
    Python would print it as "Exception ignored" with a traceback and the worker would go on."""
    from motionc import fsio

    fsio.cleanup_all()
    os._exit(128 + signum)


def _run_local(cfg: CorpusConfig, jobs: list[Job], n_jobs: int) -> Iterator[dict]:
    if n_jobs <= 1 or len(jobs) <= 1:
        for j in jobs:
            yield compile_job(cfg, j)
        return
    import multiprocessing as mp

    ctx = mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")
    session(cfg).prepare()  # built once in the parent; forked workers inherit it (the C step is built once)
    pool = ProcessPoolExecutor(min(n_jobs, len(jobs)), mp_context=ctx, initializer=_worker_init, initargs=(cfg,))
    pending = {}
    try:
        pending = {pool.submit(compile_job, cfg, j): j for j in jobs}
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for f in finished:
                pending.pop(f)
                yield f.result()
    except BaseException:
        for f in pending:
            f.cancel()
        for p in list(getattr(pool, "_processes", {}).values()):  # stop the clips in flight
            p.terminate()
        pool.shutdown(wait=True, cancel_futures=True)
        for j in pending.values():  # outputs they did not finish never appear under their names
            _remove_stale_temps(j)
        raise
    pool.shutdown(wait=True)


def _run_dask(cfg: CorpusConfig, jobs: list[Job], n_jobs: int, address: str | None) -> Iterator[dict]:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise MotioncError("the dask executor needs the 'dask' extra: pip install 'motionc[dask]'",
                           "--executor") from None
    cluster = None
    if address is None:
        cluster = LocalCluster(n_workers=max(1, n_jobs), threads_per_worker=1, processes=True,
                               dashboard_address=None)
    try:
        client = Client(address or cluster)
    except OSError as exc:  # no scheduler at that address (refused, timed out)
        if cluster is not None:
            cluster.close()
        msg = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise MotioncError(f"cannot reach the Dask scheduler ({msg})", "--scheduler") from None
    try:
        futures = [client.submit(compile_job, cfg, j, pure=False, key=f"motionc-{i}-{j.rel}")
                   for i, j in enumerate(jobs)]
        for f in as_completed(futures):
            yield f.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def default_jobs() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def run_corpus(cfg: CorpusConfig, jobs: list[Job], n_jobs: int = 0, force: bool = False, executor: str = "local",
               address: str | None = None, on_plan: Callable[[list[dict], list[Job]], None] | None = None
               ) -> Iterator[dict]:
    """Rows for every job: `skipped` (output present, unless `force`), then `compiled` / `failed` as
    workers finish. `n_jobs` 0: every core."""
    n_jobs = n_jobs or default_jobs()
    todo, skipped = [], []
    for j in jobs:
        r = None if force else done_row(cfg, j)
        (skipped.append(r) if r is not None else todo.append(j))
    if todo:  # a robot the model refuses fails once here, not in every worker (a rerun skips loading it)
        from motionc.robot import load_robot

        load_robot(cfg.robot)
    for j in todo:
        _remove_stale_temps(j)
    if on_plan:
        on_plan(skipped, todo)
    yield from skipped
    if not todo:
        return
    todo = sorted(todo, key=lambda j: -j.clip.stat().st_size)  # longest first: the pool's makespan is shortest
    if executor == "dask":
        yield from _run_dask(cfg, todo, n_jobs, address)
    elif executor == "local":
        yield from _run_local(cfg, todo, n_jobs)
    else:
        raise MotioncError(f"unknown executor '{executor}' (local or dask)", "--executor")


# -- summary ----------------------------------------------------------------------------------------

def write_summary(outdir: Path, rows: list[dict], stem: str = "summary") -> tuple[Path, Path]:
    """OUTDIR/<stem>.csv and .json, one row per clip sorted by clip, written atomically."""
    from motionc.cache import atomic_write_bytes

    rows = sorted(rows, key=lambda r: r["clip"])
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=SUMMARY_FIELDS, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    outdir.mkdir(parents=True, exist_ok=True)
    c, j = outdir / f"{stem}.csv", outdir / f"{stem}.json"
    atomic_write_bytes(c, buf.getvalue().encode())
    atomic_write_bytes(j, json.dumps([{k: r.get(k, "") for k in SUMMARY_FIELDS} for r in rows], indent=1).encode())
    return c, j


class Progress:
    """One bar for the corpus on a terminal (clips done, frames/s, ETA by clip size); plain lines else."""

    def __init__(self, jobs: list[Job], stream=sys.stderr):
        self.stream, self.tty = stream, stream.isatty()
        self.size = {j.rel: max(1, j.clip.stat().st_size) for j in jobs}
        self.total, self.done_bytes, self.n, self.frames = sum(self.size.values()), 0, 0, 0
        self.t0 = time.perf_counter()

    def update(self, row: dict) -> None:
        self.n += 1
        self.done_bytes += self.size.get(row["clip"], 0)
        self.frames += int(row["frames"] or 0)
        if not self.tty:
            return
        el = time.perf_counter() - self.t0
        eta = el / self.done_bytes * (self.total - self.done_bytes) if self.done_bytes else 0.0
        k = int(30 * self.done_bytes / self.total)
        self.stream.write(f"\r[{'#' * k}{'-' * (30 - k)}] {self.n}/{len(self.size)} clips  "
                          f"{self.frames / max(el, 1e-9):,.0f} frames/s  ETA {int(eta) // 60}:{int(eta) % 60:02d} ")
        self.stream.flush()

    def close(self) -> None:
        if self.tty and self.n:
            self.stream.write("\n")


def _check_writable(outdir: Path) -> None:
    """The output folder can be made and written to, before any clip is compiled (else one line, exit 2)."""
    from motionc.fsio import discard, tmp_path

    try:
        outdir.mkdir(parents=True, exist_ok=True)
        probe = tmp_path(outdir / "probe")
        probe.write_bytes(b"")
        discard(probe)
    except OSError as exc:
        raise MotioncError(f"cannot write the output folder: {exc.strerror or exc}", outdir) from None


def compile_corpus(paths, outdir, robot_spec, solver, backend, smoothing, units, joint_map, frames, do_validate,
                    force, jobs, shard, executor, scheduler, exports=()) -> int:
    """`motionc compile PATH... -o OUTDIR` (the CLI's options): messages, bar, summary; the exit code
    (1 if any clip failed, or with --validate any validation failed)."""
    import click

    corpus = sys.modules[__name__]
    if outdir is None:
        raise MotioncError("a corpus needs an output folder (-o OUTDIR)", "-o")
    if outdir.exists() and not outdir.is_dir():
        raise MotioncError("output exists and is not a folder", outdir)
    from motionc.sources.keypoints import UNITS

    if units is not None and units not in UNITS:  # bad options are refused once here, not on every clip
        try:
            ok = float(units) > 0 and float(units) < float("inf")
        except ValueError:
            ok = False
        if not ok:
            raise MotioncError(f"unknown unit '{units}' (use {', '.join(UNITS)} or metres per unit)", "--units")
    if joint_map is not None and not Path(joint_map).is_file():
        raise MotioncError("file not found", joint_map)
    from motionc.robot.registry import model_path, read_config, require_mjcf, robot_name

    if do_validate:  # refused before any clip is compiled
        rcfg, rfile, _ = read_config(robot_spec)
        require_mjcf(model_path(rcfg, rfile))
    all_jobs = corpus.discover(list(paths), outdir, robot_name(robot_spec))
    if not all_jobs:
        raise MotioncError(f"no clips found (motionc reads {', '.join(CLIP_SUFFIXES)})", paths[0])
    todo_jobs, stem = all_jobs, "summary"
    if shard:
        k, n = corpus.parse_shard(shard)
        todo_jobs, stem = corpus.select_shard(all_jobs, k, n), f"summary.shard-{k}-of-{n}"
    cfg = corpus.CorpusConfig(robot=robot_spec, solver=solver, backend=backend, smoothing=smoothing, units=units,
                              joint_map=str(joint_map) if joint_map else None, frames=frames, validate=do_validate,
                              exports=tuple(exports))
    _check_writable(outdir)  # after every input check: a refused run leaves no output folder
    n_jobs = jobs or corpus.default_jobs()
    bar: dict = {}

    def on_plan(skipped, todo):
        click.echo(f"corpus: {len(todo_jobs)} clip(s){f' (shard {shard} of {len(all_jobs)})' if shard else ''}, "
                   f"{len(skipped)} already compiled, {len(todo)} to compile"
                   + (f" on {n_jobs} {'Dask worker(s)' if executor == 'dask' else 'process(es)'}" if todo else ""),
                   err=True)
        bar["p"] = corpus.Progress(todo)

    rows, failed = [], 0
    t0 = time.perf_counter()
    try:
        for row in corpus.run_corpus(cfg, todo_jobs, n_jobs, force, executor, scheduler, on_plan):
            rows.append(row)
            if row["status"] == "failed":
                failed += 1
                click.echo(f"{chr(13) if sys.stderr.isatty() else ''}motionc: failed: {row['error']}", err=True)
            if row["status"] != "skipped":
                bar["p"].update(row)
    except KeyboardInterrupt:
        if "p" in bar:
            bar["p"].close()
        done = {r["clip"] for r in rows}
        rows += [corpus._row(j, "not run") for j in todo_jobs if j.rel not in done]
        corpus.write_summary(outdir, rows, stem)
        raise
    finally:
        if "p" in bar:
            bar["p"].close()
    csv_path, _ = corpus.write_summary(outdir, rows, stem)
    n_ok = sum(r["status"] == "compiled" for r in rows)
    n_skip = sum(r["status"] == "skipped" for r in rows)
    frames_done = sum(int(r["frames"] or 0) for r in rows if r["status"] == "compiled")
    el = time.perf_counter() - t0
    click.echo(f"corpus: {n_ok} compiled ({frames_done} frames, {el:.1f} s, {frames_done / max(el, 1e-9):,.0f} "
               f"frames/s), {n_skip} skipped, {failed} failed; summary: {csv_path} (and .json)")
    if do_validate:
        bad = sum(r["validation"] == "failed" for r in rows)
        click.echo(f"validation: {bad} of {len(rows) - failed} failed")
    return 1 if failed or (do_validate and any(r["validation"] == "failed" for r in rows)) else 0


__all__ = ["compile_corpus", "CorpusConfig", "Job", "Progress", "Session", "compile_job", "discover", "done_row",
           "parse_shard", "run_corpus", "select_shard", "session", "write_summary"]
