"""URDF models in MuJoCo (`motionc.robot.mujoco_model`): package:// meshes, meshes MuJoCo cannot read,
massless links; the validation models build from them."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest

from motionc.errors import MotioncError
from motionc.robot.mujoco_model import MIN_MASS, mujoco_spec, resolve_mesh

HAND = Path(__file__).resolve().parent / "robots" / "hand_humanoid" / "hand_humanoid.urdf"
def _tetrahedron_stl(size: float) -> bytes:
    """A binary STL (what MuJoCo reads) of a tetrahedron with edges `size` along the axes."""
    v = [(0, 0, 0), (size, 0, 0), (0, size, 0), (0, 0, size)]
    faces = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]
    out = b"\0" * 80 + struct.pack("<I", len(faces))
    for f in faces:
        out += struct.pack("<3f", 0, 0, 0) + b"".join(struct.pack("<3f", *v[i]) for i in f) + b"\0\0"
    return out


def _package(tmp_path: Path) -> Path:
    """A ROS-style package folder: share/my_robot/{urdf,meshes}; the URDF names its meshes package://."""
    pkg = tmp_path / "share" / "my_robot"
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "urdf").mkdir()
    (pkg / "meshes" / "torso.stl").write_bytes(_tetrahedron_stl(0.1))
    (pkg / "meshes" / "hand.dae").write_text("<COLLADA/>")
    text = HAND.read_text()
    text = text.replace('<link name="TorsoLink"><inertial>', '<link name="TorsoLink"><collision><geometry><mesh '
                        'filename="package://my_robot/meshes/torso.stl"/></geometry></collision><inertial>')
    text = text.replace('<link name="LWristPitchLink"><inertial>', '<link name="LWristPitchLink"><collision><geometry>'
                        '<mesh filename="package://my_robot/meshes/hand.dae"/></geometry></collision><inertial>')
    text = text.replace('<link name="RWristPitchLink"><inertial>', '<link name="RWristPitchLink"><collision><geometry>'
                        '<mesh filename="../meshes/gone.stl"/></geometry></collision><inertial>')
    text = text.replace('<link name="LFinger12Link"><inertial><origin xyz="0 0 0"/><mass value="0.01"/>',
                        '<link name="LFinger12Link"><inertial><origin xyz="0 0 0"/><mass value="0"/>')
    out = pkg / "urdf" / "robot.urdf"
    out.write_text(text)
    return out


def test_urdf_meshes_and_massless_links(tmp_path):
    import mujoco  # here, not at collection: test_export sets MUJOCO_GL before mujoco's first import

    urdf = _package(tmp_path)
    assert resolve_mesh("package://my_robot/meshes/torso.stl", urdf) == urdf.parent.parent / "meshes" / "torso.stl"
    assert resolve_mesh("package://other/meshes/torso.stl", urdf) is None
    spec, notes = mujoco_spec(urdf)
    m = spec.compile()
    text = " | ".join(notes)
    assert "1 URDF geom(s) left out" in text and "no MuJoCo decoder for .dae" in text, notes
    assert "mesh not found" in text and "without mass (LFinger12Link" in text, notes
    assert m.nmesh == 1  # the STL, found through package://
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "LFinger12Link")
    assert body >= 0 and m.body_mass[body] >= MIN_MASS  # links stay bodies (fusestatic off), floored mass
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "LWristPitchLink") >= 0


def test_unreadable_model_is_one_error(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'/><joint name='j' type='revolute'><parent link='a'/>"
                   "<child link='nowhere'/></joint></robot>")
    with pytest.raises(MotioncError) as e:
        mujoco_spec(bad)
    assert str(bad) in str(e.value) and len(str(e.value).splitlines()) == 1


def test_urdf_robot_without_collision_geometry_validates(tmp_path):
    """A URDF humanoid whose every geom is gone (here: none written; Romeo: all its meshes are .dae):
    robot init, a short compile and validate run end to end, the self-collision check says it is
    vacuous (exit 1), no internal error."""
    import re
    import subprocess
    import sys

    bare = tmp_path / "bare.urdf"
    bare.write_text(re.sub(r"<collision>.*?</collision>", "", HAND.read_text()))
    root = Path(__file__).resolve().parent.parent

    def run(*a):
        return subprocess.run([sys.executable, "-m", "motionc.cli", *a], capture_output=True, text=True, cwd=root,
                              timeout=600)
    assert run("robot", "init", str(bare), "-o", str(tmp_path / "r")).returncode == 0
    out = tmp_path / "e.h5"
    p = run("compile", "mocap/ellipse.bvh", "--robot", str(tmp_path / "r"), "--frames", "0:20", "-o", str(out))
    assert p.returncode == 0, p.stderr
    p = run("validate", str(out), "--no-video", "-o", str(tmp_path / "e.report"))
    assert p.returncode == 1 and "internal error" not in p.stderr, p.stderr
    assert "FAIL  self_collision         vacuous" in p.stdout and "PASS  joint_limits" in p.stdout, p.stdout
