"""Generated code: the HQP step as C (CasADi `Function.generate`), built once and cached.

`build(hqp)` writes `motionc_step.c/.h` for the configured robot and solver options, adds the
runtime (`runtime/motionc_clip.c`: the frame loop; `runtime/motionc_search.c`: batched runs and,
with collision pairs, the generated clearance `motionc_clearance.c` over many configurations, for
the global IK; with DAQP, `runtime/motionc_alloc.c`: the allocation cache of `ALLOC_WRAP`),
compiles them with the system C compiler (`-O3 -fPIC -shared`) and caches the library under the
user cache directory, keyed by a hash of everything that changes the code; build.json records the
library's sha256 and size, checked before the library is loaded (a damaged entry is rebuilt).
Concurrent builds of one key are safe and done once: builders take turns on a lock
(`native.build_lock`), the first builds in its own temporary folder and renames it into place, the
others then find it whole and load it.
The steppers that run the library are in `motionc.solver.backends`.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

from motionc import layout
from motionc.cache import cache_dir
from motionc.errors import MotioncError
from motionc.native import (
    RUNTIME_DIR,
    build_folder,
    compiler,
    compiler_id,
    report_rebuilt,
    run_compiler,
    usable_entry,
)
from motionc.robot import Robot
from motionc.solver.options import SolverOptions

if TYPE_CHECKING:
    from motionc.solver.hqp import HQP

CFLAGS = ("-O3", "-fPIC", "-shared", "-Wl,-Bsymbolic")  # -Bsymbolic: calls bind inside the library
CODEGEN_VERSION = "3"
LIB_NAME = "libmotionc.so"
# motionc's own modules that shape the generated code: a change to any of them is a new build
_PKG = Path(__file__).resolve().parent.parent
_CODE_SOURCES = [_PKG / n for n in ("solver/hqp.py", "solver/formulations.py", "solver/collision_rows.py",
                                     "solver/tasks.py", "solver/options.py", "robot/kinematics.py",
                                     "robot/model.py", "solver/build.py", "robot/collision.py", "robot/scene.py",
                                     "layout.py")]


def casadi_dir() -> Path:
    import importlib.util

    spec = importlib.util.find_spec("casadi")  # its folder, without loading it
    if spec is None or not spec.origin:
        raise MotioncError("casadi is not installed (pip install casadi)")
    return Path(spec.origin).resolve().parent


@lru_cache(maxsize=1)
def casadi_version() -> str:
    """CasADi's version for the cache key, from its wheel's metadata folder beside the package (found
    without importing CasADi: a cached build loads none); imported when that folder is not unique."""
    found = sorted(casadi_dir().parent.glob("casadi-*.dist-info"))
    if len(found) == 1:
        return found[0].name[len("casadi-"):-len(".dist-info")]
    import casadi

    return casadi.__version__


# DAQP allocates and frees its workspace on every solve and times setup and solve: within the
# library, malloc/free/calloc/realloc and clock_gettime go to runtime/motionc_alloc.c (a small-block
# cache and a clock nothing reads: ~15 % of a collision-avoiding step, results bit for bit the same)
ALLOC_WRAP = "-Wl," + ",".join(f"--wrap={f}" for f in ("malloc", "free", "calloc", "realloc", "clock_gettime"))


def qp_build_inputs(qpsol: str) -> tuple[list[str], list[Path]]:
    """(include flags, static libraries) the QP solver's generated code needs."""
    if qpsol == "daqp":
        lib = casadi_dir() / "libdaqpstat.a"
        inc = casadi_dir() / "include"
        if not lib.is_file() or not (inc / "daqp" / "api.h").is_file():
            raise MotioncError("the casadi wheel lacks daqp's static library or headers; use --qp qrqp")
        return [f"-I{inc}"], [lib]
    return [], []


def alloc_inputs(qpsol: str) -> tuple[list[str], list[Path]]:
    """(link flags, C sources) of the allocation cache (`ALLOC_WRAP`) for the cached library: with
    DAQP only (the embeddable bundle links the plain solver), and only where the linker is GNU ld or
    lld on Linux (`--wrap`; Apple's ld64 has no such option: there the library links the plain solver)."""
    if qpsol != "daqp" or not sys.platform.startswith("linux"):
        return [], []
    return [ALLOC_WRAP], [RUNTIME_DIR / "motionc_alloc.c"]



def build_key(robot: Robot, opts: SolverOptions) -> str:
    """Hash of everything that changes the generated code or its build."""
    h = hashlib.sha256()
    r = robot
    for part in (r.model_file.read_bytes(), r.config_file.read_bytes(), opts.key().encode(),
                 casadi_version().encode(), " ".join(CFLAGS).encode(), compiler_id(compiler()).encode(),
                 (RUNTIME_DIR / "motionc_clip.c").read_bytes(), (RUNTIME_DIR / "motionc_clip.h").read_bytes(),
                 (RUNTIME_DIR / "motionc_search.c").read_bytes(), (RUNTIME_DIR / "motionc_alloc.c").read_bytes(),
                 *[p.read_bytes() for p in _CODE_SOURCES], CODEGEN_VERSION.encode(),
                 Path(opts.scene).read_bytes() if opts.scene else b""):
        h.update(hashlib.sha256(part).digest())
    return h.hexdigest()[:32]


def write_sources(hqp: HQP, folder: Path) -> list[Path]:
    """Generated step (`motionc_step.c/.h`) and the runtime (`motionc_clip.c/.h`) into `folder`."""
    import casadi as ca

    folder.mkdir(parents=True, exist_ok=True)
    cg = ca.CodeGenerator("motionc_step.c", {"with_header": True})
    cg.add(hqp.step)
    cg.add(hqp.tasks.fk.expand() if hasattr(hqp.tasks.fk, "expand") else hqp.tasks.fk)
    cg.generate(f"{folder}{os.sep}")  # a prefix: no chdir, safe in threads
    for name in ("motionc_clip.c", "motionc_clip.h"):
        shutil.copyfile(RUNTIME_DIR / name, folder / name)
    (folder / "motionc_layout.h").write_text(layout.c_header())
    return [folder / n for n in ("motionc_step.c", "motionc_step.h", "motionc_clip.c", "motionc_clip.h",
                                 "motionc_layout.h")]


def clearance_function_sx(hqp: HQP):
    """`motionc_clearance(q) -> min over the pairs of d - d_safe` (m), SX, of the HQP's collision
    pairs (the same capsules and minimum distances as its rows; `robot.collision.clearance_function`
    computes the same in CasADi's VM), or None without collision pairs."""
    import casadi as ca

    if hqp.collision is None:
        return None
    q = ca.SX.sym("q", hqp.n)
    ds = ca.DM([p[2] for p in hqp.collision.pairs])
    return ca.Function("motionc_clearance", [q], [ca.mmin(hqp.distance_fun(q) - ds)]).expand()


def write_search_sources(hqp: HQP, folder: Path) -> tuple[list[Path], list[str]]:
    """The search helpers (`runtime/motionc_search.c`) and, with collision pairs, the generated
    clearance (`motionc_clearance.c/.h`) into `folder`: (C files to compile, extra flags)."""
    import casadi as ca

    shutil.copyfile(RUNTIME_DIR / "motionc_search.c", folder / "motionc_search.c")
    f = clearance_function_sx(hqp)
    if f is None:
        return [folder / "motionc_search.c"], []
    cg = ca.CodeGenerator("motionc_clearance.c", {"with_header": True})
    cg.add(f)
    cg.generate(f"{folder}{os.sep}")
    return [folder / "motionc_search.c", folder / "motionc_clearance.c"], ["-DMOTIONC_WITH_CLEARANCE"]


@dataclass(frozen=True)
class Build:
    library: Path
    key: str
    cached: bool
    seconds: float  # generation + compilation, or the cache lookup
    repaired: str | None = None  # why the cache entry was rebuilt (it was damaged), else None



_DAMAGED: dict[str, str] = {}  # key -> why its entry was removed by cached_build, told by build()


def cached_build(robot: Robot, opts: SolverOptions) -> Build | None:
    """The cached library for this robot and these options, if it was built before and is whole
    (sha256 and size against build.json, checked before anything loads it; `native.usable_entry`)."""
    t0 = time.perf_counter()
    key = build_key(robot, opts)
    final = cache_dir("codegen") / key
    ok, why = usable_entry(final, final / LIB_NAME)
    if why:
        _DAMAGED[key] = why
    return Build(final / LIB_NAME, key, True, time.perf_counter() - t0) if ok else None


def build(hqp: HQP) -> Build:
    """The compiled library for this HQP: from the cache (verified), or generated, compiled and
    cached. A damaged entry is rebuilt, with one line on stderr saying so."""
    t0 = time.perf_counter()
    key = build_key(hqp.robot, hqp.opts)
    root = cache_dir("codegen")
    final = root / key
    lib = final / LIB_NAME
    ok, why = usable_entry(final, lib)
    why = why or _DAMAGED.pop(key, None)
    if ok:
        return Build(lib, key, True, time.perf_counter() - t0)

    def make(tmp: Path) -> None:
        write_sources(hqp, tmp)
        search, flags = write_search_sources(hqp, tmp)
        inc, libs = qp_build_inputs(hqp.opts.qpsol)
        wrap, alloc = alloc_inputs(hqp.opts.qpsol)
        cmd = [compiler(), *CFLAGS, *flags, *inc, *wrap, "-o", str(tmp / LIB_NAME), str(tmp / "motionc_step.c"),
               str(tmp / "motionc_clip.c"), *map(str, search), *map(str, alloc), *map(str, libs), "-lm"]
        run_compiler(cmd, "the generated step")
        (tmp / "build.json").write_text(json.dumps({"key": key, "command": cmd, "casadi": casadi_version(),
                                                    "robot": hqp.robot.name, "options": hqp.opts.key()}))

    if not build_folder(final, lib, make):  # a concurrent process built it while we waited for it
        return Build(lib, key, True, time.perf_counter() - t0)
    if why:
        report_rebuilt(final, why)
    return Build(lib, key, False, time.perf_counter() - t0, why)


