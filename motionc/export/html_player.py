"""`html`: a self-contained HTML player (one file, no network, no install: any browser opens it).

The robot (its primitive geoms and its kinematic tree as sticks, by MuJoCo forward kinematics), the
wrist and elbow targets and the operator's skeleton (scaled, beside the robot; `export.skeleton`)
drawn on a 2D canvas with a small inline script: drag to orbit, wheel to zoom, space to play or
pause, a slider and a frame counter. Positions are world frame, rounded to 0.1 mm, at the
motion's rate capped to MAX_FPS (resampled to 30 Hz above it) to keep the file small. It is what
`motionc view` writes when there is no display (docs/exports.md says why HTML and not a recording).
"""

from __future__ import annotations

import json
from typing import BinaryIO

import numpy as np

from motionc.export.motion import RobotMotion, motion_from_trajectory, mujoco_model, qpos
from motionc.export.skeleton import beside, operator_skeleton
from motionc.export.trajectory import read_trajectory
from motionc.layout import SIDES

MAX_FPS = 60.0
PLAYER_FPS = 30.0
DRAWN = {"sphere": 2, "capsule": 3, "ellipsoid": 4, "cylinder": 5, "box": 6}  # mjtGeom values


def scene_data(motion: RobotMotion) -> dict:
    """Everything the player draws, as JSON-able lists (world frame, m)."""
    import mujoco

    traj = read_trajectory(motion.source)
    if motion.fps > MAX_FPS + 1e-9:
        motion = motion_from_trajectory(traj, motion.source, PLAYER_FPS)
    mm = mujoco_model(motion.model_file)
    d = mujoco.MjData(mm)
    geoms = [g for g in range(mm.ngeom) if mm.geom_bodyid[g] > 0 and int(mm.geom_type[g]) in DRAWN.values()]
    links = [(int(mm.body_parentid[b]), b) for b in range(1, mm.nbody) if mm.body_parentid[b] > 0]
    a = traj.attrs
    bid = {k: mujoco.mj_name2id(mm, mujoco.mjtObj.mjOBJ_BODY, str(a.get(k, ""))) for k in
           ["root_frame"] + [f"{s}_{f}_frame" for s in SIDES for f in ("shoulder", "elbow", "wrist")]}
    t_frames = np.asarray(traj.datasets.get("ik/time_in_output", traj["ik/time"]))
    T0 = float(traj["time"][0])
    kf = np.clip(np.searchsorted(t_frames - T0, motion.time - 1e-9), 0, len(t_frames) - 1)
    tgt = [np.asarray(traj[f"targets/{s}_{p}_pos"]) for s in SIDES for p in ("wrist", "elbow")]

    def radius_and_axis(g, R):
        size, kind = mm.geom_size[g], int(mm.geom_type[g])
        if kind in (DRAWN["capsule"], DRAWN["cylinder"]):
            return size[0], R[:, 2] * size[1]
        if kind == DRAWN["sphere"]:
            return size[0], np.zeros(3)
        order = np.argsort(size)  # box, ellipsoid: a stick along the longest axis, as thick as the middle one
        return size[order[1]], R[:, order[2]] * size[order[2]]

    frames, placed = [], None
    for i in range(motion.n):
        d.qpos[:], d.qvel[:] = qpos(mm, motion, i)
        mujoco.mj_kinematics(mm, d)
        prims = []
        for g in geoms:
            r, ax = radius_and_axis(g, d.geom_xmat[g].reshape(3, 3))
            c = d.geom_xpos[g]
            prims.append([*(c - ax), *(c + ax)])
        for p, b in links:
            prims.append([*d.xpos[p], *d.xpos[b]])
        ok = min(bid.values()) >= 0
        pr = d.xpos[bid["root_frame"]] if ok else np.zeros(3)
        Rr = d.xmat[bid["root_frame"]].reshape(3, 3) if ok else np.eye(3)
        k = int(kf[i])
        for tg in tgt:
            p = pr + Rr @ tg[k]
            prims.append([*p, *p])
        if placed is None:
            pts = {k2[:-6]: Rr.T @ (d.xpos[b] - pr) for k2, b in bid.items() if k2 != "root_frame"} if ok else None
            arm, chest, offset = beside(pts) if pts else (0.5, np.zeros(3), np.array([0, -1.0, 0]))
            placed = operator_skeleton(traj, arm, chest, offset) or False
        if placed:
            P = {n: pr + Rr @ v[k] for n, v in placed.points.items()}
            prims += [[*P[a1], *P[b1]] for a1, b1 in placed.bones]
            prims += [[*v, *v] for v in P.values()]
        frames.append(np.round(np.asarray(prims), 4).ravel().tolist())
    style = []  # per primitive: [radius m, css colour]
    for g in geoms:
        rgba = mm.mat_rgba[mm.geom_matid[g]] if mm.geom_matid[g] >= 0 else mm.geom_rgba[g]
        r, _ = radius_and_axis(g, np.eye(3))
        style.append([round(float(r), 4), _css(rgba)])
    style += [[0.008, _css((0.70, 0.40, 0.95, 1))] for _ in links]
    style += [[0.025, _css((1, 0.2, 0.2, 0.9) if "wrist" in p else (0.2, 0.5, 1, 0.9))]
              for s in SIDES for p in ("wrist", "elbow")]
    if placed:
        style += [[0.012, _css((0.1, 0.85, 0.2, 1))] for _ in placed.bones]
        style += [[0.02, _css((0.95, 0.85, 0.1, 1))] for _ in placed.points]
    first = np.asarray(frames[0]).reshape(-1, 6)
    return {"fps": motion.fps, "time": np.round(motion.time, 6).tolist(), "frame": (kf + 1).tolist(),
            "n_frames": len(t_frames), "style": style, "frames": frames,
            "centre": np.round(first[:, :3].mean(axis=0), 4).tolist(),
            "extent": round(float(np.linalg.norm(first[:, :3] - first[:, :3].mean(axis=0), axis=1).max()), 4),
            "title": f"{motion.source.name} ({a.get('robot', '')})",
            "skeleton": bool(placed), "scale": placed.scale if placed else None}


def _css(rgba) -> str:
    r, g, b, al = (float(x) for x in rgba)
    return f"rgba({int(255 * r)},{int(255 * g)},{int(255 * b)},{al:.2f})"


PAGE = """<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>motionc: __TITLE__</title>
<style>body{margin:0;overflow:hidden;background:#111;color:#ddd;font:14px sans-serif}#bar{padding:6px 10px}
canvas{display:block;width:100vw;height:calc(100vh - 40px)}input[type=range]{width:50vw;vertical-align:middle}</style>
</head><body><div id="bar"><button id="play">pause</button> <input id="seek" type="range" min="0" value="0">
<span id="info"></span> <span style="color:#888">drag: orbit, wheel: zoom, space: play/pause.
<span style="color:#3d3">green</span>: operator,
<span style="color:#f44">red</span>/<span style="color:#48f">blue</span>: wrist/elbow targets,
 <span style="color:#b6f">purple</span>: robot links</span></div><canvas id="c"></canvas>
<script id="data" type="application/json">__DATA__</script>
<script>
const D = JSON.parse(document.getElementById('data').textContent);
const cv = document.getElementById('c'), cx = cv.getContext('2d');
const seek = document.getElementById('seek'), info = document.getElementById('info');
seek.max = D.frames.length - 1;
let az = 0.35, el = 0.25, dist = 2.4 * D.extent + 0.5, i = 0, playing = true, t0 = performance.now(), drag = null;
function view(p) {  // world -> camera (x right, y up, z depth)
  const c = D.centre, x = p[0] - c[0], y = p[1] - c[1], z = p[2] - c[2];
  const ca = Math.cos(az), sa = Math.sin(az), ce = Math.cos(el), se = Math.sin(el);
  const xr = ca * y - sa * x, yr = ca * x + sa * y;      // about z: camera looks along -x at az = 0
  return [xr, ce * z - se * yr, dist - (ce * yr + se * z)];
}
function draw() {
  const w = cv.width = cv.clientWidth, h = cv.height = cv.clientHeight, f = 0.9 * h;
  cx.fillStyle = '#151a20'; cx.fillRect(0, 0, w, h);
  cx.strokeStyle = '#2a3440'; cx.lineWidth = 1;  // floor grid at z = 0
  for (let g = -3; g <= 3; g += 0.5) for (const [a, b] of [[[g, -3, 0], [g, 3, 0]], [[-3, g, 0], [3, g, 0]]]) {
    const p = view(a), q = view(b); if (p[2] < 0.1 || q[2] < 0.1) continue;
    cx.beginPath(); cx.moveTo(w / 2 + f * p[0] / p[2], h / 2 - f * p[1] / p[2]);
    cx.lineTo(w / 2 + f * q[0] / q[2], h / 2 - f * q[1] / q[2]); cx.stroke(); }
  const F = D.frames[i], items = [];
  for (let k = 0; k < D.style.length; k++) {
    const a = view(F.slice(6 * k, 6 * k + 3)), b = view(F.slice(6 * k + 3, 6 * k + 6));
    if (a[2] > 0.05 && b[2] > 0.05) items.push([(a[2] + b[2]) / 2, a, b, D.style[k]]);
  }
  items.sort((u, v) => v[0] - u[0]);
  cx.lineCap = 'round';
  for (const [z, a, b, s] of items) {
    cx.strokeStyle = s[1]; cx.lineWidth = Math.max(1, 2 * f * s[0] / z);
    cx.beginPath(); cx.moveTo(w / 2 + f * a[0] / a[2], h / 2 - f * a[1] / a[2]);
    cx.lineTo(w / 2 + f * b[0] / b[2] + 0.01, h / 2 - f * b[1] / b[2]); cx.stroke();
  }
  info.textContent = `frame ${D.frame[i]}/${D.n_frames}  t = ${D.time[i].toFixed(3)} s  (${D.title})`;
  seek.value = i;
}
function tick(now) {
  if (playing) { i = Math.max(0, Math.floor((now - t0) / 1000 * D.fps)) % D.frames.length; }
  draw(); requestAnimationFrame(tick);
}
document.getElementById('play').onclick = () => { playing = !playing; t0 = performance.now() - i / D.fps * 1000;
  document.getElementById('play').textContent = playing ? 'pause' : 'play'; };
document.addEventListener('keydown', e => { if (e.code === 'Space') { e.preventDefault();
  document.getElementById('play').click(); } });
seek.oninput = () => { i = +seek.value; t0 = performance.now() - i / D.fps * 1000; };
cv.onmousedown = e => drag = [e.clientX, e.clientY];
window.onmouseup = () => drag = null;
window.onmousemove = e => { if (!drag) return; az += (e.clientX - drag[0]) * 0.01;
  el = Math.max(-1.4, Math.min(1.4, el + (e.clientY - drag[1]) * 0.01)); drag = [e.clientX, e.clientY]; };
cv.onwheel = e => { e.preventDefault(); dist = Math.max(0.5, dist * Math.exp(e.deltaY * 0.001)); };
requestAnimationFrame(tick);
</script></body></html>
"""


def page(data: dict) -> str:
    blob = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    title = str(data["title"]).replace("&", "&amp;").replace("<", "&lt;")
    return PAGE.replace("__TITLE__", title).replace("__DATA__", blob)


def write(f: BinaryIO, motion: RobotMotion) -> None:
    f.write(page(scene_data(motion)).encode())
