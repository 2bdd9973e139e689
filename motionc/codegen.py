"""Generated code: the HQP step as C (CasADi `Function.generate`), built once and cached.

`build(hqp)` writes `motionc_step.c/.h` for the configured robot and solver options, adds the
runtime (`runtime/motionc_clip.c`: the frame loop), compiles them with the system C compiler
(`-O3 -fPIC -shared`) and caches the library under the user cache directory, keyed by a hash of
everything that changes the code. Concurrent builds of one key are safe: each builds in its own
temporary folder and renames it into place; the loser of the race discards its copy.
`CompiledStepper` runs whole clips in one call into C (ctypes) and exposes the step itself as a
`casadi.external` Function.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from .cache import cache_dir
from .errors import MotioncError
from .hqp import HQP, N_TARGET, SolverOptions
from .robot import Robot

RUNTIME_DIR = Path(__file__).resolve().parent / "runtime"
CFLAGS = ("-O3", "-fPIC", "-shared", "-Wl,-Bsymbolic")  # -Bsymbolic: calls bind inside the library
CODEGEN_VERSION = "2"
LIB_NAME = "libmotionc.so"
# motionc's own modules that shape the generated code: a change to any of them is a new build
_CODE_SOURCES = [Path(__file__).resolve().parent / n
                 for n in ("hqp.py", "kinematics.py", "robot.py", "codegen.py", "collision.py", "scene.py")]


def casadi_dir() -> Path:
    return Path(ca.__file__).resolve().parent


def qp_build_inputs(qpsol: str) -> tuple[list[str], list[Path]]:
    """(include flags, static libraries) the QP solver's generated code needs."""
    if qpsol == "daqp":
        lib = casadi_dir() / "libdaqpstat.a"
        inc = casadi_dir() / "include"
        if not lib.is_file() or not (inc / "daqp" / "api.h").is_file():
            raise MotioncError("the casadi wheel lacks daqp's static library or headers; use --qp qrqp")
        return [f"-I{inc}"], [lib]
    return [], []


def compiler() -> str:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise MotioncError("no C compiler found (install gcc, or set CC); or use --backend interpreted")
    return cc


def _compiler_id(cc: str) -> str:
    try:
        return subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30).stdout.splitlines()[0]
    except (OSError, IndexError, subprocess.SubprocessError):
        return cc


def build_key(robot: Robot, opts: SolverOptions) -> str:
    """Hash of everything that changes the generated code or its build."""
    h = hashlib.sha256()
    r = robot
    for part in (r.model_file.read_bytes(), r.config_file.read_bytes(), opts.key().encode(),
                 ca.__version__.encode(), " ".join(CFLAGS).encode(), _compiler_id(compiler()).encode(),
                 (RUNTIME_DIR / "motionc_clip.c").read_bytes(), (RUNTIME_DIR / "motionc_clip.h").read_bytes(),
                 *[p.read_bytes() for p in _CODE_SOURCES], CODEGEN_VERSION.encode(),
                 Path(opts.scene).read_bytes() if opts.scene else b""):
        h.update(hashlib.sha256(part).digest())
    return h.hexdigest()[:32]


def write_sources(hqp: HQP, folder: Path) -> list[Path]:
    """Generated step (`motionc_step.c/.h`) and the runtime (`motionc_clip.c/.h`) into `folder`."""
    folder.mkdir(parents=True, exist_ok=True)
    cwd = os.getcwd()
    try:
        os.chdir(folder)  # CodeGenerator writes into the working directory
        cg = ca.CodeGenerator("motionc_step.c", {"with_header": True})
        cg.add(hqp.step)
        cg.add(hqp.tasks.fk.expand() if hasattr(hqp.tasks.fk, "expand") else hqp.tasks.fk)
        cg.generate()
    finally:
        os.chdir(cwd)
    for name in ("motionc_clip.c", "motionc_clip.h"):
        shutil.copyfile(RUNTIME_DIR / name, folder / name)
    return [folder / n for n in ("motionc_step.c", "motionc_step.h", "motionc_clip.c", "motionc_clip.h")]


@dataclass(frozen=True)
class Build:
    library: Path
    key: str
    cached: bool
    seconds: float  # generation + compilation, or the cache lookup


def _run_compiler(cmd: list[str], what: str) -> None:
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise MotioncError(f"C compilation of {what} failed: {(p.stderr.strip().splitlines() or ['?'])[0]}")


def _build_folder(final: Path, lib: Path, make) -> None:
    """Run `make(tmp)` in a fresh temporary folder beside `final`, then rename it into place
    (atomic). If another process got there first, its build is kept and ours discarded."""
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", dir=final.parent))
    try:
        make(tmp)
        try:
            os.rename(tmp, final)
        except OSError:
            if not lib.is_file():
                raise
            shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def cached_build(robot: Robot, opts: SolverOptions) -> Build | None:
    """The cached library for this robot and these options, if it was built before."""
    t0 = time.perf_counter()
    key = build_key(robot, opts)
    lib = cache_dir("codegen") / key / LIB_NAME
    return Build(lib, key, True, time.perf_counter() - t0) if lib.is_file() else None


def build(hqp: HQP) -> Build:
    """The compiled library for this HQP: from the cache, or generated, compiled and cached."""
    t0 = time.perf_counter()
    key = build_key(hqp.robot, hqp.opts)
    root = cache_dir("codegen")
    final = root / key
    lib = final / LIB_NAME
    if lib.is_file():
        return Build(lib, key, True, time.perf_counter() - t0)

    def make(tmp: Path) -> None:
        write_sources(hqp, tmp)
        inc, libs = qp_build_inputs(hqp.opts.qpsol)
        cmd = [compiler(), *CFLAGS, *inc, "-o", str(tmp / LIB_NAME), str(tmp / "motionc_step.c"),
               str(tmp / "motionc_clip.c"), *map(str, libs), "-lm"]
        _run_compiler(cmd, "the generated step")
        (tmp / "build.json").write_text(json.dumps({"key": key, "command": cmd, "casadi": ca.__version__,
                                                    "robot": hqp.robot.name, "options": hqp.opts.key()}))

    _build_folder(final, lib, make)
    return Build(lib, key, False, time.perf_counter() - t0)


def build_helper(name: str) -> Path:
    """A small robot-independent C helper of runtime/ (e.g. motionc_parse), built once and cached."""
    src = RUNTIME_DIR / f"{name}.c"
    cc = compiler()
    key = hashlib.sha256(src.read_bytes() + _compiler_id(cc).encode() + b"-O2 -fPIC -shared").hexdigest()[:24]
    final = cache_dir("helpers") / f"{name}-{key}"
    lib = final / f"lib{name}.so"
    if lib.is_file():
        return lib
    _build_folder(final, lib, lambda tmp: _run_compiler(
        [cc, "-O2", "-fPIC", "-shared", "-o", str(tmp / lib.name), str(src)], name))
    return lib


class InterpretedStepper:
    """The step evaluated by CasADi's virtual machine; the frame loop is a `mapaccum`.

    `step(q, t, dt, vscale) -> q_next` and `fk(q) -> root-frame poses` are CasADi Functions."""

    backend = "interpreted"
    CHUNK = 512

    def __init__(self, robot: Robot, opts: SolverOptions, hqp: HQP | None = None):
        self.robot, self.opts = robot, opts
        self.n = robot.nq
        if hqp is not None or self.backend == "interpreted":
            self.hqp = hqp or HQP(robot, opts)
            self.step, self.fk = self.hqp.step, self.hqp.tasks.fk
        self._maps: dict[int, ca.Function] = {}

    def poses(self, q: np.ndarray) -> list[np.ndarray]:
        """`fk` over frames (N, n): the six outputs, each (rows, N) (rotations (3, 3N))."""
        return [np.asarray(o) for o in self.fk.map(q.shape[0])(q.T)]

    def _accum(self, m: int) -> ca.Function:
        if m not in self._maps:
            self._maps[m] = self.step.mapaccum(m)
        return self._maps[m]

    def run(self, q0: np.ndarray, targets: np.ndarray, dt: float, vscale: float = 1.0, progress=None) -> np.ndarray:
        N = targets.shape[0]
        Q = np.empty((N, self.n))
        q = np.asarray(q0, dtype=float)
        failed = np.zeros(N, dtype=bool)
        slack = np.zeros(N)
        bad_t = ~np.all(np.isfinite(targets), axis=1)
        if bad_t.any():  # as the C runtime does: a frame with a non-finite target holds the configuration
            k = int(np.argmax(bad_t))
            if k:
                Q[:k] = self.run(q, targets[:k], dt, vscale)
                failed[:k], slack[:k] = self.last_failed, self.last_slack
            Q[k] = Q[k - 1] if k else q
            failed[k] = True
            if k + 1 < N:
                Q[k + 1:] = self.run(Q[k], targets[k + 1:], dt, vscale)
                failed[k + 1:], slack[k + 1:] = self.last_failed, self.last_slack
            self.last_failed, self.last_slack = failed, slack
            return Q
        for i in range(0, N, self.CHUNK):
            m = min(self.CHUNK, N - i)
            qo, so = self._accum(m)(q, targets[i:i + m].T, dt, vscale)
            Q[i:i + m] = np.asarray(qo).T
            slack[i:i + m] = np.asarray(so).ravel()
            bad = ~np.all(np.isfinite(Q[i:i + m]), axis=1)
            if bad.any():  # hold the configuration from the first failed frame on, then go on from there
                k = i + int(np.argmax(bad))
                failed[k] = True
                Q[k] = Q[k - 1] if k > 0 else q
                if k + 1 < N:
                    Q[k + 1:] = self.run(Q[k], targets[k + 1:], dt, vscale)
                    failed[k + 1:], slack[k + 1:] = self.last_failed, self.last_slack
                self.last_failed, self.last_slack = failed, slack
                return Q
            q = Q[i + m - 1]
            if progress:
                progress(m)
        self.last_failed, self.last_slack = failed, slack
        return Q

    def run_last(self, Q0: np.ndarray, targets: np.ndarray, dt: float, vscale: float) -> np.ndarray:
        """Batch (B, n) starts, each run over its own (M, 30) targets (B, M, 30): last configurations."""
        B, M = targets.shape[0], targets.shape[1]
        f = self._accum(M).map(B)
        out = np.asarray(f(Q0.T, targets.transpose(2, 0, 1).reshape(N_TARGET, B * M), dt, vscale)[0])
        return out.reshape(self.n, B, M)[:, :, -1].T


class CompiledStepper(InterpretedStepper):
    """The generated C step; a whole clip is one call into C. A cached build needs no symbolic
    construction at all: `step` and `fk` are `casadi.external` Functions of the library."""

    backend = "compiled"

    def __init__(self, robot: Robot, opts: SolverOptions):
        b = cached_build(robot, opts)
        super().__init__(robot, opts, hqp=None if b else HQP(robot, opts))
        self.build = b or build(self.hqp)
        self.lib = ctypes.CDLL(str(self.build.library))
        dp = ctypes.POINTER(ctypes.c_double)
        self.lib.motionc_run_clip.argtypes = [ctypes.c_int, ctypes.c_double, ctypes.c_double, dp, dp, dp,
                                              ctypes.c_void_p, ctypes.c_void_p]
        self.lib.motionc_run_clip.restype = ctypes.c_int
        if self.lib.motionc_nq() != self.n:
            raise MotioncError(f"compiled library {self.build.library} does not match the robot")
        self.step = ca.external("motionc_step", str(self.build.library))
        self.fk = ca.external("fk_root", str(self.build.library))
        self.failed_steps = 0  # frames whose step failed (held their configuration), over all runs
        self.lib.motionc_fk_frames.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p]
        self.lib.motionc_fk_frames.restype = ctypes.c_int

    def poses(self, q: np.ndarray) -> list[np.ndarray]:
        """`fk` over frames (N, n) in one C call: the six outputs, each (rows, N) as fk.map would give."""
        q = np.ascontiguousarray(q, dtype=np.float64)
        N = q.shape[0]
        out = np.empty((N, N_TARGET))
        if self.lib.motionc_fk_frames(N, q.ctypes.data, out.ctypes.data) != 0:
            raise MotioncError("forward kinematics failed in the compiled library")
        p_wl, p_wr, R_wl, R_wr = out[:, 0:3], out[:, 3:6], out[:, 6:15], out[:, 15:24]
        # fk.map gives R as (3, 3N) with frame k's matrix in columns 3k..3k+2
        Rm = [R.reshape(N, 3, 3).transpose(2, 0, 1).reshape(3, 3 * N) for R in (R_wl, R_wr)]
        return [p_wl.T, p_wr.T, Rm[0], Rm[1], out[:, 24:27].T, out[:, 27:30].T]

    def run(self, q0: np.ndarray, targets: np.ndarray, dt: float, vscale: float = 1.0, progress=None) -> np.ndarray:
        N = targets.shape[0]
        T = np.ascontiguousarray(targets, dtype=np.float64)
        q0 = np.ascontiguousarray(q0, dtype=np.float64)
        Q = np.empty((N, self.n))
        dp = ctypes.POINTER(ctypes.c_double)
        status = np.zeros(N, dtype=np.intc)
        slack = np.zeros(N)
        failed = self.lib.motionc_run_clip(N, float(dt), float(vscale), q0.ctypes.data_as(dp), T.ctypes.data_as(dp),
                                           Q.ctypes.data_as(dp), status.ctypes.data, slack.ctypes.data)
        if failed < 0:
            raise MemoryError("motionc_run_clip: out of memory")
        self.failed_steps += failed
        self.last_failed = status.astype(bool)
        self.last_slack = slack
        if progress:
            progress(N)
        return Q

    def run_last(self, Q0: np.ndarray, targets: np.ndarray, dt: float, vscale: float) -> np.ndarray:
        return np.stack([self.run(Q0[b], targets[b], dt, vscale)[-1] for b in range(Q0.shape[0])])


def stepper(robot: Robot, opts: SolverOptions, backend: str = "compiled") -> InterpretedStepper:
    if backend == "interpreted":
        return InterpretedStepper(robot, opts)
    if backend == "compiled":
        return CompiledStepper(robot, opts)
    raise MotioncError(f"unknown backend '{backend}' (compiled or interpreted)", "--backend")


CMAKE_TEMPLATE = """cmake_minimum_required(VERSION 3.13)
project(motionc_{robot} C)
# Generated by motionc {version}: the HQP step of robot '{robot}' ({solver}, {qpsol}).
set(CMAKE_C_STANDARD 99)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
add_library(motionc STATIC motionc_step.c motionc_clip.c)
target_include_directories(motionc PUBLIC ${{CMAKE_CURRENT_SOURCE_DIR}})
{qp_block}target_link_libraries(motionc PUBLIC m)
add_executable(motionc_example example.c)
target_link_libraries(motionc_example PRIVATE motionc)
"""

DAQP_BLOCK = """add_library(daqp STATIC IMPORTED)
set_target_properties(daqp PROPERTIES IMPORTED_LOCATION ${CMAKE_CURRENT_SOURCE_DIR}/third_party/daqp/lib/libdaqpstat.a)
target_include_directories(motionc PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/third_party/daqp/include)
target_link_libraries(motionc PUBLIC daqp)
"""

README_TEMPLATE = """# motionc generated HQP step - robot `{robot}`

Generated by motionc {version} from `{model}` with solver `{solver}` (QP: `{qpsol}`,
{iterations} iterations per frame). Plain C99; links only libm{qp_link}.
{constraints}

    cmake -S . -B build && cmake --build build
    ./build/motionc_example targets.csv q0.csv {dt} out.csv

## Calling it from a control loop

```c
#include "motionc_clip.h"

motionc_workspace* ws = motionc_alloc();       /* once, before the loop: the only allocation */
double q[{nq}] = {{ ... }}, q_next[{nq}], target[MOTIONC_TARGET_SIZE];
for (;;) {{                                       /* one mocap frame (or control tick) per call */
    fill_target(target);                        /* see below */
    if (motionc_solve_frame(ws, q, target, dt, 1.0, q_next) != 0) {{ /* hold q */ }}
    memcpy(q, q_next, sizeof q);
}}
motionc_free(ws);
```

- **Memory**: `motionc_alloc` allocates the solver's work arrays once; `motionc_solve_frame` does not
  allocate{daqp_alloc_note}. `motionc_run_clip` allocates and frees a workspace itself.
- **Threads**: a workspace is not thread-safe; use one per thread, and allocate them all before
  the threads start (allocation is not thread-safe either). Different workspaces run concurrently.
- **Time**: the example prints the time per frame it measured (median over whole-clip runs).

## Inputs and outputs (SI units)

`q` and `q_next`: joint positions in rad, {nq} values in this order:

{joints}

`target`: 30 values in the robot's root frame `{root}` (x forward, y left, z up for the bundled
robots), metres:

| index | what |
| --- | --- |
| 0-2 | left wrist position (frame `{lw}`) |
| 3-11 | left wrist rotation matrix, column-major (columns = frame axes in the root frame) |
| 12-14 | right wrist position (frame `{rw}`) |
| 15-23 | right wrist rotation matrix, column-major |
| 24-26 | left elbow position (frame `{le}`) |
| 27-29 | right elbow position (frame `{re}`) |

`dt`: the frame time in s. Each call moves from `q` (taken as the configuration at the start of the
frame) towards the targets: wrist pose first, elbow position second, with the joint limits below and
|q_next - q| <= v_max dt held exactly.

| joint | lower (rad) | upper (rad) | v_max (rad/s) |
| --- | ---: | ---: | ---: |
{limits}

Locked joints (held during retargeting): {locked}.
"""


def write_bundle(hqp: HQP, folder: Path) -> list[Path]:
    """A self-contained C library: generated step, runtime, example, CMakeLists.txt, README, QP solver."""
    from . import __version__

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    files = write_sources(hqp, folder)
    shutil.copyfile(RUNTIME_DIR / "example.c", folder / "example.c")
    files.append(folder / "example.c")
    r, o = hqp.robot, hqp.opts
    qp_block = ""
    if o.qpsol == "daqp":
        inc, libs = qp_build_inputs("daqp")
        d = folder / "third_party" / "daqp"
        (d / "lib").mkdir(parents=True, exist_ok=True)
        shutil.copyfile(libs[0], d / "lib" / "libdaqpstat.a")
        src_inc = casadi_dir() / "include" / "daqp"
        shutil.copytree(src_inc, d / "include" / "daqp", dirs_exist_ok=True)
        lic = casadi_dir() / "include" / "licenses" / "daqp-external" / "LICENSE"
        if lic.is_file():
            shutil.copyfile(lic, d / "LICENSE")
        (d / "README.md").write_text(
            "DAQP (https://github.com/darnstrom/daqp), MIT license (LICENSE), as shipped in the casadi "
            f"{ca.__version__} Python wheel: static library built for that wheel's platform, and its headers.\n"
            "For a bundle of C sources only, generate it with `--qp qrqp`.\n")
        qp_block = DAQP_BLOCK
        files.append(d)
    (folder / "CMakeLists.txt").write_text(CMAKE_TEMPLATE.format(
        robot=r.name, version=__version__, solver=o.solver, qpsol=o.qpsol, qp_block=qp_block))
    lim = r.limits
    rows = "\n".join(f"| `{j}` | {lim.lower[i]:.4f} | {lim.upper[i]:.4f} | {lim.velocity[i]:g} |"
                     for i, j in enumerate(r.joint_names))
    joints = "\n".join(f"{i}. `{j}`" for i, j in enumerate(r.joint_names))
    a = r.arms
    (folder / "README.md").write_text(README_TEMPLATE.format(
        robot=r.name, version=__version__, model=r.model_file.name, solver=o.solver, qpsol=o.qpsol,
        iterations=o.iterations, qp_link=" and DAQP (static, `third_party/daqp`, MIT)" if o.qpsol == "daqp" else "",
        dt="0.0083333", nq=r.nq, joints=joints, root=r.root_frame, lw=a["left"].wrist_frame,
        rw=a["right"].wrist_frame, le=a["left"].elbow_frame, re=a["right"].elbow_frame, limits=rows,
        locked=", ".join(f"`{k}` = {v:g}" for k, v in r.locked.items()) or "none",
        daqp_alloc_note=(" (DAQP's setup inside each QP solve does call malloc/free)" if o.qpsol == "daqp" else ""),
        constraints=_constraints_note(hqp)))
    files += [folder / "CMakeLists.txt", folder / "README.md"]
    return files


def _constraints_note(hqp: HQP) -> str:
    cc = hqp.collision
    if cc is None:
        return "Collision avoidance: none (joint limits only)."
    obstacles = sorted({b.name for _, b, _ in cc.pairs if b.name.startswith("scene:")})
    return (f"Collision avoidance: {len(cc.pairs)} capsule pairs kept apart by velocity dampers "
            f"(d_influence {cc.d_influence} m)" + (f", including the scene obstacles {', '.join(obstacles)}"
                                                   if obstacles else "") + ".")


def write_csv(path: Path, header: list[str], rows: np.ndarray) -> None:
    rows = np.atleast_2d(rows)
    lines = [",".join(header)] + [",".join(f"{v:.17g}" for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n")


TARGET_COLUMNS = ([f"lw_p{c}" for c in "xyz"] + [f"lw_R{i}{j}" for j in range(3) for i in range(3)]
                  + [f"rw_p{c}" for c in "xyz"] + [f"rw_R{i}{j}" for j in range(3) for i in range(3)]
                  + [f"le_p{c}" for c in "xyz"] + [f"re_p{c}" for c in "xyz"])
