"""BVH reader: syntax variants, rotation orders, channel layouts, errors with file and line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from motionc.errors import MotioncError
from motionc.so3 import axis_rotation
from motionc.sources.bvh import format_bvh, forward_kinematics, read_bvh, rest_positions

TINY = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Arm
  {
    OFFSET 1 0 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    JOINT Hand
    {
      OFFSET 0 -2 0
      CHANNELS 6 Zrotation Yposition Xrotation Xposition Yrotation Zposition
      End Site
      {
        OFFSET 0 -1 0
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: .0083333
0 0 0 0 0 0 0 0 0 0 0 0 0 0 0
1 2 3 90 0 0 0 0 90 10 0.5 -45 0.25 30 -0.125
"""


def _write(tmp_path: Path, text: str, name: str = "clip.bvh", newline: str = "\n") -> Path:
    p = tmp_path / name
    p.write_bytes(text.replace("\n", newline).encode())
    return p


def test_tiny_clip_structure(tmp_path):
    c = read_bvh(_write(tmp_path, TINY))
    assert c.skeleton.names == ("Hips", "Arm", "Hand", "Hand.end")
    assert list(c.skeleton.parents) == [-1, 0, 1, 2]
    assert c.motion.shape == (2, 15)
    assert c.frame_time == pytest.approx(0.0083333)
    assert c.skeleton.channels[2] == ("Zrotation", "Yposition", "Xrotation", "Xposition", "Yrotation", "Zposition")


def _expected_fk(frame: np.ndarray):
    """Independent FK of TINY, written out by hand with 4x4 matrices."""
    def T(R=np.eye(3), p=(0, 0, 0)):
        M = np.eye(4)
        M[:3, :3] = R
        M[:3, 3] = p
        return M

    def r(axis, deg):
        return axis_rotation(axis, np.deg2rad(deg))

    X, Y, Z = 0, 1, 2
    f = frame
    hips = T(p=f[0:3]) @ T(r(Z, f[3]) @ r(X, f[4]) @ r(Y, f[5]))
    arm = hips @ T(p=(1, 0, 0)) @ T(r(X, f[6]) @ r(Y, f[7]) @ r(Z, f[8]))
    # Hand: position channels add to the OFFSET; rotations compose in listed order
    hand = arm @ T(p=np.array([0, -2, 0]) + np.array([f[12], f[10], f[14]])) @ T(r(Z, f[9]) @ r(X, f[11]) @ r(Y, f[13]))
    end = hand @ T(p=(0, -1, 0))
    return [hips, arm, hand, end]


@pytest.mark.parametrize("newline", ["\n", "\r\n", "\r"])
def test_fk_matches_hand_computation(tmp_path, newline):
    c = read_bvh(_write(tmp_path, TINY, newline=newline))
    g = forward_kinematics(c, scale=1.0)
    for k in range(2):
        for j, M in enumerate(_expected_fk(c.motion[k])):
            np.testing.assert_allclose(g.R[k, j], M[:3, :3], atol=1e-12)
            np.testing.assert_allclose(g.p[k, j], M[:3, 3], atol=1e-12)


def test_scale_applies_to_offsets_and_positions(tmp_path):
    c = read_bvh(_write(tmp_path, TINY))
    g1, g2 = forward_kinematics(c, 1.0), forward_kinematics(c, 0.01)
    np.testing.assert_allclose(g2.p, g1.p * 0.01, atol=1e-14)
    np.testing.assert_allclose(rest_positions(c.skeleton, 2.0)[3], [2, -6, 0])


def test_messy_syntax(tmp_path):
    """Tabs, no indentation, mixed line endings, odd number formats, lower-case channel names."""
    text = TINY.replace("  ", "\t").replace("Frame Time: .0083333", "Frame Time:\t8.3333e-3")
    text = text.replace("1 2 3 90", "+1.0 2E0 3. 9e1")
    text = text.replace("Xrotation Yrotation Zrotation", "xrotation YROTATION zrotation")
    lines = text.split("\n")
    mixed = "".join(line + ("\r\n" if i % 2 else "\n") for i, line in enumerate(lines))
    c = read_bvh(_write(tmp_path, mixed))
    ref = read_bvh(_write(tmp_path, TINY, name="ref.bvh"))
    np.testing.assert_allclose(c.motion, ref.motion)
    assert c.frame_time == pytest.approx(ref.frame_time)


def test_root_position_absolute_or_added(tmp_path):
    """A root OFFSET equal to the first frame's position is taken as absolute, not added twice."""
    text = TINY.replace("ROOT Hips\n{\n  OFFSET 0 0 0", "ROOT Hips\n{\n  OFFSET 0 100 0")
    text = text.replace("0 0 0 0 0 0 0 0 0 0 0 0 0 0 0\n", "0 100 0 0 0 0 0 0 0 0 0 0 0 0 0\n")
    c = read_bvh(_write(tmp_path, text))
    g = forward_kinematics(c)
    np.testing.assert_allclose(g.p[0, 0], [0, 100, 0])


@pytest.mark.parametrize("mutate, message, line", [
    (lambda t: t.replace("Frames: 2", "Frames: 3"), "truncated", 24),
    (lambda t: t.replace("Frames: 2", "Frames: 1"), "beyond", 25),
    (lambda t: t.replace("0.5 -45", "0.5 abc"), "non-numeric", 25),
    (lambda t: t.replace("0.5 -45", "0.5 nan"), "non-finite", 25),
    (lambda t: t.replace("Frame Time: .0083333", "Frame Time: 0"), "not a motion capture rate", 23),
    (lambda t: t.replace("Frame Time: .0083333", "Frame Time: -1"), "not a motion capture rate", 23),
    (lambda t: t.replace("Frame Time: .0083333", "Frame Time: 1000"), "not a motion capture rate", 23),
    (lambda t: t.replace("Frame Time: .0083333", "Frame Time: 1e-9"), "not a motion capture rate", 23),
    (lambda t: t.replace("Xrotation Yrotation Zrotation", "Xrotation Wrotation Zrotation"), "unknown channel", 9),
    (lambda t: t.replace("OFFSET 1 0 0", "OFFSET 1 0"), "number", 9),
    (lambda t: t.replace("MOTION", "MOTIONLESS").replace("MOTIONLESS", "NOTION"), "no MOTION", None),
    (lambda t: t.replace("  }\n}\nMOTION", "  }\nMOTION"), "unclosed", None),
    (lambda t: "garbage\n" + t, "expected HIERARCHY", 1),
    (lambda t: t.replace("JOINT Hand", "JOINT Arm"), "duplicate", 10),
])
def test_malformed_files_give_file_and_line(tmp_path, mutate, message, line):
    p = _write(tmp_path, mutate(TINY))
    with pytest.raises(MotioncError) as ei:
        read_bvh(p)
    err = ei.value
    assert message in str(err)
    assert err.source == str(p)
    if line is not None:
        assert err.line == line, str(err)
    assert "\n" not in str(err)


def test_missing_and_binary_files(tmp_path):
    with pytest.raises(MotioncError, match="not found"):
        read_bvh(tmp_path / "nope.bvh")
    p = tmp_path / "bin.bvh"
    p.write_bytes(b"\x00\x01\x02MOTION")
    with pytest.raises(MotioncError):
        read_bvh(p)
    with pytest.raises(MotioncError, match="directory"):
        read_bvh(tmp_path)


def test_zero_frames_is_a_clip(tmp_path):
    text = TINY.split("Frames:")[0] + "Frames: 0\nFrame Time: 0.01\n"
    c = read_bvh(_write(tmp_path, text))
    assert c.n_frames == 0


@pytest.mark.parametrize("name, frames, joints, fps", [
    ("cmu_mb_01_01.bvh", 2752, 38, 120), ("cmu_max_131_03.bvh", 1102, 38, 120),
    ("cmu_iclone_006_15.bvh", 273, 141, 60),
])
def test_shared_clips(shared, name, frames, joints, fps):
    c = read_bvh(shared / "mocap" / name)
    assert c.n_frames == frames
    assert len(c.skeleton.names) == joints
    assert c.fps == pytest.approx(fps, rel=1e-3)
    g = forward_kinematics(c, 0.01)
    assert np.all(np.isfinite(g.p))
    # rotations stay orthonormal
    R = g.R[::50]
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)


def test_format_bvh_round_trips(tmp_path):
    c = read_bvh(_write(tmp_path, TINY))
    p = tmp_path / "again.bvh"
    p.write_text(format_bvh(c.skeleton, c.motion, c.frame_time))
    d = read_bvh(p)
    assert d.skeleton.names == c.skeleton.names
    np.testing.assert_array_equal(d.motion, c.motion)
    np.testing.assert_array_equal(d.skeleton.offsets, c.skeleton.offsets)


def test_six_channel_joints_with_the_offset_in_their_positions(tmp_path):
    """Rigs that give every joint 6 channels write the local translation (the OFFSET) in the position
    channels: they replace the OFFSET (not added twice), in C and numpy FK alike."""
    three = TINY
    six = TINY.replace("CHANNELS 3 Xrotation Yrotation Zrotation",
                       "CHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation")
    rows = six.split("Frame Time: .0083333\n")[1].strip().splitlines()
    new_rows = []
    for r in rows:
        v = r.split()
        new_rows.append(" ".join(v[:6] + ["1", "0", "0"] + v[6:]))  # Arm's position = its OFFSET (1 0 0)
    six = six.split("Frame Time: .0083333\n")[0] + "Frame Time: .0083333\n" + "\n".join(new_rows) + "\n"
    c3, c6 = read_bvh(_write(tmp_path, three, "a.bvh")), read_bvh(_write(tmp_path, six, "b.bvh"))
    for use_c in (True, False):
        g3, g6 = forward_kinematics(c3, 1.0, use_c=use_c), forward_kinematics(c6, 1.0, use_c=use_c)
        np.testing.assert_allclose(g6.p, g3.p, atol=1e-12)
        np.testing.assert_allclose(g6.R, g3.R, atol=1e-12)


def _outcome(path: Path):
    """What read_bvh makes of a file: (skeleton names, motion, frame time) or the error's message and line."""
    try:
        c = read_bvh(path)
        return ("clip", c.skeleton.names, c.motion.tobytes(), c.motion.shape, c.frame_time, c.motion_line)
    except MotioncError as exc:
        return ("error", str(exc).replace(str(path), "P"))


def test_ascii_files_decode_only_their_header_and_read_as_before(tmp_path):
    """An ASCII file without CR is parsed from its bytes (only the header decoded, no copy of a long
    body); the same content with CRLF line ends goes the whole-text path. Both give the same clip, or
    the same error and line, on the sample clip cut, or with junk (NUL, \\x1c, a word, nan) planted
    anywhere: the header's end, the first numbers, deep in the body."""
    base = (Path(__file__).resolve().parent.parent / "mocap" / "box_lift.bvh").read_bytes().replace(b"\r\n", b"\n")
    assert b"\r" not in base and base.isascii()
    m = base.index(b"MOTION")
    rng = np.random.default_rng(3)
    cases = [base, base[:m + 12], base[:m + 30], base[: len(base) - 7], base.replace(b"Frame Time", b"Frame  Time", 1)]
    for junk in (b"\x00", b"\x1c", b" x ", b" nan ", b"\x1c\x1c", b"\n\n"):
        for at in [m - 3, m + 8, m + 20, m + 40, m + 200, *rng.integers(m, len(base), 4)]:
            cases.append(base[:at] + junk + base[at:])
    cases.append(base[:m + 7] + b"\x1c" * 5000 + base[m + 7:])  # the header beyond the prefix searched
    seen = set()
    for i, data in enumerate(cases):
        a, b = tmp_path / f"lf{i}.bvh", tmp_path / f"crlf{i}.bvh"
        a.write_bytes(data)
        b.write_bytes(data.replace(b"\n", b"\r\n"))
        oa, ob = _outcome(a), _outcome(b)
        assert oa == ob, (i, oa[:2], ob[:2])
        seen.add(oa[0])
    assert seen == {"clip", "error"}  # both kinds of outcome were compared
