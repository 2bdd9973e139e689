"""The layout of docs/architecture.md, enforced: which package may import which, what the light entry
points load, and module size."""

from __future__ import annotations

import ast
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
                                  "import motionc.solver.options", "import motionc.layout"])
def test_light_entry_points_do_not_load_the_solver_stack(stmt):
    code = f"{stmt}; import sys; print(sorted(m for m in ('casadi', 'pinocchio', 'mujoco') if m in sys.modules))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert r.stdout.strip() == "[]", f"{stmt} loads {r.stdout.strip()}"


def test_cli_help_does_not_load_the_solver_stack():
    code = ("import sys; sys.argv = ['motionc', '--help']\nfrom motionc.cli import main\ntry:\n    main()\n"
            "except SystemExit:\n    pass\n"
            "print(sorted(m for m in ('casadi', 'pinocchio', 'mujoco') if m in sys.modules), file=sys.stderr)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.stderr.strip().splitlines()[-1] == "[]", r.stderr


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
