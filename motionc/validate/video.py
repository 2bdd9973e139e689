"""The validation video and contact sheet: the operator's skeleton beside the robot, with the targets.

Each picture shows, in MuJoCo's renderer with every geom group enabled (a model may hide its
visual or collision geoms in groups the default option leaves off):
- the robot at the sample of `/q` nearest the picture's time, and its kinematic tree as purple sticks
  (body to parent body), so that a model without visual geoms still shows a robot;
- the wrist (red) and elbow (blue) targets of the mocap frame at that time, at the robot;
- the operator's skeleton (green sticks, yellow joints): the clip's keypoints from `/operator/*`,
  scaled to the robot's arm length and standing beside it in the robot's root frame
  (`motionc.export.skeleton`); files written before `/operator/*` existed show the robot alone;
- a caption: frame counter, time and the per-frame wrist position error of the pose shown.
`render_video` writes an MP4 (atomically); `contact_sheet` a PNG grid of 6-8 evenly spaced frames.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from motionc.export.skeleton import beside, operator_skeleton
from motionc.layout import SIDES

SKELETON_RGBA = (0.10, 0.85, 0.20, 1.0)  # bones: the green the tests look for
JOINT_RGBA = (0.95, 0.85, 0.10, 1.0)
LINK_RGBA = (0.70, 0.40, 0.95, 1.0)  # the robot's kinematic tree: visible even on a model without geoms
TARGET_RGBA = {"wrist": (1.0, 0.2, 0.2, 0.8), "elbow": (0.2, 0.5, 1.0, 0.8)}


class FrameRenderer:
    """Renders the picture of (sample i of /q, mocap frame k) as an (H, W, 3) uint8 array."""

    def __init__(self, pb, traj, width: int = 960, height: int = 540, side_by_side: bool = True,
                 robot: bool = True, skeleton: bool = True):
        """`robot`/`skeleton`: draw them (a picture without one is the check that a test can fail)."""
        mj = pb.mj
        self.mj, self.pb, self.traj = mj, pb, traj
        m = pb.m
        m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), width)
        m.vis.global_.offheight = max(int(m.vis.global_.offheight), height)
        self.w, self.h = width, height
        self.renderer = mj.Renderer(m, height, width)
        for flag in (mj.mjtRndFlag.mjRND_SHADOW, mj.mjtRndFlag.mjRND_REFLECTION):  # 3.5x the cost in software GL
            self.renderer.scene.flags[flag] = 0
        self.option = mj.MjvOption()
        self.option.geomgroup[:] = 1 if robot else 0  # every group: the robot whatever groups its model uses
        self.robot = robot
        self.links = [(int(m.body_parentid[b]), b) for b in range(1, m.nbody) if m.body_parentid[b] > 0]
        Q = traj["q"]
        self.N = traj["ik/q"].shape[0]
        self.frames = traj.datasets.get("ik/frames", np.arange(self.N))
        self.tgt = {f"{s}_{p}": traj[f"targets/{s}_{p}_pos"] for s in SIDES for p in ("wrist", "elbow")}
        # robot geometry at the first sample: arm length, shoulder midpoint, root pose
        pb.set(Q[0])
        mj.mj_kinematics(m, pb.d)
        pr, Rr = self._root()
        a = traj.attrs
        pts = {}
        for s in SIDES:
            for f in ("shoulder", "elbow", "wrist"):
                b = mj.mj_name2id(m, mj.mjtObj.mjOBJ_BODY, str(a.get(f"{s}_{f}_frame", "")))
                pts[f"{s}_{f}"] = Rr.T @ (pb.d.xpos[b] - pr) if b >= 0 else np.zeros(3)
        arm, chest, offset = beside(pts, side_by_side)
        width_sh = float(np.linalg.norm(pts["left_shoulder"] - pts["right_shoulder"]))
        self.skeleton = operator_skeleton(traj, arm, chest, offset) if skeleton else None
        self.stick = 0.018 * arm / 0.5
        # camera: from the robot's front, turned a little, framing robot and skeleton
        mid = chest + offset / 2 - np.array([0.0, 0.0, 0.45 * arm])
        fwd = -Rr[:, 0]
        cam = mj.MjvCamera()
        cam.lookat[:] = pr + Rr @ mid
        cam.azimuth = float(np.degrees(np.arctan2(fwd[1], fwd[0]))) + 8.0
        cam.elevation = -10.0
        span_w = abs(offset[1]) + width_sh + 2.8 * arm
        span_h = 2.6 * arm
        aspect = width / height
        t = np.tan(np.radians(m.vis.global_.fovy / 2))
        cam.distance = 1.05 * max(span_w / (2 * t * aspect), span_h / (2 * t))
        self.cam = cam

    def _root(self):
        d, b = self.pb.d, self.pb.body["root"]
        return d.xpos[b].copy(), d.xmat[b].reshape(3, 3).copy()

    def _add(self, kind, size, pos, rgba, to=None):
        mj, sc = self.mj, self.renderer.scene
        if sc.ngeom >= sc.maxgeom:
            return
        g = sc.geoms[sc.ngeom]
        rgba = np.asarray(rgba, dtype=np.float32)
        if to is None:
            mj.mjv_initGeom(g, kind, np.array([size, 0, 0]), np.asarray(pos, float), np.eye(3).ravel(), rgba)
        else:
            mj.mjv_initGeom(g, kind, np.zeros(3), np.zeros(3), np.eye(3).ravel(), rgba)
            mj.mjv_connector(g, kind, size, np.asarray(pos, float), np.asarray(to, float))
        sc.ngeom += 1

    def render(self, i: int, k: int, caption: bool = True) -> np.ndarray:
        """The picture of sample i of /q with mocap frame k's targets and skeleton."""
        mj, pb = self.mj, self.pb
        pb.set(self.traj["q"][i])
        mj.mj_forward(pb.m, pb.d)
        self.renderer.update_scene(pb.d, camera=self.cam, scene_option=self.option)
        pr, Rr = self._root()
        if self.robot:  # the kinematic tree as sticks, under the geoms
            x = pb.d.xpos
            for p, b in self.links:
                if np.linalg.norm(x[b] - x[p]) > 1e-4:
                    self._add(mj.mjtGeom.mjGEOM_CAPSULE, 0.6 * self.stick, x[p], LINK_RGBA, to=x[b])
        err = {}
        for name, p in self.tgt.items():
            part = name.split("_")[1]
            self._add(mj.mjtGeom.mjGEOM_SPHERE, 0.025, pr + Rr @ p[k], TARGET_RGBA[part])
            if part == "wrist":
                b = pb.body[f"{name}_frame"]
                err[name.split("_")[0]] = float(np.linalg.norm(Rr.T @ (pb.d.xpos[b] - pr) - p[k]))
        sk = self.skeleton
        if sk is not None:
            P = {n: pr + Rr @ v[k] for n, v in sk.points.items()}
            for a, b in sk.bones:
                self._add(mj.mjtGeom.mjGEOM_CAPSULE, self.stick, P[a], SKELETON_RGBA, to=P[b])
            for v in P.values():
                self._add(mj.mjtGeom.mjGEOM_SPHERE, 1.8 * self.stick, v, JOINT_RGBA)
        img = self.renderer.render()
        if caption:
            t = float(self.traj["time"][i])
            lines = [f"frame {k + 1}/{self.N} (clip frame {int(self.frames[k])})   t = {t:.3f} s",
                     "wrist error  " + "   ".join(f"{s[0].upper()} {err[s] * 1e3:.1f} mm" for s in SIDES)]
            if sk is not None:
                lines.append(f"green: operator (x{sk.scale:.2f})   red/blue: wrist/elbow targets")
            else:
                lines.append("no operator keypoints in this file   red/blue: wrist/elbow targets")
            img = _caption(img, lines)
        return img

    def close(self):
        self.renderer.close()


def _caption(img: np.ndarray, lines: list[str]) -> np.ndarray:
    from PIL import Image, ImageDraw, ImageFont

    im = Image.fromarray(img)
    draw = ImageDraw.Draw(im)
    size = max(11, img.shape[0] // 30)
    try:
        font = ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1
        font = ImageFont.load_default()
    y = 6
    for line in lines:
        box = draw.textbbox((8, y), line, font=font)
        draw.rectangle((box[0] - 4, box[1] - 2, box[2] + 4, box[3] + 2), fill=(0, 0, 0))
        draw.text((8, y), line, fill=(255, 255, 255), font=font)
        y = box[3] + 6
    return np.asarray(im)


def _schedule(traj, t_out: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(sample of /q, mocap frame) shown at each output time (s)."""
    T = traj["time"]
    idx = np.clip(np.round((t_out - T[0]) * (len(T) - 1) / max(T[-1] - T[0], 1e-12)).astype(int), 0, len(T) - 1)
    t_frames = traj.datasets.get("ik/time_in_output", traj["ik/time"])
    kf = np.clip(np.searchsorted(t_frames, T[idx] - 1e-9), 0, len(t_frames) - 1)
    return idx, kf


def render_video(path: Path, pb, traj, fps: float = 30.0, progress=None, size=(960, 540)) -> dict:
    """The MP4 (H.264) at `fps`, written to a temporary file and renamed over `path`."""
    import imageio.v2 as imageio

    T = traj["time"]
    idx, kf = _schedule(traj, np.arange(T[0], T[-1] + 1e-9, 1.0 / fps))
    fr = FrameRenderer(pb, traj, *size)
    tmp = path.with_name(f".{path.name}.tmp.mp4")
    writer = imageio.get_writer(str(tmp), fps=fps, codec="libx264", quality=6, macro_block_size=4)
    try:
        for i, k in zip(idx, kf, strict=True):
            writer.append_data(fr.render(int(i), int(k)))
            if progress:
                progress(1)
    except BaseException:
        writer.close()
        Path(tmp).unlink(missing_ok=True)
        raise
    finally:
        fr.close()
    writer.close()
    os.replace(tmp, path)
    return {"file": path.name, "frames": int(len(idx)), "fps": fps, "size": list(size),
            "skeleton": fr.skeleton is not None}


def contact_sheet(path: Path, pb, traj, n: int = 8, cols: int = 4, size=(480, 270)) -> dict:
    """A PNG grid of `n` (6-8) evenly spaced frames over the clip, each with its caption."""
    from PIL import Image

    n = int(np.clip(n, 6, 8))
    N = traj["ik/q"].shape[0]
    ks = np.unique(np.round(np.linspace(0, N - 1, n)).astype(int))
    t_frames = traj.datasets.get("ik/time_in_output", traj["ik/time"])
    idx, _ = _schedule(traj, t_frames[ks])
    fr = FrameRenderer(pb, traj, *size)
    try:
        tiles = [fr.render(int(i), int(k)) for i, k in zip(idx, ks, strict=True)]
    finally:
        fr.close()
    rows = -(-len(tiles) // cols)
    w, h = size
    sheet = np.full((rows * h, cols * w, 3), 255, dtype=np.uint8)
    for j, tile in enumerate(tiles):
        r, c = divmod(j, cols)
        sheet[r * h:(r + 1) * h, c * w:(c + 1) * w] = tile
    tmp = path.with_name(f".{path.name}.tmp.png")
    Image.fromarray(sheet).save(tmp, format="PNG")
    os.replace(tmp, path)
    return {"file": path.name, "frames": [int(k) for k in ks], "size": [cols * w, rows * h],
            "skeleton": fr.skeleton is not None}
