"""Exports (issue 15): each format read back with its consumer's own library equals /q and the locked
configuration; bodies equal forward kinematics of the same configuration (MuJoCo and Pinocchio);
the video and contact sheet show skeleton and robot; bad input is one line and exit code 2."""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
    os.environ.setdefault("MUJOCO_GL", "egl")  # in-process pictures below: before mujoco is first imported

ROOT = Path(__file__).resolve().parent.parent
H1 = ROOT / "tests" / "robots" / "unitree_h1_2_mjcf.toml"
TOL = 1e-9


def cli(*args, env_extra=None):
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY")}
    env.update(env_extra or {})
    return subprocess.run([sys.executable, "-m", "motionc.cli", *args], capture_output=True, text=True, cwd=ROOT,
                          env=env, timeout=600)


@pytest.fixture(scope="module")
def ruina_file(tmp_path_factory) -> Path:
    """Fixed base (Ruina: a platform, locked hip and waist), smoothed at 500 Hz."""
    out = tmp_path_factory.mktemp("exp") / "box.ruina.h5"
    r = cli("compile", "mocap/box_lift.bvh", "-o", str(out), "--frames", "0:90")
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture(scope="module")
def h1_file(shared, tmp_path_factory) -> Path:
    """Floating base (H1-2: free joint locked at 1.03 m, legs and torso locked)."""
    out = tmp_path_factory.mktemp("exp") / "ellipse.h1.h5"
    r = cli("compile", "mocap/ellipse.bvh", "--robot", str(H1), "-o", str(out), "--frames", "0:60")
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture(params=["ruina", "h1"])
def traj_file(request) -> Path:
    return request.getfixturevalue(f"{request.param}_file")


def _expected(path: Path) -> dict:
    """What every export must hold, from the file and the model alone (Pinocchio, not motionc)."""
    import pinocchio as pin

    with h5py.File(path) as f:
        q, t = f["q"][()], f["time"][()]
        names = [n.decode() for n in f["joint_names"][()]]
        q_full = np.array(json.loads(f.attrs["locked_q_full"]))
        locked = json.loads(f.attrs["locked_joints"])
        model_file = str(f.attrs["model_file"])
        model = pin.buildModelFromMJCF(model_file)
    root = None
    if model.joints[1].shortname() == "JointModelFreeFlyer":
        v = q_full[:7]
        root = (v[:3], np.array([v[6], v[3], v[4], v[5]]))  # wxyz
    return {"q": q, "time": t - t[0], "names": names, "locked": locked, "root": root, "model": model,
            "q_full": q_full, "model_file": model_file}


def _check_joints(names, pos, exp):
    names = [str(n) for n in names]
    for k, n in enumerate(exp["names"]):
        assert np.abs(pos[:, names.index(n)] - exp["q"][:, k]).max() <= TOL, n
    assert exp["locked"], "the file locks joints: the check must not be vacuous"
    for n, v in exp["locked"].items():
        assert np.abs(pos[:, names.index(n)] - v).max() <= TOL, n
    assert set(names) == set(exp["names"]) | set(exp["locked"])  # every 1-DOF joint, nothing else


def _export(src: Path, fmt: str, out: Path, *extra) -> Path:
    r = cli("export", str(src), "--format", fmt, "-o", str(out), *extra)
    assert r.returncode == 0, r.stderr
    return out


def test_csv_read_back_with_pandas(traj_file, tmp_path):
    import pandas as pd  # test extra: a missing consumer library fails, it does not skip
    df = pd.read_csv(_export(traj_file, "csv", tmp_path / "m.csv"))
    exp = _expected(traj_file)
    cols = list(df.columns)
    assert cols[:8] == ["time", "root_x", "root_y", "root_z", "root_qw", "root_qx", "root_qy", "root_qz"]
    assert np.abs(df["time"].to_numpy() - exp["time"]).max() <= TOL
    _check_joints(cols[8:], df[cols[8:]].to_numpy(), exp)
    if exp["root"] is not None:
        p, qw = exp["root"]
        assert np.abs(df[cols[1:4]].to_numpy() - p).max() <= TOL
        assert np.abs(df[cols[4:8]].to_numpy() - qw).max() <= TOL


def _pin_body_poses(exp: dict, names) -> tuple[np.ndarray, np.ndarray]:
    """World positions and rotations of the named bodies by Pinocchio, for every sample of /q."""
    import pinocchio as pin

    model = exp["model"]
    data = model.createData()
    idx = [model.joints[model.getJointId(n)].idx_q for n in exp["names"]]
    fid = [model.getFrameId(str(n), pin.FrameType.BODY) for n in names]
    P, R = [], []
    for q in exp["q"]:
        qf = exp["q_full"].copy()
        qf[idx] = q
        pin.framesForwardKinematics(model, data, qf)
        P.append([data.oMf[f].translation.copy() for f in fid])
        R.append([data.oMf[f].rotation.copy() for f in fid])
    return np.array(P), np.array(R)


def _quat_to_mat(q):
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def test_npz_bodies_equal_forward_kinematics(traj_file, tmp_path):
    import mujoco

    z = np.load(_export(traj_file, "npz", tmp_path / "m.npz"))
    exp = _expected(traj_file)
    for k in ("fps", "joint_names", "joint_pos", "joint_vel", "body_names", "body_pos_w", "body_quat_w",
              "body_lin_vel_w", "body_ang_vel_w"):
        assert k in z.files, k
    assert str(z["quat_order"]) == "wxyz"
    assert abs(float(z["fps"][0]) - 500.0) < 1e-6
    _check_joints(z["joint_names"], z["joint_pos"], exp)
    # Pinocchio, from the trajectory file alone: every body's position and rotation
    P, R = _pin_body_poses(exp, z["body_names"])
    assert np.abs(z["body_pos_w"] - P).max() <= 1e-9
    assert np.abs(_quat_to_mat(z["body_quat_w"]) - R).max() <= 1e-9
    # MuJoCo, from the npz alone (its joints and its root body), at a few samples
    m = mujoco.MjModel.from_xml_path(exp["model_file"])
    d = mujoco.MjData(m)
    names = [str(n) for n in z["joint_names"]]
    root = list(z["body_names"]).index(str(z["root_body"]))
    for i in (0, len(z["joint_pos"]) // 2, len(z["joint_pos"]) - 1):
        d.qpos[:] = m.qpos0
        for j in range(m.njnt):
            if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
                a = m.jnt_qposadr[j]
                d.qpos[a:a + 3], d.qpos[a + 3:a + 7] = z["body_pos_w"][i, root], z["body_quat_w"][i, root]
            else:
                name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
                d.qpos[m.jnt_qposadr[j]] = z["joint_pos"][i, names.index(name)]
        mujoco.mj_kinematics(m, d)
        assert np.abs(d.xpos[1:] - z["body_pos_w"][i]).max() <= 1e-9
    # velocities: the derivative of the positions (central differences at 500 Hz)
    dt = 1.0 / float(z["fps"][0])
    fd = (z["body_pos_w"][2:] - z["body_pos_w"][:-2]) / (2 * dt)
    scale = max(1.0, np.abs(fd).max())
    assert np.abs(fd - z["body_lin_vel_w"][1:-1]).max() <= 1e-3 * scale
    assert np.abs(z["body_lin_vel_w"]).max() > 1e-3  # moving: the comparison above is not vacuous


def test_mcap_read_back_with_mcap_ros2(traj_file, tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    out = _export(traj_file, "mcap", tmp_path / "m.mcap")
    exp = _expected(traj_file)
    msgs: dict[str, list] = {}
    with open(out, "rb") as f:
        for schema, channel, message, ros_msg in make_reader(f, decoder_factories=[DecoderFactory()]) \
                .iter_decoded_messages():
            msgs.setdefault(channel.topic, []).append((schema.name, message.log_time, ros_msg))
    assert {k: v[0][0] for k, v in msgs.items()} == {"/joint_trajectory": "trajectory_msgs/msg/JointTrajectory",
                                                     "/joint_states": "sensor_msgs/msg/JointState",
                                                     "/root_pose": "geometry_msgs/msg/PoseStamped"}
    (_, _, jt), = msgs["/joint_trajectory"]
    pos = np.array([p.positions for p in jt.points])
    _check_joints(jt.joint_names, pos, exp)
    t = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in jt.points])
    assert np.abs(t - exp["time"]).max() <= 1e-9
    js = msgs["/joint_states"]
    assert len(js) == len(exp["q"])
    _check_joints(js[0][2].name, np.array([m.position for _, _, m in js]), exp)
    stamps = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for _, _, m in js])
    assert np.abs(stamps - exp["time"]).max() <= 1e-9
    assert np.abs(np.array([ns for _, ns, _ in js]) * 1e-9 - exp["time"]).max() <= 1e-9
    if exp["root"] is not None:
        p, qw = exp["root"]
        rp = msgs["/root_pose"][-1][2].pose
        assert np.abs([rp.position.x, rp.position.y, rp.position.z] - p).max() <= TOL
        assert np.abs([rp.orientation.w, rp.orientation.x, rp.orientation.y, rp.orientation.z] - qw).max() <= TOL


def test_gmr_and_amp_read_back(traj_file, tmp_path):
    exp = _expected(traj_file)
    with open(_export(traj_file, "gmr", tmp_path / "m.pkl"), "rb") as f:
        g = pickle.load(f)
    assert {"fps", "root_pos", "root_rot", "dof_pos", "local_body_pos", "link_body_list"} <= set(g)
    _check_joints(g["joint_names"], g["dof_pos"], exp)
    if exp["root"] is not None:  # GMR: xyzw
        p, qw = exp["root"]
        assert np.abs(g["root_pos"] - p).max() <= TOL
        assert np.abs(g["root_rot"] - qw[[1, 2, 3, 0]]).max() <= TOL
    a = np.load(_export(traj_file, "amp", tmp_path / "m.amp.npz"))
    assert int(a["fps"]) == 500 and a["fps"].dtype.kind == "i"
    _check_joints(a["dof_names"], a["dof_positions"], exp)
    P, _ = _pin_body_poses(exp, a["body_names"])
    assert np.abs(a["body_positions"] - P).max() <= 1e-9


def test_resampled_export_keeps_the_samples_it_shares(ruina_file, tmp_path):
    """--fps 50 on a 500 Hz file: every 10th sample is a sample of /q (cubic Hermite through /q, /qd)."""
    exp = _expected(ruina_file)
    z = np.load(_export(ruina_file, "npz", tmp_path / "m50.npz", "--fps", "50"))
    assert float(z["fps"][0]) == 50.0
    n = len(z["joint_pos"])
    assert n == int(np.floor(exp["time"][-1] * 50 + 1e-9)) + 1
    sub = dict(exp, q=exp["q"][::10][:n])
    _check_joints(z["joint_names"], z["joint_pos"], sub)


def _one_line_exit_2(r, *words):
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("motionc: error:"), r.stderr
    for w in words:
        assert w in lines[0], lines[0]


def test_bad_input_is_one_line_and_exit_2(ruina_file, tmp_path):
    _one_line_exit_2(cli("export", str(ruina_file), "--format", "fbx", "-o", str(tmp_path / "x")), "--format", "fbx",
                     "csv")
    _one_line_exit_2(cli("export", str(ruina_file), "-f", "csv", "-o", str(tmp_path / "nope" / "m.csv")), "nope")
    _one_line_exit_2(cli("export", str(ruina_file), "-f", "csv", "-o", str(tmp_path)), "directory")
    (tmp_path / "afile").write_text("x")
    _one_line_exit_2(cli("export", str(ruina_file), "-f", "csv", "-o", str(tmp_path / "afile" / "m.csv")), "afile")
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"\x89HDF-not-really" * 10)
    _one_line_exit_2(cli("export", str(junk), "-f", "csv", "-o", str(tmp_path / "j.csv")), "junk.h5")
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["q"] = np.zeros((3, 2))
    _one_line_exit_2(cli("export", str(other), "-f", "npz", "-o", str(tmp_path / "o.npz")), "other.h5")
    _one_line_exit_2(cli("export", str(ruina_file), "-f", "csv", "--fps", "0", "-o", str(tmp_path / "z.csv")), "--fps")
    _one_line_exit_2(cli("compile", "mocap/box_lift.bvh", "-o", str(tmp_path / "c.h5"), "--export", "csv,fbx"), "fbx")
    assert not (tmp_path / "c.h5").exists()  # refused before any work
    kept = tmp_path / "kept.csv"
    kept.write_text("mine")
    _one_line_exit_2(cli("export", str(ruina_file), "-f", "csv", "-o", str(kept)), "--force")
    assert kept.read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "junk.h5", "kept.csv", "other.h5"]  # no partials


def test_mcap_without_the_ros_extra_says_how_to_install(ruina_file, tmp_path):
    code = ("import sys; sys.modules['mcap_ros2'] = None; sys.modules['mcap_ros2.writer'] = None\n"
            "sys.argv = ['motionc', 'export', sys.argv[1], '-f', 'mcap', '-o', sys.argv[2]]\n"
            "from motionc.cli import main; main()")
    r = subprocess.run([sys.executable, "-c", code, str(ruina_file), str(tmp_path / "m.mcap")], capture_output=True,
                       text=True, cwd=ROOT)
    _one_line_exit_2(r, "motionc[ros]")
    assert not list(tmp_path.iterdir())


def test_compile_exports_beside_the_output(tmp_path):
    out = tmp_path / "e.ruina.h5"
    r = cli("compile", "mocap/ellipse.bvh", "-o", str(out), "--frames", "0:30", "--export", "csv,gmr",
            "--export", "npz")
    assert r.returncode == 0, r.stderr
    for name in ("e.ruina.csv", "e.ruina.pkl", "e.ruina.npz"):
        assert (tmp_path / name).is_file(), name
    exp = _expected(out)
    _check_joints(np.load(tmp_path / "e.ruina.npz")["joint_names"], np.load(tmp_path / "e.ruina.npz")["joint_pos"],
                  exp)


def test_view_without_a_display_writes_an_html_player(ruina_file, tmp_path):
    src = tmp_path / "v.h5"
    src.write_bytes(ruina_file.read_bytes())
    r = cli("view", str(src))
    assert r.returncode == 0, r.stderr
    page = (tmp_path / "v.html").read_text()
    assert "file://" in r.stdout and "<canvas" in page and "http" not in page.split("<script", 1)[1]  # self-contained
    blob = page.split('type="application/json">', 1)[1].split("</script>", 1)[0]
    data = json.loads(blob)
    assert data["skeleton"] is True and len(data["frames"]) > 10
    assert len(data["frames"][0]) == 6 * len(data["style"])


SKELETON_RGB = (0.10, 0.85, 0.20)


def _pixels(img: np.ndarray, rgb, cos: float = 0.995, brightness: float = 60.0) -> int:
    """Pixels whose colour points the way of `rgb` (shading changes brightness, not direction)."""
    img = np.asarray(img, dtype=float)[..., :3]
    v = np.asarray(rgb, dtype=float) / np.linalg.norm(rgb)
    n = np.linalg.norm(img, axis=-1)
    return int((((img @ v) / np.maximum(n, 1e-9) > cos) & (n > brightness)).sum())


def _robot_rgb(path: Path):
    """The colour of the geoms on the robot's elbow bodies (from the model, not from motionc)."""
    import mujoco

    with h5py.File(path) as f:
        m = mujoco.MjModel.from_xml_path(str(f.attrs["model_file"]))
        body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, str(f.attrs["left_elbow_frame"]))
    g = [g for g in range(m.ngeom) if m.geom_bodyid[g] == body]
    return m.geom_rgba[g[0]][:3] if g else None


@pytest.mark.slow
def test_video_and_contact_sheet_show_skeleton_and_robot(ruina_file, tmp_path):
    import imageio.v2 as iio

    from motionc.validate.video import LINK_RGBA

    r = cli("validate", str(ruina_file), "-o", str(tmp_path / "rep"))
    assert r.returncode in (0, 1), r.stderr
    summary = json.loads((tmp_path / "rep" / "summary.json").read_text())
    assert summary["video"]["skeleton"] and summary["contact_sheet"]["skeleton"]
    sheet = iio.imread(tmp_path / "rep" / "contact_sheet.png")
    w, h = 480, 270
    tiles = [sheet[r0:r0 + h, c0:c0 + w] for r0 in range(0, sheet.shape[0], h) for c0 in range(0, sheet.shape[1], w)]
    assert 6 <= len(summary["contact_sheet"]["frames"]) <= 8 == len(tiles)
    arm = _robot_rgb(ruina_file)
    assert arm is not None
    for tile in tiles:
        assert _pixels(tile, SKELETON_RGB) > 300  # the operator's sticks
        assert _pixels(tile, arm) > 300  # the robot's arm geoms
        assert _pixels(tile, LINK_RGBA[:3]) > 50  # its kinematic tree
    reader = iio.get_reader(str(tmp_path / "rep" / "video.mp4"))
    n = reader.count_frames()
    for i in (0, n // 2, n - 1):
        img = reader.get_data(i)
        assert img.shape[:2] == (540, 960)
        assert _pixels(img, SKELETON_RGB, cos=0.99) > 1000 and _pixels(img, arm, cos=0.99) > 1000


def test_pictures_without_skeleton_or_robot_lack_them(ruina_file, h1_file):
    """The pixel counts above can fail: the same picture without the skeleton has no skeleton green,
    without the robot none of its colours; a robot without visual geoms (H1-2) still shows."""
    from motionc.export.trajectory import read_trajectory
    from motionc.validate import Playback
    from motionc.validate.video import LINK_RGBA, FrameRenderer

    traj = read_trajectory(ruina_file)
    arm = _robot_rgb(ruina_file)
    k = traj["ik/q"].shape[0] // 2
    i = int(np.searchsorted(traj["time"], traj["ik/time_in_output"][k]))
    for kw, skel, robot in (({}, True, True), ({"skeleton": False}, False, True), ({"robot": False}, True, False)):
        fr = FrameRenderer(Playback(traj), traj, 480, 270, **kw)
        img = fr.render(i, k)
        fr.close()
        assert (_pixels(img, SKELETON_RGB) > 300) == skel, kw
        assert (_pixels(img, arm) > 300) == robot, kw
        assert (_pixels(img, LINK_RGBA[:3]) > 50) == robot, kw
    traj = read_trajectory(h1_file)
    fr = FrameRenderer(Playback(traj), traj, 480, 270)
    img = fr.render(0, 0)
    fr.close()
    assert _pixels(img, SKELETON_RGB) > 300 and _pixels(img, LINK_RGBA[:3]) > 300


def test_urdf_robot_exports_joints_and_says_when_mujoco_cannot_load_it(shared, tmp_path):
    """A URDF model: joints and root from Pinocchio; formats with bodies from MuJoCo's import of the URDF
    (H1-2's vendor URDF names mesh files that are not shipped: left out, they move no body); validation
    runs on it too."""
    import pandas as pd  # test extra: a missing consumer library fails, it does not skip
    import pinocchio as pin
    src = tmp_path / "u.h5"
    r = cli("compile", "mocap/ellipse.bvh", "--robot", str(ROOT / "tests" / "robots" / "unitree_h1_2_urdf.toml"),
            "-o", str(src), "--frames", "0:30", "--export", "csv")
    assert r.returncode == 0, r.stderr
    df = pd.read_csv(tmp_path / "u.csv")
    with h5py.File(src) as f:  # the URDF is not MJCF (_expected builds from MJCF): the file directly
        q, names = f["q"][()], [n.decode() for n in f["joint_names"][()]]
        locked = json.loads(f.attrs["locked_joints"])
    for k, n in enumerate(names):
        assert np.abs(df[n].to_numpy() - q[:, k]).max() <= TOL
    assert set(df.columns[8:]) == set(names) | set(locked)
    # formats with bodies: MuJoCo imports the URDF (motionc.robot.mujoco_model; the vendor's missing meshes
    # move no body); the bodies' poses agree with Pinocchio's FK of the file's q (distances: frame-free)
    r = cli("export", str(src), "-f", "npz", "-o", str(tmp_path / "u.npz"))
    assert r.returncode == 0, r.stderr
    z = np.load(tmp_path / "u.npz")
    bodies = [str(b) for b in z["body_names"]]
    with h5py.File(src) as f:
        q_full = np.array(json.loads(f.attrs["locked_q_full"]))
        model = pin.buildModelFromUrdf(f.attrs["model_file"])
    data = model.createData()
    for k in (0, len(q) - 1):
        qk = q_full.copy()
        qk[[model.joints[model.getJointId(n)].idx_q for n in names]] = q[k]
        pin.framesForwardKinematics(model, data, qk)
        for a, b in (("pelvis", "left_wrist_yaw_link"), ("left_shoulder_pitch_link", "right_wrist_yaw_link")):
            pa, pb = (data.oMf[model.getFrameId(x)].translation for x in (a, b))
            d_pin = np.linalg.norm(pa - pb)
            d_mj = np.linalg.norm(z["body_pos_w"][k, bodies.index(a)] - z["body_pos_w"][k, bodies.index(b)])
            assert abs(d_pin - d_mj) < 1e-6, (k, a, b, d_pin, d_mj)
    # validation imports the URDF into MuJoCo (motionc.robot.mujoco_model): the vendor's missing meshes are
    # left out and said so, the replay runs (exit 0: all checks pass, 1: one fails; never 2 or a traceback)
    r = cli("validate", str(src), "--no-video", "-o", str(tmp_path / "u.report"))
    assert r.returncode in (0, 1) and "Traceback" not in r.stderr, r.stderr
    summary = json.loads((tmp_path / "u.report" / "summary.json").read_text())
    checks = {c["name"]: c for c in summary["checks"]}
    assert "mesh not found" in json.dumps(summary) and checks["joint_limits"]["passed"], summary


def test_mcap_messages_decode_with_the_official_ros2_definitions(ruina_file, tmp_path):
    """Independent of the schema text the file carries: rosbags' own ROS 2 (Humble) message
    definitions decode the raw CDR of every message to the same values."""
    from mcap.reader import make_reader
    from rosbags import typesys

    ts = typesys.get_typestore(typesys.Stores.ROS2_HUMBLE)
    out = _export(ruina_file, "mcap", tmp_path / "m.mcap")
    exp = _expected(ruina_file)
    seen: dict[str, list] = {}
    with open(out, "rb") as f:
        for schema, channel, msg in make_reader(f).iter_messages():
            seen.setdefault(channel.topic, []).append(ts.deserialize_cdr(msg.data, schema.name))
    (jt,) = seen["/joint_trajectory"]
    _check_joints(jt.joint_names, np.array([p.positions for p in jt.points]), exp)
    js = seen["/joint_states"]
    _check_joints(js[0].name, np.array([m.position for m in js]), exp)
    assert len(seen["/root_pose"]) == len(js) == len(exp["q"])


def test_html_player_script_runs(ruina_file, tmp_path):
    """The player's own script, run by node against a stub canvas: it parses its data and draws
    frames (including a first animation frame stamped before the script's start)."""
    import shutil

    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed: the script is checked in a browser only")
    page = _export(ruina_file, "html", tmp_path / "p.html").read_text()
    blob = page.split('type="application/json">', 1)[1].split("</script>", 1)[0]
    script = page.rsplit("<script>", 1)[1].rsplit("</script>", 1)[0]
    stub = """
const calls = {stroke: 0};
const noop = ['beginPath', 'moveTo', 'lineTo', 'fillRect'];
const ctx = new Proxy({}, {get: (t, k) => k === 'stroke' ? (() => { calls.stroke++; }) :
  (noop.includes(k) ? (() => {}) : t[k]), set: (t, k, v) => { t[k] = v; return true; }});
const els = {data: {textContent: DATA}, c: {getContext: () => ctx, clientWidth: 800, clientHeight: 500},
             seek: {}, info: {}, play: {}};
global.document = {getElementById: id => els[id], addEventListener: () => {}};
global.window = {};
global.performance = {now: () => 1000};
const stamps = [990, 1500, 2500]; let n = 0;
global.requestAnimationFrame = f => { if (n < stamps.length) f(stamps[n++]); };
"""
    js = tmp_path / "run.js"
    report = "console.log(JSON.stringify([els.info.textContent, calls.stroke]))"
    js.write_text(f"const DATA = {json.dumps(blob)};\n{stub}\n{script}\n{report}")
    r = subprocess.run([node, str(js)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    info, strokes = json.loads(r.stdout.strip().splitlines()[-1])
    data = json.loads(blob)
    assert info.startswith("frame ") and f"/{data['n_frames']}" in info
    assert strokes > 3 * len(data["style"])  # three frames drawn, every primitive stroked


@pytest.mark.parametrize("edit, words", [
    (lambda f: f.attrs.__setitem__("format_version", 3), ["format_version 3 is newer"]),
    (lambda f: f.attrs.__setitem__("model_sha256", "0" * 64), ["robot model changed"]),
    (lambda f: f["tau"].__setitem__((5, 3), np.nan), ["/tau", "non-finite"]),
])
def test_export_makes_the_entry_check_of_inspect_and_validate(ruina_file, tmp_path, edit, words):
    """A file inspect and validate refuse (a newer format, another model, a NaN force) is refused by
    export too: one line, exit 2, no output (it used to export it)."""
    import shutil

    bad = tmp_path / "bad.h5"
    shutil.copy(ruina_file, bad)
    with h5py.File(bad, "r+") as f:
        edit(f)
    for fmt in ("csv", "npz"):
        _one_line_exit_2(cli("export", str(bad), "-f", fmt, "-o", str(tmp_path / f"o.{fmt}")), "bad.h5", *words)
        assert not (tmp_path / f"o.{fmt}").exists()
    _one_line_exit_2(cli("inspect", str(bad)), *words)
