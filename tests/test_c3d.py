"""C3D marker input: the reader, marker maps, joint centres against the skeleton they were placed
on, gap filling and flags, one-arm marker sets, units from the file, missing markers."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import c3d
import numpy as np
import pytest

from motionc import mocapgen, so3
from motionc.compiler import STATUS_MARKER_GAP, Compiler
from motionc.errors import MotioncError
from motionc.solver.options import SolverOptions
from motionc.sources import load_keypoints
from motionc.sources.bvh import forward_kinematics, read_bvh
from motionc.sources.c3d import detect_marker_map, fill_gaps, read_c3d
from motionc.sources.keypoints import SIDES, detect_joint_map, operator_keypoints

ROOT = Path(__file__).resolve().parent.parent
FPS = 100.0


@pytest.fixture(scope="module")
def truth(tmp_path_factory):
    """A motionc BVH clip (2 s of box lift at 100 Hz), its keypoints and Plug-in Gait markers placed on
    it: thorax markers around the pelvis joint on the pelvis axes, LSHO 45 mm above the shoulder, LELB
    on the elbow, the wrist bar across the hand's radial axis, LFIN 8 cm along the hand."""
    d = tmp_path_factory.mktemp("c3d")
    p = d / "clip.bvh"
    p.write_text(mocapgen.generate("box_lift", fps=FPS, duration=4.0))
    clip = read_bvh(p)
    jm = detect_joint_map(clip)
    kp, _ = operator_keypoints(clip, jm, 0.01, drop_rest_frame=False)
    g = forward_kinematics(clip, 0.01)
    J = {r: clip.skeleton.index(n) for r, n in jm.joints.items()}
    from motionc.sources.keypoints import pelvis_rest_axes

    R_wp = g.R_joint[J["pelvis"]] @ pelvis_rest_axes(clip, jm)
    o = g.p_joint[J["pelvis"]]
    x, z = R_wp[..., 0], R_wp[..., 2]
    m = {"C7": o + 0.2 * z - 0.05 * x, "CLAV": o + 0.2 * z + 0.05 * x, "T10": o - 0.2 * z - 0.05 * x,
         "STRN": o - 0.2 * z + 0.05 * x}
    for s, P in (("left", "L"), ("right", "R")):
        Rh = np.einsum("fab,fbc->fac", R_wp, kp.wrist_rot[s])  # hand frame in the world
        w = g.p_joint[J[f"{s}_wrist"]]
        m[f"{P}SHO"] = g.p_joint[J[f"{s}_shoulder"]] + 0.045 * z
        m[f"{P}ELB"] = g.p_joint[J[f"{s}_elbow"]]
        m[f"{P}WRA"] = w + 0.025 * Rh[..., 1]
        m[f"{P}WRB"] = w - 0.025 * Rh[..., 1]
        m[f"{P}FIN"] = w + 0.08 * Rh[..., 0]
    return d, kp, m


def write_c3d(path: Path, markers: dict[str, np.ndarray], units: str = "mm", scale: float = 1000.0,
              invalid: dict[str, slice] | None = None, prefix: str = "Subj:") -> Path:
    """Markers (F, 3) in metres -> C3D with the `c3d` package's writer; `invalid` blanks frames."""
    labels = list(markers)
    F = len(next(iter(markers.values())))
    w = c3d.Writer(point_rate=FPS, point_units=units.ljust(4))
    w.set_point_labels([prefix + lab for lab in labels])
    frames = []
    for f in range(F):
        pts = np.zeros((len(labels), 5), dtype=np.float32)
        for i, lab in enumerate(labels):
            pts[i, :3] = markers[lab][f] * scale
            sl = (invalid or {}).get(lab)
            if sl is not None and f in range(F)[sl]:
                pts[i, :3], pts[i, 3] = 0.0, -1.0
        frames.append((pts, np.zeros((0, 0), dtype=np.float32)))
    w.add_frames(frames)
    with open(path, "wb") as h, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "No analog data found": there is none, on purpose
        w.write(h)
    return path


def _diff(kp, ref, sides=SIDES):
    pos = max(float(np.abs(getattr(kp, k)[s] - getattr(ref, k)[s]).max()) for s in sides
              for k in ("wrist_pos", "elbow_pos", "shoulder_pos"))
    rot = max(float(so3.angle_between(kp.wrist_rot[s], ref.wrist_rot[s]).max()) for s in sides)
    return pos, rot


def test_joint_centres_match_the_skeleton(truth):
    d, ref, m = truth
    src = load_keypoints(write_c3d(d / "pig.c3d", m))
    assert src.mapping.name == "plug-in-gait-upper" and src.units == "mm" and src.clip.fps == FPS
    kp = src.keypoints
    assert not any(kp.held.values()) and not kp.gap.any()
    pos, rot = _diff(kp, ref)
    print(f"joint centres vs skeleton: {pos:.2e} m, {rot:.2e} rad")
    assert pos < 2e-6 and rot < 2e-5, (pos, rot)  # C3D stores float32 millimetres
    for s in SIDES:
        assert kp.upper_arm[s] == pytest.approx(ref.upper_arm[s], abs=1e-5)
        assert kp.forearm[s] == pytest.approx(ref.forearm[s], abs=1e-5)


def test_units_from_the_file(truth):
    d, ref, m = truth
    kp = load_keypoints(write_c3d(d / "metres.c3d", m, units="m", scale=1.0)).keypoints
    assert _diff(kp, ref)[0] < 2e-6
    src = load_keypoints(write_c3d(d / "cm.c3d", m, units="cm", scale=100.0))
    assert src.units == "cm" and _diff(src.keypoints, ref)[0] < 2e-6


def test_gaps_filled_short_flagged_long(truth):
    d, ref, m = truth
    p = write_c3d(d / "gaps.c3d", m, invalid={"RWRA": slice(100, 105), "LFIN": slice(200, 260)})
    src = load_keypoints(p)
    kp = src.keypoints
    assert np.flatnonzero(kp.gap_filled).tolist() == list(range(100, 105))
    assert np.flatnonzero(kp.gap).tolist() == list(range(200, 260))
    assert any("longer than 0.2 s (Subj:LFIN)" in n for n in src.notes)
    # a 50 ms gap interpolated: the wrist centre stays within a millimetre
    assert np.abs(kp.wrist_pos["right"][100:105] - ref.wrist_pos["right"][100:105]).max() < 1e-3


def test_fill_gaps_edges():
    x = np.arange(10.0)[:, None] * np.ones(3)
    x[[0, 1, 5, 9]] = np.nan
    out, short, long_ = fill_gaps(x, 1)
    np.testing.assert_allclose(out[:, 0], [2, 2, 2, 3, 4, 5, 6, 7, 8, 8])
    assert short.tolist() == [False] * 5 + [True] + [False] * 3 + [True]
    assert long_.tolist() == [True, True] + [False] * 8


def test_one_arm_holds_the_other_at_calibration(truth, ruina):
    d, ref, m = truth
    right = {k: v for k, v in m.items() if not k.startswith("L")}
    p = write_c3d(d / "right.c3d", right, invalid={"RFIN": slice(150, 200)})
    comp = Compiler(ruina, SolverOptions.from_robot(ruina), backend="interpreted")
    c = comp.compile(p, frames="0:260")
    assert c.keypoints.held == {"left": True, "right": False}
    ws = comp.workspace["left"]
    np.testing.assert_allclose(c.targets.wrist_pos["left"], np.tile(ws.wrist_cal, (260, 1)))
    np.testing.assert_allclose(c.targets.elbow_pos["left"], np.tile(ws.elbow_cal, (260, 1)))
    assert c.errors["left_wrist_pos"].max() < 1e-3 and c.errors["right_wrist_pos"].mean() < 1e-3
    assert np.flatnonzero(c.status & STATUS_MARKER_GAP).tolist() == list(range(150, 200))
    assert c.summary["frames_marker_gap"] == 50 and c.summary["arms_held"] == ["left"]
    assert any("left arm held" in n for n in c.notes)


def test_missing_markers_named(truth, tmp_path):
    d, _, m = truth
    p = write_c3d(tmp_path / "trunk.c3d", {k: m[k] for k in ("C7", "CLAV", "T10", "STRN")})
    with pytest.raises(MotioncError, match=r"misses markers \(left arm: LELB, LFIN, LSHO, LWRA, LWRB"):
        detect_marker_map(read_c3d(p))
    r = subprocess.run([sys.executable, "-m", "motionc.cli", "compile", str(p), "-o", str(tmp_path / "x.h5")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "LELB" in r.stderr
    assert not (tmp_path / "x.h5").exists()


def test_not_a_c3d(tmp_path):
    p = tmp_path / "bad.c3d"
    p.write_bytes(b"\x02P" + b"\x00" * 100)
    with pytest.raises(MotioncError, match="not a readable C3D|no marker data"):
        read_c3d(p)


@pytest.mark.slow
def test_shared_c3d_compiles_right_arm(shared, ruina):
    """The shared box-lift C3D (trunk + right arm): the right wrist tracked to < 1 mm mean, the left
    arm held, the file's unit and rate."""
    comp = Compiler(ruina, SolverOptions.from_robot(ruina))
    c = comp.compile(shared / "mocap" / "pyomeca_box_lift_markers_analogs.c3d")
    assert (c.joint_map.name, c.units, c.clip.fps) == ("pyomeca-upper-limb", "mm", 100.0)
    assert c.keypoints.held == {"left": True, "right": False}
    print(f"shared C3D right wrist error mean {c.errors['right_wrist_pos'].mean():.3e} m")
    assert c.errors["right_wrist_pos"].mean() < 1e-3
    assert len(c.keypoints.frames) == 580


def test_damaged_c3d_fails_cleanly(truth, tmp_path):
    """Truncated and bit-flipped files: a reading, or one MotioncError naming the file (seeded)."""
    d, _, m = truth
    raw = write_c3d(d / "whole.c3d", {k: v[:20] for k, v in m.items()}).read_bytes()
    rng = np.random.default_rng(0)
    for k in range(60):
        b = bytearray(raw[: int(rng.integers(0, len(raw)))] if k % 2 else raw)
        for i in rng.integers(0, max(len(b), 1), size=int(rng.integers(1, 20))):
            if b:
                b[int(i) % len(b)] = int(rng.integers(0, 256))
        p = tmp_path / f"bad{k}.c3d"
        p.write_bytes(bytes(b))
        try:
            load_keypoints(p)
        except MotioncError as exc:
            assert f"bad{k}.c3d" in str(exc)


def test_a_truncated_c3d_is_refused_not_cut_short(truth, tmp_path):
    """A file cut inside its frames: the reader would stop quietly at the last whole frame; motionc
    compares with the header's frame range and refuses it in one line (a whole file still reads)."""
    d, _, m = truth
    whole = write_c3d(d / "whole_t.c3d", {k: v[:40] for k, v in m.items()})
    assert read_c3d(whole).points.shape[0] == 40
    raw = whole.read_bytes()
    cut = tmp_path / "cut.c3d"
    cut.write_bytes(raw[: len(raw) - len(raw) // 4])
    with pytest.raises(MotioncError, match=r"cut\.c3d.*truncated: the header says 40 frames, the file holds"):
        read_c3d(cut)


def test_left_and_right_arm_markers_swapped_are_refused(truth, tmp_path):
    """A file whose arm markers carry the other side's labels (L* on the right arm): each shoulder lies
    on the other side of the thorax frame - one line naming the file and the map, exit 2, no output."""
    d, _, m = truth
    swap = {k: ("R" + k[1:] if k.startswith("L") else "L" + k[1:]) if k[:1] in "LR" and k[1:] != "" else k for k in m}
    assert swap["LSHO"] == "RSHO" and swap["C7"] == "C7"
    p = write_c3d(tmp_path / "swapped.c3d", {swap[k]: v for k, v in m.items()})
    out = tmp_path / "x.h5"
    r = subprocess.run([sys.executable, "-m", "motionc.cli", "compile", str(p), "-o", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "swapped.c3d" in r.stderr and "left shoulder (LSHO) is on the right side" in r.stderr, r.stderr
    assert not out.exists()
