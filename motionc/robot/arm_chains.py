"""The arms of a humanoid model from its topology (`motionc robot init`, docs/robots.md "Onboarding").

Names only break ties: a model's joints are words (`words`: split at non-letters and camelCase humps)
matched against small vocabularies (arm, leg, finger, pelvis, side).
- `find_arms`: of the pairs of serial chains of 1-DOF revolute joints that branch from one body and
  end at a tip (`_tips`: no revolute child, several - a hand's joints branch there, whatever their
  names - or a finger), with the same number of joints, mirrored about the root frame's x-z plane,
  the one whose chains start above the root and read like arms. A chain never runs on past a tip.
- `check_root_axes`: the root frame must be x forward, y left, z up: the arms' names say which is
  the left one, the shoulders say where up is; else a frame fixed to the root body that is, else a
  one-line error.
- `_elbow_index`: the chain joint that changes the shoulder-to-wrist distance most.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pinocchio as pin

from motionc.errors import MotioncError
from motionc.layout import SIDES

MIN_ARM_JOINTS = 4  # chains shorter than this are not arms (robot init refuses fewer than 7 with its own line)

ARM_WORDS = {"arm", "shoulder", "elbow", "wrist", "hand", "forearm", "upperarm", "humerus", "palm", "sho", "elb"}
LEG_WORDS = {"leg", "hip", "knee", "ankle", "foot", "toe", "thigh", "shin", "calf", "wheel", "femur", "tibia"}
FINGER_WORDS = {"finger", "thumb", "index", "middle", "ring", "pinky", "little", "gripper", "grip", "claw"}
PELVIS_WORDS = {"pelvis", "pelvic", "hips"}
LEFT_WORDS, RIGHT_WORDS = {"left", "l", "lft"}, {"right", "r", "rgt", "rt"}


def words(name: str) -> set[str]:
    """Lower-case words of a name: split at non-letters and camelCase humps ('LArm_2' -> l, arm)."""
    parts = re.findall(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+", name)
    return {p.lower() for p in parts}


def _revolute(full: pin.Model, i: int) -> bool:
    jm = full.joints[i]
    return jm.nq == 1 and jm.nv == 1 and ("JointModelR" in jm.shortname() and "Unbounded" not in jm.shortname())


def _body_frame(full: pin.Model, joint: int) -> str:
    """The body a joint moves (its first BODY frame)."""
    for f in full.frames:
        if f.parentJoint == joint and f.type == pin.FrameType.BODY:
            return f.name
    raise MotioncError(f"joint '{full.names[joint]}' moves no body", None)


def _path(full: pin.Model, j: int) -> list[int]:
    out = []
    while j > 0:
        out.append(j)
        j = full.parents[j]
    return out[::-1]


def _tips(full: pin.Model) -> list[int]:
    """Revolute joints where a serial revolute chain ends: no revolute child, several (a hand's fingers
    branch there, whatever their names: a hand-closing joint among them does not extend the arm), or a
    finger."""
    kids: dict[int, list[int]] = {i: [] for i in range(full.njoints)}
    for i in range(1, full.njoints):
        kids[full.parents[i]].append(i)
    tips = []
    for i in range(1, full.njoints):
        if not _revolute(full, i) or words(full.names[i]) & FINGER_WORDS:
            continue
        rk = [k for k in kids[i] if _revolute(full, k)]
        if len(rk) != 1 or words(full.names[rk[0]]) & FINGER_WORDS:
            tips.append(i)
    return tips


def _root_frame(full: pin.Model, model_file: Path) -> str:
    bodies = [f for f in full.frames if f.type == pin.FrameType.BODY and f.name not in ("universe", "world")]
    for f in bodies:
        if words(f.name) & PELVIS_WORDS:
            return f.name
    for f in bodies:  # the body of the root joint (a free joint), or a fixed base's root link
        if f.parentJoint == 0 or full.parents[f.parentJoint] == 0 and not _revolute(full, f.parentJoint):
            return f.name
    raise MotioncError("cannot find the root (pelvis) body: no body named like a pelvis, and none hangs from the "
                       "world by a free or fixed joint (a humanoid model with two arms is needed)", model_file)


def find_arms(full: pin.Model, q: np.ndarray, root_frame: str, source: Path) -> dict[str, list[int]]:
    """Joint ids of the left and right arm chains (see the module docstring)."""
    data = full.createData()
    pin.framesForwardKinematics(full, data, q)
    oMr = data.oMf[full.getFrameId(root_frame)]

    def pos(j):  # joint origin in the root frame
        return oMr.actInv(data.oMi[j]).translation

    tips = _tips(full)
    tipset = set(tips)
    best, best_score = None, -np.inf
    for ia, a in enumerate(tips):
        for b in tips[ia + 1:]:
            pa, pb = _path(full, a), _path(full, b)
            k = 0
            while k < min(len(pa), len(pb)) and pa[k] == pb[k]:
                k += 1
            ca, cb = pa[k:], pb[k:]
            if len(ca) != len(cb) or len(ca) < MIN_ARM_JOINTS:
                continue
            if not all(_revolute(full, j) for j in ca + cb):
                continue
            if tipset & set(ca[:-1] + cb[:-1]):
                continue  # a chain does not run on past a branch (into a hand)
            sa, sb = pos(ca[0]), pos(cb[0])
            if abs(sa[1] + sb[1]) > 0.02 + 0.1 * abs(sa[1] - sb[1]) or abs(sa[1] - sb[1]) < 0.02:
                continue  # not mirrored about the root's x-z plane
            names = [w for j in ca + cb for w in words(full.names[j])]
            score = (2.0 * sum(w in ARM_WORDS for w in names) - 4.0 * sum(w in LEG_WORDS for w in names)) / len(names)
            score += 2.0 if min(sa[2], sb[2]) > 0.0 else -2.0  # arms start above the pelvis, legs below
            score += 0.5 if len(ca) == 7 else 0.0
            if score > best_score:
                best, best_score = (ca, cb), score
    if best is None:
        raise MotioncError("found no two mirrored serial chains of >= 4 revolute joints (arms); "
                           "write [arms.left] and [arms.right] in robot.toml by hand (docs/robots.md)", source)
    ca, cb = best
    if best_score < 0:
        raise MotioncError(f"the best pair of mirrored chains ('{full.names[ca[-1]]}', '{full.names[cb[-1]]}') "
                           "does not look like arms; write [arms.left] and [arms.right] by hand", source)
    return {"left": ca, "right": cb} if pos(ca[0])[1] > pos(cb[0])[1] else {"left": cb, "right": ca}


def _named_side(full: pin.Model, chain: list[int]) -> str | None:
    """'left' or 'right' when most of the chain's joint names say so, else None."""
    votes = [("left" if w & LEFT_WORDS else "right") for w in (words(full.names[j]) for j in chain)
             if bool(w & LEFT_WORDS) != bool(w & RIGHT_WORDS)]
    for side in SIDES:
        if votes.count(side) > len(chain) / 2:
            return side
    return None


def check_root_axes(full: pin.Model, q: np.ndarray, root: str, chains: dict[str, list[int]],
                    source: Path) -> tuple[str, dict[str, list[int]], list[str]]:
    """The root frame must be x forward, y left, z up. Where the joint names put the left arm at the
    root's -y (or the shoulders are not above it), a frame fixed to the root that has those axes is
    taken instead (said so); with none, a one-line error says what to add."""
    named = {s: _named_side(full, chains[s]) for s in SIDES}
    data = full.createData()
    pin.framesForwardKinematics(full, data, q)
    sh = {s: data.oMi[chains[s][0]].translation for s in SIDES}
    if set(named.values()) == set(SIDES) and named["left"] == "right":
        sh = {"left": sh["right"], "right": sh["left"]}  # the names decide which arm is the left
    lat = (sh["left"] - sh["right"]) / np.linalg.norm(sh["left"] - sh["right"])

    def fits(f: int) -> bool:
        R, p = data.oMf[f].rotation, data.oMf[f].translation
        up = (sh["left"] + sh["right"]) / 2 - p
        return R[:, 1] @ lat > 0.9 and R[:, 2] @ up > 0.7 * np.linalg.norm(up)

    rid = full.getFrameId(root)
    if fits(rid):
        return root, chains, []
    fixed = [f for f in range(full.nframes) if full.frames[f].parentJoint == full.frames[rid].parentJoint
             and full.frames[f].type in (pin.FrameType.BODY, pin.FrameType.OP_FRAME) and fits(f)]
    fixed.sort(key=lambda f: not words(full.frames[f].name) & PELVIS_WORDS)
    left = chains["left"] if named["left"] != "right" else chains["right"]
    if not fixed:
        raise MotioncError(f"the root frame '{root}' is not x forward, y left, z up (the arm named left, "
                           f"'{full.names[left[0]]}', is not at its +y, or the shoulders are not above it), and no "
                           "frame fixed to it is; add a fixed link named 'pelvis' with those axes to the model "
                           "(docs/robots.md)", source)
    new = full.frames[fixed[0]].name
    sides = {"left": left, "right": chains["right"] if left is chains["left"] else chains["left"]}
    return new, sides, [f"root frame '{root}' is not x forward, y left, z up (by the arms' names and the "
                        f"shoulders); '{new}', fixed to it, is: targets are expressed in '{new}'"]


def _elbow_index(full: pin.Model, chain: list[int], q_ref: np.ndarray, seed: int = 0) -> int:
    """The chain joint with the largest mean |d(shoulder-wrist distance)/dq| over samples in the limits."""
    rng = np.random.default_rng(seed)
    data = full.createData()
    lo, hi = full.lowerPositionLimit, full.upperPositionLimit
    idx = [full.joints[j].idx_q for j in chain]
    sens = np.zeros(len(chain))
    for _ in range(24):
        q = q_ref.copy()
        q[idx] = rng.uniform(lo[idx], hi[idx])
        for i, k in enumerate(idx):
            r = []
            for d in (-1e-4, 1e-4):
                qq = q.copy()
                qq[k] += d
                pin.forwardKinematics(full, data, qq)
                r.append(np.linalg.norm(data.oMi[chain[-1]].translation - data.oMi[chain[0]].translation))
            sens[i] += abs(r[1] - r[0]) / 2e-4
    return int(np.argmax(sens))
