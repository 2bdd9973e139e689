"""The package as a user installs it: build the wheel, install it into a fresh venv, and from an empty
directory list the bundled robot, write the sample clips, compile one and validate it.

The fresh venv holds only the wheel (installed with pip, `--no-deps`); the dependencies are made
visible from the suite's own environment through a `.pth` file (downloading casadi, pinocchio and
mujoco again would take minutes and prove nothing about our wheel). The source tree is never on
`sys.path` there: everything the commands need - the runtime C sources, the skeleton maps, the bundled
robot - must come from the wheel's package data."""

from __future__ import annotations

import os
import site
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("dist")
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(out), str(ROOT)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    (whl,) = out.glob("motionc-*.whl")
    return whl


def test_wheel_ships_the_package_data(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for must in ("motionc/runtime/motionc_clip.c", "motionc/runtime/motionc_clip.h", "motionc/runtime/example.c",
                 "motionc/runtime/motionc_parse.c", "motionc/runtime/motionc_fk.c",
                 "motionc/sources/skeletons/cmu_motionbuilder.toml", "motionc/sources/roles.toml",
                 "motionc/sources/markers/pyomeca-upper-limb.toml", "motionc/sources/markers/plug-in-gait-upper.toml",
                 "motionc/robot/bundled/ruina/robot.toml", "motionc/robot/bundled/ruina/ruina.xml"):
        assert must in names, f"{must} missing from {wheel.name}"
    assert not any(n.startswith(("tests/", "mocap/", "outputs/")) for n in names)


@pytest.mark.slow
def test_installed_wheel_compiles_and_validates_from_an_empty_directory(wheel, tmp_path):
    venv = tmp_path / "venv"
    clean = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # a source tree on the path would shadow
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300, env=clean)
    py = venv / "bin" / "python"
    r = subprocess.run([str(py), "-m", "pip", "install", "--no-deps", "--quiet", str(wheel)],
                       capture_output=True, text=True, timeout=300, env=clean)
    assert r.returncode == 0, r.stderr[-2000:]
    purelib = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True, env=clean).stdout.strip()
    deps = [p for p in site.getsitepackages() if Path(p).is_dir()]
    # the dependencies' folders, and their own .pth hooks (pinocchio's cmeel prefix) - but not the suite's
    # editable install of motionc, which would shadow the wheel
    hooks = [ln for d in deps for f in sorted(Path(d).glob("*.pth")) if "motionc" not in f.name
             for ln in f.read_text().splitlines() if ln.startswith("import ")]
    (Path(purelib) / "_motionc_test_deps.pth").write_text("\n".join(deps + hooks) + "\n")
    work = tmp_path / "empty"
    work.mkdir()
    env = dict(clean)
    env["MOTIONC_CACHE"] = str(tmp_path / "cache")
    motionc = str(venv / "bin" / "motionc")

    def run(*args):
        return subprocess.run([motionc, *args], cwd=work, env=env, capture_output=True, text=True, timeout=600)

    where = subprocess.run([str(py), "-c", "import motionc; print(motionc.__file__)"], cwd=work, env=env,
                           capture_output=True, text=True, check=True).stdout.strip()
    assert where.startswith(purelib) and not where.startswith(str(ROOT)), where
    r = run("robots")
    assert r.returncode == 0 and "ruina" in r.stdout, r.stdout + r.stderr
    r = run("samples", "-o", "clips")
    assert r.returncode == 0, r.stderr
    r = run("compile", "clips/box_lift.bvh", "--frames", "0:120", "-o", "box.h5")
    assert r.returncode == 0, r.stdout + r.stderr
    r = run("validate", "box.h5", "--no-video")
    assert r.returncode in (0, 1), r.stdout + r.stderr  # the verdict is validation's business; it must run
    assert "joint_limits" in r.stdout, r.stdout
    assert (work / "box.report" / "summary.json").is_file()
