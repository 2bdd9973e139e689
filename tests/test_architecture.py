"""The layout of docs/architecture.md, enforced: which package may import which, what the light entry
points load, and module size."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PKG = ROOT / "motionc"

# package (or top-level module) -> motionc packages/modules it must never import
FORBIDDEN = {
    "sources": {"robot", "solver", "retarget", "export", "validate", "compiler", "smooth", "metrics", "cli", "corpus"},
    "robot": {"sources", "solver", "retarget", "export", "validate", "compiler", "cli", "corpus"},
    "solver": {"sources", "export", "validate", "compiler", "cli", "corpus"},
    "export": {"validate", "compiler", "cli", "corpus"},
    "validate": {"solver", "compiler", "cli", "corpus"},
    "retarget": {"solver", "export", "validate", "compiler", "cli", "corpus"},
    "smooth": {"sources", "solver", "retarget", "export", "validate", "compiler", "cli", "corpus"},
    "layout": {"sources", "robot", "solver", "retarget", "export", "validate", "compiler", "smooth", "metrics"},
    "native": {"sources", "robot", "solver", "retarget", "export", "validate", "compiler", "smooth", "metrics"},
    "lapack": {"sources", "robot", "solver", "retarget", "export", "validate", "compiler", "smooth", "metrics",
               "native", "fsio", "cache", "cli", "corpus"},
    "numeric": {"sources", "robot", "solver", "retarget", "export", "validate", "compiler", "smooth", "metrics",
                "native", "fsio", "cache", "cli", "corpus", "lapack"},
}


def _owner(path: Path) -> str:
    rel = path.relative_to(PKG).with_suffix("")
    return rel.parts[0]


def _imports(path: Path) -> set[str]:
    """First component below `motionc` of every motionc module the file imports (absolute or relative)."""
    tree = ast.parse(path.read_text())
    rel_pkg = path.relative_to(PKG).parent.parts
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                parts = a.name.split(".")
                if parts[0] == "motionc" and len(parts) > 1:
                    out.add(parts[1])
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(rel_pkg[:len(rel_pkg) - (node.level - 1)])
                mod = base + (node.module.split(".") if node.module else [])
                if mod:
                    out.add(mod[0])
                else:
                    out |= {a.name for a in node.names}
            elif node.module and node.module.split(".")[0] == "motionc":
                parts = node.module.split(".")
                if len(parts) > 1:
                    out.add(parts[1])
                else:
                    out |= {a.name for a in node.names}
    return out


def test_packages_import_only_what_the_architecture_allows():
    bad = []
    for path in sorted(PKG.rglob("*.py")):
        owner = _owner(path)
        for imp in _imports(path) & FORBIDDEN.get(owner, set()):
            bad.append(f"{path.relative_to(ROOT)} imports motionc.{imp}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("stmt", ["import motionc.bvh", "import motionc.sources", "import motionc.sources.keypoints",
                                  "import motionc.solver.options", "import motionc.layout", "import motionc.lapack",
                                  "import motionc.numeric",
                                  "import motionc.robot.robot_cache"])
def test_light_entry_points_do_not_load_the_solver_stack(stmt):
    code = f"{stmt}; import sys; print(sorted(m for m in ('casadi', 'pinocchio', 'mujoco') if m in sys.modules))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert r.stdout.strip() == "[]", f"{stmt} loads {r.stdout.strip()}"


HEAVY = ("casadi", "pinocchio", "mujoco", "h5py", "numpy", "scipy")


def _loaded_after(argv: list[str], env: dict | None = None) -> tuple[int, list[str], str]:
    """Run the CLI in a fresh interpreter with `argv`: its exit code, which of HEAVY it loaded, stdout."""
    code = (f"import sys; sys.argv = ['motionc', *{argv!r}]\nfrom motionc.cli import main\nrc = 0\ntry:\n"
            "    main()\nexcept SystemExit as e:\n    rc = e.code or 0\n"
            f"print('LOADED', rc, sorted(m for m in {HEAVY!r} if m in sys.modules), file=sys.stderr)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                       env={**os.environ, **(env or {})})
    line = [x for x in r.stderr.splitlines() if x.startswith("LOADED ")]
    assert line, r.stderr
    _, rc, mods = line[-1].split(" ", 2)
    return int(rc), ast.literal_eval(mods), r.stdout


@pytest.mark.parametrize("argv", [["--version"], ["--help"], ["compile", "--help"], ["validate", "--help"],
                                  ["export", "--help"], ["inspect", "--help"]])
def test_cli_start_up_loads_no_numeric_stack(argv):
    """Issue 17: --version and each command's --help import only click and motionc's leaf modules."""
    rc, mods, _ = _loaded_after(argv)
    assert rc == 0 and mods == [], f"motionc {' '.join(argv)} loads {mods}"


def test_compile_module_loads_no_mujoco_or_casadi():
    code = "import motionc.compiler, sys; print(sorted(m for m in ('casadi', 'mujoco') if m in sys.modules))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert r.stdout.strip() == "[]", f"motionc.compiler loads {r.stdout.strip()}"


@pytest.mark.parametrize("avoid", [["--no-avoid-collisions"], []])
def test_compile_with_warm_caches_loads_only_what_it_needs(tmp_path, avoid):
    """A compile of a clip for a robot seen before (compiled step, workspace, effort limits, robot data
    and RNEA parameters cached), with or without collision avoidance (Ruina's default: on), loads
    neither MuJoCo (effort limits are cached) nor CasADi (the step is the cached C library, and so is
    the global pass's clearance check: runtime/motionc_search.c) nor Pinocchio (motionc.robot.robot_cache)
    nor scipy (motionc.lapack): the import set of the compile path is pinned. The first run fills the
    caches."""
    env = {"MOTIONC_CACHE": os.environ.get("MOTIONC_CACHE", str(tmp_path / "cache"))}
    argv = ["compile", str(ROOT / "mocap" / "box_lift.bvh"), "-o", str(tmp_path / "a.h5"), "--force", *avoid]
    rc, _, out = _loaded_after(argv, env)
    assert rc == 0, out
    rc, mods, out = _loaded_after(argv, env)
    assert rc == 0 and "frames" in out
    assert mods == ["h5py", "numpy"], mods  # what it does need: the check is not vacuous
    assert (tmp_path / "a.h5").is_file()


def test_modules_over_400_lines_say_why():
    long = []
    for path in sorted(PKG.rglob("*.py")):
        n = len(path.read_text().splitlines())
        doc = ast.get_docstring(ast.parse(path.read_text())) or ""
        if n > 400 and "400 lines" not in doc:
            long.append(f"{path.relative_to(ROOT)}: {n} lines and no reason at its top")
    assert not long, "\n".join(long)


def test_architecture_doc_names_every_package():
    doc = (ROOT / "docs" / "architecture.md").read_text()
    pkgs = sorted(p.name for p in PKG.iterdir() if p.is_dir() and (p / "__init__.py").is_file())
    missing = [p for p in pkgs if f"{p}/" not in doc]
    assert not missing, f"docs/architecture.md does not describe: {missing}"


@pytest.mark.parametrize("given, want", [(None, "1"), ("3", "3")])
def test_cli_runs_blas_single_threaded_unless_told(given, want):
    """The CLI sets OPENBLAS_NUM_THREADS / OMP_NUM_THREADS to 1 before numpy loads, unless the user set them."""
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    if given is not None:
        env.update(OPENBLAS_NUM_THREADS=given, OMP_NUM_THREADS=given)
    code = "import os, motionc.cli; print(os.environ['OPENBLAS_NUM_THREADS'], os.environ['OMP_NUM_THREADS'])"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env, check=True)
    assert r.stdout.split() == [want, want]
