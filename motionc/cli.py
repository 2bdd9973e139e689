"""The `motionc` command line.

Over 400 lines, on purpose: one click group whose commands are thin edges (options, one-line errors,
exit codes) over the packages that do the work; each command's options sit next to it, so splitting
the file would only scatter them.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import click

from motionc import __version__, fsio
from motionc.cliexit import MotioncGroup
from motionc.errors import MotioncError

# The solver's choices (motionc.robot.config), spelled out: importing them loads numpy, and `motionc
# --version` / `--help` should not (tests/test_corpus.py keeps the two equal).
SOLVERS = ("qp", "wqp", "hqp-original", "hqp-nullspace")
QP_BACKENDS = ("daqp", "qrqp")

# One BLAS thread unless the user says otherwise (before numpy loads it): the linear algebra here is per
# frame and small (n ~ 14), where OpenBLAS's threads cost more than they give (smoothing 0.135 -> 0.085 s
# wall on cmu_mb_01_01, same results), and a corpus already runs one process per core.
for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_v, "1")
# Offscreen rendering without a display: MuJoCo picks its OpenGL backend when it is first imported.
if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
    os.environ.setdefault("MUJOCO_GL", "egl")


@click.group(cls=MotioncGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="motionc")
def main() -> None:
    """motionc - compile human motion capture into humanoid robot joint trajectories.

    Exit codes: 0 success, 1 validation failed, 2 bad input (one line naming the file or option),
    130 Ctrl-C, 143 SIGTERM, 129 SIGHUP (docs/robustness.md)."""


def _collision_options(f):
    """--avoid-collisions and --scene, for every command that builds the HQP step."""
    f = click.option("--scene", type=click.Path(path_type=Path), default=None,
                     help="TOML scene of obstacles (spheres, capsules) in the robot's root frame, kept clear of as "
                          "collisions are (docs/collision.md).")(f)
    return click.option("--avoid-collisions/--no-avoid-collisions", "avoid", default=None,
                        help="Self-collision avoidance in the HQP step [default: the robot config's [collision] "
                             "enabled].")(f)


def _solver_options(robot, solver, qpsol, avoid, scene):
    """SolverOptions from the robot config and the command line; a bad scene file is one line here."""
    from motionc.solver.options import SolverOptions

    if scene is not None:
        from motionc.robot.scene import load_scene

        scene = str(load_scene(scene).path)
    opts = SolverOptions.from_robot(robot, solver=solver, qpsol=qpsol, collision=avoid, scene=scene)
    if opts.collision and not robot.config.collision.pairs:
        raise MotioncError("the robot config lists no [collision] pairs", robot.config_file)
    return opts


@main.command()
@click.argument("paths", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--robot", "robot_spec", default="ruina", show_default=True,
              help="Bundled robot name, a robot folder, or a robot TOML file.")
@click.option("-o", "--output", type=click.Path(path_type=Path), default=None,
              help="One clip: the output .h5 file [default: outputs/<clip>.<robot>.h5]. A corpus (several "
                   "PATHs, a folder or a manifest): the output folder, mirroring the input tree.")
@click.option("--solver", type=click.Choice(SOLVERS), default=None,
              help="Solver formulation [default: robot config, else hqp-nullspace].")
@click.option("--qp", "qpsol", type=click.Choice(QP_BACKENDS), default=None,
              help="QP solver inside each level [default: daqp].")
@click.option("--frames", default=None, metavar="A:B", help="Compile only frames A..B-1 of the clip.")
@click.option("--units", default=None, metavar="UNIT",
              help="Length unit of the clip: m, cm, mm, inch, cmu, or metres per unit [default: inferred].")
@click.option("--joint-map", type=click.Path(path_type=Path), default=None,
              help="TOML joint map (BVH) or marker map (C3D) instead of automatic detection.")
@_collision_options
@click.option("--backend", type=click.Choice(["compiled", "interpreted"]), default="compiled", show_default=True,
              help="Run the HQP step as generated C code, or in CasADi's interpreter.")
@click.option("--rate", type=float, default=None, help="Control rate in Hz [default: the robot config's].")
@click.option("--limits", "policy", type=click.Choice(["time-scale", "track"]), default="time-scale", show_default=True,
              help="Meet velocity/acceleration/jerk limits by slowing the clip down, or by following with lag.")
@click.option("--rest-ends", is_flag=True, help="Start and end at rest (zero velocity and acceleration).")
@click.option("--no-smooth", is_flag=True, help="Write the per-frame IK solution only (no resampling, no limits).")
@click.option("--validate", "do_validate", is_flag=True,
              help="Validate by MuJoCo playback right after compiling (report beside the output).")
@click.option("--no-video", is_flag=True, help="With --validate: skip the video.")
@click.option("--export", "exports", multiple=True, metavar="FORMAT[,FORMAT]",
              help="Also export the trajectory beside the output, as FORMAT (repeatable or a comma list; "
                   "`motionc export --list` names them).")
@click.option("--force", is_flag=True, help="Overwrite an existing output file (a corpus: compile every clip again).")
@click.option("-j", "--jobs", type=click.IntRange(min=0), default=0,
              help="Corpus: worker processes (or Dask workers of a local cluster) [default: every core].")
@click.option("--shard", default=None, metavar="K/N",
              help="Corpus: compile only shard K of N (0 <= K < N; a deterministic split, e.g. for SLURM arrays).")
@click.option("--executor", type=click.Choice(["local", "dask"]), default="local", show_default=True,
              help="Corpus: a local process pool, or Dask (pip install 'motionc[dask]'; docs/corpus.md).")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="With --executor dask: the scheduler's address [default: a local cluster of --jobs workers].")
def compile(paths, robot_spec, output, solver, qpsol, frames, units, joint_map, avoid, scene, backend,  # noqa: A001
            rate, policy, rest_ends, no_smooth, do_validate, no_video, exports, force, jobs, shard, executor,
            scheduler):
    """Compile PATHS into joint trajectories for a robot.

    One clip (a BVH file or C3D markers) with -o FILE.h5 (a path ending in .h5 is always one file); or a
    corpus - several clips, folders (recursive) or text manifests (one path per line) - with -o OUTDIR:
    outputs mirror the input tree, finished ones are skipped on a rerun, OUTDIR/summary.csv and .json get
    one row per clip (docs/corpus.md)."""
    smoothing = None if no_smooth else {"rate": rate, "policy": policy, "rest_ends": rest_ends}
    corpus_opts = jobs or shard or executor != "local" or scheduler
    single = (len(paths) == 1 and not paths[0].is_dir() and paths[0].suffix.lower() not in (".txt", ".list")
              and not (output is not None and output.is_dir() and output.suffix.lower() != ".h5")
              and not corpus_opts)  # -o NAME.h5 always names one file (an existing folder there is refused)
    if not single:
        if output is not None and output.suffix.lower() == ".h5":
            raise MotioncError("names one output file, but this is a corpus run (several clips, a folder, a "
                               "manifest, or --jobs/--shard/--executor): give -o a folder", output)
        from motionc.corpus import compile_corpus

        if exports:
            from motionc.export.formats import parse_formats

            exports = tuple(f.name for f in parse_formats(exports))  # a bad name fails before any work
        sys.exit(compile_corpus(paths, output, robot_spec, dict(solver=solver, qpsol=qpsol, avoid=avoid,
                                                                scene=str(scene) if scene else None),
                                backend, smoothing, units, joint_map, frames, do_validate, force, jobs, shard,
                                executor, scheduler, exports))
    clip = paths[0]
    from motionc.bounds import check_rate
    from motionc.compiler import compile_clip, to_trajectory
    from motionc.export.formats import parse_formats
    from motionc.export.trajectory import write_trajectory
    from motionc.robot import load_robot

    export_formats = parse_formats(exports)  # a bad name fails before any work
    if rate is not None:
        check_rate(rate)
    robot = load_robot(robot_spec)
    if output is None:
        output = Path("outputs") / f"{Path(clip).stem}.{robot.name}.h5"
        output.parent.mkdir(parents=True, exist_ok=True)
    inputs = _inputs(robot, clip, joint_map, scene)
    fsio.check_target(output, inputs, force)  # refused before the work, and again when written
    if do_validate:
        from motionc.robot.registry import require_mjcf

        require_mjcf(robot.model_file)  # refused before the compile, not after it
        fsio.check_folder(_report_dir(output), inputs, "report folder")
    opts = _solver_options(robot, solver, qpsol, avoid, scene)
    bar = {}

    def on_start(n):
        if n >= 1000 and sys.stderr.isatty():
            bar["b"] = click.progressbar(length=n, label="solving", file=sys.stderr)
            bar["b"].__enter__()

    def progress(m):
        if "b" in bar:
            bar["b"].update(m)

    try:
        c = compile_clip(clip, robot, opts, frames=frames, units=units, joint_map=joint_map,
                         progress=progress, on_start=on_start, backend=backend, smoothing=smoothing)
    finally:
        if "b" in bar:
            bar["b"].__exit__(None, None, None)
    write_trajectory(output, to_trajectory(c), force=force, inputs=inputs)
    s = c.summary
    if c.codegen.get("backend") == "compiled":
        how = "cached build" if c.codegen["cached"] else "generated and compiled"
        click.echo(f"compiled step: {how} {c.codegen['key'][:12]} ({c.codegen['codegen_s']:.2f} s)")
    for note in c.notes:
        click.echo(f"note: {note}")
    rows = [
        ("clip", f"{c.clip.path.name} ({c.joint_map.name}, {c.units}, {c.clip.fps:.4g} fps)"),
        ("robot / solver", f"{robot.name} / {opts.solver} ({opts.qpsol}, {backend})"),
        ("frames", f"{s['frames']}"),
        ("wrist error mean / max", f"{s['wrist_pos_err_mean'] * 1e3:.2f} / {s['wrist_pos_err_max'] * 1e3:.2f} mm "
                                   "(to the tracked target: solver accuracy)"),
    ]
    if "wrist_pos_err_mapped_mean" in s:
        rows.append(("  to the mapped target", f"{s['wrist_pos_err_mapped_mean'] * 1e3:.2f} / "
                                               f"{s['wrist_pos_err_mapped_max'] * 1e3:.2f} mm (eq. 2, before any "
                                               f"clamp: what the robot could not do; "
                                               f"{s['frames_far_from_mapped']} frames over 50 mm)"))
    rows += [
        ("wrist orientation mean / max",
         f"{s['wrist_rot_err_mean'] * 57.29578:.2f} / {s['wrist_rot_err_max'] * 57.29578:.2f} deg"),
        ("elbow error mean / max", f"{s['elbow_pos_err_mean'] * 1e3:.1f} / {s['elbow_pos_err_max'] * 1e3:.1f} mm"),
        ("frames clamped", f"{s['frames_clamped']}"),
        ("frames at a joint limit", f"{s['frames_at_limit']}"),
    ]
    if opts.scene:
        rows.append(("scene", f"{Path(opts.scene).name}: kept clear of its obstacles"))
    if c.smoothed is not None:
        rows += [
            ("smoothing", f"{s['control_rate']:g} Hz, {s['limits_policy']}, {s['duration_s']:.2f} s "
                          f"({s['time_added_s']:+.2f} s), deviation from IK {s['max_deviation_rad']:.4f} rad"),
            ("peak / limit", f"velocity {s['peak_velocity_ratio']:.2f}, acceleration "
                             f"{s['peak_acceleration_ratio']:.2f}, jerk {s['peak_jerk_ratio']:.2f}, "
                             f"joint force {s.get('peak_torque_ratio', float('nan')):.2f}"),
        ]
    rows += [
        ("time", f"{c.timings['total_s']:.2f} s ({s['frames'] / c.timings['total_s']:.0f} frames/s; "
                 f"solve {s['solve_time_per_frame_s'] * 1e6:.0f} us/frame)"),
        ("output", str(output)),
    ]
    w = max(len(k) for k, _ in rows)
    for k, v in rows:
        click.echo(f"  {k:<{w}}  {v}")
    if export_formats:
        from motionc.export.formats import default_output, write_motion
        from motionc.export.motion import load_motion

        motion = load_motion(output)
        for fmt in export_formats:
            done = write_motion(motion, fmt, default_output(output, fmt), True, [*inputs, output])
            click.echo(f"  {'export ' + fmt.name:<{w}}  {done}")
    if do_validate:
        sys.exit(_run_validation(output, _report_dir(output), not no_video))


def _inputs(robot, *paths) -> list[Path]:
    """The files a command reads (never written over, motionc.fsio); a device or FIFO is refused here."""
    return [fsio.check_input(p) for p in (robot.config_file, robot.model_file, *paths) if p is not None]


def _report_dir(path: Path) -> Path:
    return path.with_name(path.stem + ".report")


def _run_validation(path: Path, out: Path, video: bool, fps: float = 30.0, scene: Path | None = None,
                    allow_model_change: bool = False) -> int:
    from motionc.validate import validate

    bar = {}

    def progress(k):
        if "b" not in bar:
            bar["b"] = click.progressbar(length=10**9, label="rendering", file=sys.stderr)
        bar["b"].update(k)

    summary = validate(path, out, video=video, fps=fps, progress=progress if sys.stderr.isatty() else None,
                       scene=scene, allow_model_change=allow_model_change,
                       on_warning=lambda m: click.echo(f"motionc: warning: {m}", err=True))
    if "b" in bar:
        bar["b"].render_finish()
    click.echo(f"validation of {path} ({summary['samples']} samples):")
    for c in summary["checks"]:
        click.echo(f"  {'PASS' if c['passed'] else 'FAIL'}  {c['name']:<22} {c['detail']}")
    click.echo(f"  report: {out}/ (summary.json, joints.png, tasks.png"
               f"{', video.mp4, contact_sheet.png' if video else ''})")
    click.echo("validation passed" if summary["passed"] else "validation FAILED")
    return 0 if summary["passed"] else 1


def _allow_model_change(f):
    return click.option("--allow-model-change", is_flag=True,
                        help="Go on (with a warning) when the robot model's sha256 differs from the file's.")(f)


@main.command("validate")
@click.argument("file", type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(path_type=Path), default=None,
              help="Report folder [default: FILE without .h5, plus .report].")
@click.option("--no-video", is_flag=True, help="Skip rendering the MP4.")
@click.option("--fps", type=float, default=30.0, show_default=True, help="Video frame rate (0 < fps <= 240).")
@click.option("--scene", type=click.Path(path_type=Path), default=None,
              help="Check against this scene's obstacles too [default: the scene FILE was compiled with].")
@_allow_model_change
def validate_cmd(file, output, no_video, fps, scene, allow_model_change):
    """Play FILE back in MuJoCo: checks (exit 0 all pass, 1 any fails), plots and a video.

    FILE is checked first (format, datasets, finite values, increasing time, the robot model's sha256);
    the report folder is built beside its final name and renamed into place."""
    if scene is not None:
        fsio.check_input(scene, "scene")
    sys.exit(_run_validation(file, output or _report_dir(file), not no_video, fps, scene, allow_model_change))


@main.command("export")
@click.argument("file", type=click.Path(path_type=Path), required=False)
@click.option("-f", "--format", "fmt", default=None, metavar="FORMAT",
              help="Output format (`--list` names them): csv, npz, mcap, gmr, amp, html.")
@click.option("-o", "--output", type=click.Path(path_type=Path), default=None,
              help="Output file [default: FILE with the format's suffix, beside it].")
@click.option("--fps", type=float, default=None, help="Resample to this rate (Hz) [default: the file's rate].")
@click.option("--list", "list_formats", is_flag=True, help="List the formats and exit.")
@click.option("--force", is_flag=True, help="Overwrite an existing output file.")
def export_cmd(file, fmt, output, fps, list_formats, force):
    """Export trajectory FILE (.h5) for another program: the robot's whole configuration (root pose,
    locked and tracked joints, model joint order, with names). Schemas: docs/exports.md."""
    from motionc.export.formats import FORMATS, default_output, export, get_format

    if list_formats:
        for f in FORMATS.values():
            extra = f"  (needs: pip install 'motionc[{f.extra}]')" if f.extra else ""
            click.echo(f"{f.name:<6} {f.suffix:<9} {f.summary}{extra}")
        return
    if file is None:
        raise MotioncError("give a trajectory FILE (.h5) to export", "motionc export")
    if fmt is None:
        raise MotioncError(f"give --format (one of: {', '.join(FORMATS)})", file)
    f = get_format(fmt)
    out = output if output is not None else default_output(file, f)
    if fps is not None:
        from motionc.bounds import MAX_RATE_HZ, check_range

        check_range(fps, "--fps", 0.0, MAX_RATE_HZ, " Hz")
    fsio.check_target(out, [file], force)  # never over /dev/null, a folder or the input; --force to replace
    click.echo(f"wrote {export(file, f, out, fps, force)} ({f.name})")


@main.command()
@click.argument("file", type=click.Path(path_type=Path))
@click.option("--html", "html_out", type=click.Path(path_type=Path), default=None,
              help="Write a self-contained HTML player here instead of opening a window "
                   "(the default when there is no display: FILE with .html, beside it).")
def view(file, html_out):
    """Replay FILE in MuJoCo's interactive viewer; without a display, write an HTML player a browser opens."""
    import os
    import time as _time

    from motionc.export.trajectory import check_trajectory, read_trajectory

    traj = read_trajectory(file)
    check_trajectory(traj, file, need_model=False)
    if html_out is not None or not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        from motionc.export.formats import FORMATS, default_output, export

        out = export(file, "html", html_out or default_output(file, FORMATS["html"]))
        if html_out is None:
            click.echo("no display (DISPLAY is not set): wrote an HTML player instead", err=True)
        click.echo(f"open in a browser: {out.resolve().as_uri()}")
        return
    import mujoco.viewer
    import numpy as np

    from motionc.validate import Playback

    pb = Playback(traj)
    Q, T = traj["q"], traj["time"]
    with mujoco.viewer.launch_passive(pb.m, pb.d) as v:
        start = _time.perf_counter()
        while v.is_running():
            k = min(int(np.searchsorted(T, (_time.perf_counter() - start) % max(T[-1], 1e-9))), len(T) - 1)
            pb.set(Q[k])
            mujoco.mj_forward(pb.m, pb.d)
            v.sync()
            _time.sleep(1 / 60)


@main.command()
@click.option("--robot", "robot_spec", default="ruina", show_default=True,
              help="Bundled robot name, a robot folder, or a robot TOML file.")
@click.option("-o", "--output", type=click.Path(path_type=Path), required=True, help="Folder to write the bundle to.")
@click.option("--solver", type=click.Choice(SOLVERS), default=None, help="Solver formulation.")
@click.option("--qp", "qpsol", type=click.Choice(QP_BACKENDS), default=None,
              help="QP solver: daqp (static library, x86-64 Linux) or qrqp (C sources only).")
@click.option("--clip", type=click.Path(path_type=Path), default=None,
              help="Also write this clip's targets.csv, q0.csv and expected_q.csv for the example.")
@_collision_options
@click.option("--force", is_flag=True, help="Replace an existing bundle folder motionc wrote.")
def codegen(robot_spec, output, solver, qpsol, clip, avoid, scene, force):
    """Write an embeddable C library of the HQP step (sources, CMakeLists.txt, example, README).

    Every input is checked (and the clip compiled) before anything is written; the bundle is built
    in a temporary folder beside OUTPUT and renamed into place at the end."""
    from motionc.export.bundle import TARGET_COLUMNS, is_bundle, write_bundle, write_csv
    from motionc.robot import load_robot
    from motionc.solver.hqp import HQP

    robot = load_robot(robot_spec)
    inputs = _inputs(robot, clip, scene)
    fsio.check_replaceable(output, is_bundle if force else None, inputs, "output",
                           ", and is not a motionc bundle" if force else " (--force replaces a bundle motionc wrote)")
    opts = _solver_options(robot, solver, qpsol, avoid, scene)
    c = None
    if clip is not None:
        from motionc.compiler import compile_clip

        c = compile_clip(clip, robot, opts)
    hqp = HQP(robot, opts)
    with fsio.atomic_folder(output, is_bundle if force else None, inputs) as tmp:
        write_bundle(hqp, tmp)
        if c is not None:
            write_csv(tmp / "targets.csv", TARGET_COLUMNS, c.targets.packed())
            write_csv(tmp / "q0.csv", list(robot.joint_names), c.solution.q_start)
            # the frame loop the example runs (the compile's passes, e.g. the global IK's repairs,
            # are not part of the step: where they acted, c.solution.q differs from it)
            from motionc.solver.backends import stepper

            q_loop = stepper(robot, opts).run(c.solution.q_start, c.targets.packed(), c.clip.frame_time)
            write_csv(tmp / "expected_q.csv", list(robot.joint_names), q_loop)
    click.echo(f"wrote {output}/ (robot {robot.name}, {opts.solver}, {opts.qpsol}); build it with:")
    click.echo(f"  cmake -S {output} -B {output}/build && cmake --build {output}/build")
    if c is not None:
        click.echo(f"  {output}/build/motionc_example {output}/targets.csv {output}/q0.csv "
                   f"{c.clip.frame_time!r} out.csv")


@main.command()
@click.argument("file", type=click.Path(path_type=Path))
@_allow_model_change
def inspect(file, allow_model_change):
    """Show what a trajectory FILE holds (checked first, as validate checks it; a robot model that is
    not found is a warning here)."""
    from motionc.export.trajectory import check_trajectory, read_trajectory

    t = read_trajectory(file)
    for w in check_trajectory(t, file, allow_model_change, need_model=False):
        click.echo(f"motionc: warning: {w}", err=True)
    a = t.attrs
    click.echo(f"{file}: {a.get('format')} v{a.get('format_version')} (motionc {a.get('motionc_version')})")
    for k in ("robot", "model_file", "root_frame", "clip", "clip_fps", "joint_map", "units", "solver", "qp_solver"):
        click.echo(f"  {k:<16} {a.get(k)}")
    click.echo(f"  {'locked joints':<16} {a.get('locked_joints')}")
    time = t["time"]
    if len(time) > 1:
        click.echo(f"  {'duration':<16} {time[-1] - time[0]:.3f} s, {len(time)} samples "
                   f"({(len(time) - 1) / (time[-1] - time[0]):.1f} Hz)")
    if "limits/velocity" in t.datasets and len(time) > 3:
        import numpy as np

        from motionc.smooth import fd_derivatives

        dt = float(np.median(np.diff(time)))
        v, acc, j = fd_derivatives(t["q"], dt)
        click.echo(f"  {'rate':<16} {1.0 / dt:.1f} Hz ({a.get('limits_policy', 'IK frames, not smoothed')})")
        for name, d, lim in (("velocity", v, t["limits/velocity"]), ("acceleration", acc, t["limits/acceleration"]),
                             ("jerk", j, t["limits/jerk"])):
            r = np.abs(d) / lim
            k = int(np.argmax(r.max(axis=0)))
            click.echo(f"  peak {name:<11} {r.max():.3f} x limit (joint {t['joint_names'][k]})")
    summ = t.summary
    if "wrist_pos_err_mean" in summ:
        click.echo(f"  {'wrist error':<16} to the tracked target (solver accuracy): mean "
                   f"{1e3 * summ['wrist_pos_err_mean']:.2f} mm, p99 {1e3 * summ['wrist_pos_err_p99']:.2f} mm, "
                   f"max {1e3 * summ['wrist_pos_err_max']:.2f} mm")
    if "wrist_pos_err_mapped_mean" in summ:
        click.echo(f"  {'':<16} to the mapped target (what the robot could not do): mean "
                   f"{1e3 * summ['wrist_pos_err_mapped_mean']:.2f} mm, p99 {1e3 * summ['wrist_pos_err_mapped_p99']:.2f}"
                   f" mm, max {1e3 * summ['wrist_pos_err_mapped_max']:.2f} mm; {summ['frames_far_from_mapped']} "
                   f"of {summ.get('frames', '?')} frames over 50 mm")
    click.echo("  datasets:")
    for k, v in t.datasets.items():
        click.echo(f"    /{k:<28} {v.dtype} {tuple(v.shape)}")
    click.echo("  summary:")
    for k, v in t.summary.items():
        click.echo(f"    {k:<28} {v:.6g}" if isinstance(v, float) else f"    {k:<28} {v}")


@main.command("skeleton")
@click.argument("clip", type=click.Path(path_type=Path))
@click.option("--units", default=None, metavar="UNIT",
              help="Length unit of the file (default: inferred or from the file).")
@click.option("--joint-map", type=click.Path(path_type=Path), default=None,
              help="TOML joint map (BVH) or marker map (C3D) instead of detection.")
def skeleton_cmd(clip, units, joint_map):
    """Show how CLIP is read: roles (BVH joints or C3D markers), units, frame rate, and why."""
    from motionc.sources import MarkerClip, load_keypoints

    src = load_keypoints(clip, units, joint_map)
    c, m, kp = src.clip, src.mapping, src.keypoints
    if isinstance(c, MarkerClip):
        click.echo(f"clip    {c.path.name} (C3D, {c.n_frames} frames, {c.fps:.4g} fps, {len(c.labels)} markers)")
        click.echo(f"units   {src.units} ({src.scale:g} m per unit, {'--units' if units else 'POINT:UNITS'})")
        click.echo(f"map     {m.name} ({'--joint-map' if joint_map else 'preset whose markers the file has'}: "
                   f"{m.source})")
        f = m.frame
        side = "left" if "left" in f else "forward"
        click.echo(f"  body frame   origin mean({', '.join(f['origin'])}); {side} "
                   f"{'+'.join(f[side][0])} - {'+'.join(f[side][1])}; up {'+'.join(f['up'][0])} - "
                   f"{'+'.join(f['up'][1])}")
        for s in ("left", "right"):
            if kp.held[s]:
                click.echo(f"  {s:<5} arm    held at the robot's calibration pose")
                continue
            for k, v in m.arms[s].items():
                down = f", {v['down'] * 1000:g} mm down" if v["down"] else ""
                click.echo(f"  {s}_{k:<14} mean({', '.join(v['markers'])}){down}")
    else:
        click.echo(f"clip    {c.path.name} (BVH, {len(c.skeleton.names)} joints, {c.n_frames} frames, "
                   f"{c.fps:.4g} fps)")
        click.echo(f"units   {src.units} ({src.scale:g} m per unit, "
                   f"{'--units' if units else 'inferred from the arm length'})")
        how = ("--joint-map" if joint_map else "detected from topology, names and geometry" if m.name == "auto"
               else f"built-in map (all its joints exist): {m.source}")
        click.echo(f"map     {m.name} ({how})")
        pose = lambda k: "rest pose (all channels zero)" if k is None else f"frame {k}"  # noqa: E731
        click.echo(f"  reference pose  {pose(m.reference)} (pelvis frame, finger geometry); "
                   f"{pose(m.hand_reference)} (left/right, finger-less hands)")
        for role, name in m.joints.items():
            click.echo(f"  {role:<17} {name}")
        for w in m.why:
            click.echo(f"why: {w}")
    click.echo(f"arms    upper arm {kp.upper_arm['left']:.3f} / {kp.upper_arm['right']:.3f} m, forearm "
               f"{kp.forearm['left']:.3f} / {kp.forearm['right']:.3f} m (left / right)")
    for n in src.notes:
        click.echo(f"note: {n}")


@main.command()
def robots():
    """List the bundled robots."""
    from motionc.robot import bundled_robots, load_robot

    for name in bundled_robots():
        r = load_robot(name)
        click.echo(f"{name:<10} {r.nq} active joints, {r.control_rate:g} Hz  {r.config.description}")


@main.group("robot", cls=MotioncGroup)
def robot_group() -> None:
    """Onboard a robot model (MJCF or URDF)."""


@robot_group.command("init")
@click.argument("model", type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(path_type=Path), required=True,
              help="Folder to write robot.toml into (created if missing).")
@click.option("--force", is_flag=True, help="Overwrite an existing robot.toml.")
def robot_init(model, output, force):
    """Write OUTPUT/robot.toml for MODEL: arms, frames, locked joints, limits, calibration pose."""
    from motionc.robot.onboard import describe, init_robot

    ob = init_robot(model, output, force=force)
    for line in describe(ob):
        click.echo(line)
    click.echo(f"wrote {output / 'robot.toml'}  (try: motionc compile CLIP --robot {output})")


@main.command("samples")
@click.option("-o", "--output", type=click.Path(path_type=Path), default=Path("mocap"), show_default=True)
@click.option("--fps", type=float, default=60.0, show_default=True, help="Frame rate (0 < fps <= 1000).")
@click.option("--force", is_flag=True, help="Replace existing files that are not these samples.")
def samples(output, fps, force):
    """Write motionc's own sample clips (box lift, ellipse, cross chest) as BVH (each written atomically;
    an existing file with other content is refused unless --force)."""
    from motionc.bounds import MAX_SAMPLE_FPS, check_range
    from motionc.mocapgen import write_samples

    check_range(fps, "--fps", 0.0, MAX_SAMPLE_FPS, " fps")
    if output.exists() and not output.is_dir():
        raise MotioncError("output exists and is not a folder", output)

    for p in write_samples(output, fps, force):
        click.echo(str(p))


if __name__ == "__main__":
    main()
