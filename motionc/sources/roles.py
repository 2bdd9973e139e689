"""Automatic role detection for humanoid BVH skeletons: topology, names, reference-pose geometry.

`detect_roles(clip)` returns a JointMap (name "auto") and the reasons for every choice:
1. names are split into tokens and classified with the vocabulary of `roles.toml` (data);
2. the wrists are the most proximal hand/wrist joints; the chest is where the two arm chains meet
   (their lowest common ancestor); on each chain the elbow is the first forearm/elbow joint and the
   shoulder (upper arm, not clavicle) the first upper-arm joint above it (else a "shoulder" joint,
   else the elbow's parent); twist helpers never take a role;
3. the legs are the two longest chains hanging off the root-to-chest path that split near their
   top; a hip is the first joint of its chain not co-located with the chains' meeting point; the
   pelvis is the lowest common ancestor of both hips and the chest (so a static root above the hips
   is skipped); without legs (an upper-body rig) the pelvis is the first moving joint of the spine and
   the shoulders stand in for the hips; the neck is the chest's child leading furthest from the arms;
4. the hand: the palm carrier is the deepest joint co-located with the wrist on the way to the
   fingers; the tip is a (middle) finger base, the thumb side the thumb's end (or index/pinky bases);
   without finger geometry there is no tip and keypoints.py takes the hand frame from the forearm;
5. left and right come from the body, not from the names: up from the pelvis to the chest,
   forward from the feet (toes ahead of the hips), left = up x forward, in the reference pose - the
   rest pose (all channels zero) when it is shaped like a standing body (feet below the pelvis),
   else the first frame (rigs whose bones lie along a local axis have a degenerate rest pose); the
   pelvis frame and finger geometry keep the rest pose when its spine and hip line agree with frame
   0's (seen from the pelvis). Names only decide when the feet give no forward direction.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, replace
from functools import lru_cache
from importlib.resources import files
from pathlib import Path

import numpy as np

from motionc.errors import MotioncError
from motionc.sources.bvh import Clip, forward_kinematics, rest_positions

VOCABULARY = Path(str(files("motionc.sources").joinpath("roles.toml")))  # package data
FOREARM_OF_CHAIN = 0.39  # forearm / (clavicle + upper arm + forearm), adult anthropometry


@dataclass(frozen=True)
class Vocabulary:
    left: tuple[str, ...]
    right: tuple[str, ...]
    classes: tuple[tuple[str, tuple[str, ...]], ...]  # (class, words) in match order
    namespace_fraction: float


@lru_cache(maxsize=4)
def load_vocabulary(path: str | Path = VOCABULARY) -> Vocabulary:
    try:
        d = tomllib.loads(Path(path).read_text())
        s = d["sides"]
        return Vocabulary(tuple(s["left"]), tuple(s["right"]),
                          tuple((k, tuple(v)) for k, v in d["classes"].items()),
                          float(s.get("namespace_fraction", 0.6)))
    except (OSError, KeyError, TypeError, ValueError, tomllib.TOMLDecodeError) as exc:
        raise MotioncError(f"bad role vocabulary: {exc}", path) from None


_SPLIT = re.compile(r"[^A-Za-z0-9]+|(?<=[a-z])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])|(?<=[A-Za-z])(?=[0-9])"
                    r"|(?<=[0-9])(?=[A-Za-z])")


def tokens(name: str, vocab: Vocabulary) -> list[str]:
    """Lower-case tokens of a joint name; a side prefix glued to a known word is split off."""
    words = {w for _, ws in vocab.classes for w in ws}
    out = []
    for t in _SPLIT.split(name):
        t = t.lower()
        if not t:
            continue
        for p in sorted(vocab.left + vocab.right, key=len, reverse=True):
            if t.startswith(p) and len(t) > len(p) and any(t[len(p):].startswith(w) for w in words) \
                    and t not in words:
                out.extend([p, t[len(p):]])
                break
        else:
            out.append(t)
    return out


@dataclass(frozen=True)
class NameInfo:
    side: str | None  # "left" / "right" from the name, None if it names no side
    cls: str | None  # vocabulary class of the core
    core: str  # tokens without sides and namespaces, joined


def classify_names(names: tuple[str, ...], vocab: Vocabulary) -> list[NameInfo]:
    toks = [tokens(n, vocab) for n in names]
    real = [t for n, t in zip(names, toks, strict=True) if not n.endswith(".end")]
    count: dict[str, int] = {}
    for t in real:
        for w in set(t):
            count[w] = count.get(w, 0) + 1
    noise = {w for w, c in count.items() if len(real) >= 4 and c >= vocab.namespace_fraction * len(real)}
    out = []
    for t in toks:
        side = None
        if any(w in vocab.left for w in t):
            side = "left"
        elif any(w in vocab.right for w in t):
            side = "right"
        core = "".join(w for w in t if w not in noise and w not in vocab.left + vocab.right and w != "end")
        cls = next((c for c, ws in vocab.classes if any(w in core for w in ws)), None)
        out.append(NameInfo(side, cls, core))
    return out


class _Tree:
    def __init__(self, parents: np.ndarray, offsets: np.ndarray):
        self.parents = parents
        self.seg = np.linalg.norm(offsets, axis=1)
        self.kids: list[list[int]] = [[] for _ in parents]
        for j, p in enumerate(parents):
            if p >= 0:
                self.kids[int(p)].append(j)

    def ancestors(self, j: int) -> list[int]:
        """j, its parent, ..., the root."""
        out = []
        while j >= 0:
            out.append(j)
            j = int(self.parents[j])
        return out

    def lca(self, *js: int) -> int:
        common = set(self.ancestors(js[0]))
        for j in js[1:]:
            common &= set(self.ancestors(j))
        return next(a for a in self.ancestors(js[0]) if a in common)

    def path(self, top: int, j: int) -> list[int]:
        """Joints from below `top` down to j (top excluded)."""
        a = self.ancestors(j)
        return a[: a.index(top)][::-1]

    def subtree(self, j: int) -> list[int]:
        out, stack = [], [j]
        while stack:
            k = stack.pop()
            out.append(k)
            stack.extend(self.kids[k])
        return out

    def length(self, top: int, j: int) -> float:
        return float(sum(self.seg[k] for k in self.path(top, j)))


def _missing(clip: Clip, roles: list[str], why: str):
    raise MotioncError(f"not a humanoid skeleton: missing roles {', '.join(roles)} ({why}); pass --joint-map FILE",
                       clip.path)


def _rotates(clip: Clip, j: int) -> bool:
    """Whether joint j's rotation channels move during the clip (a static root does not)."""
    sk = clip.skeleton
    cols = [sk.channel_start[j] + k for k, c in enumerate(sk.channels[j]) if c.endswith("rotation")]
    return bool(cols) and clip.n_frames > 0 and bool(np.ptp(clip.motion[:, cols], axis=0).max() > 1e-9)


def detect_roles(clip: Clip, vocab: Vocabulary | None = None):
    """Roles of a humanoid BVH skeleton -> (joints: role -> joint name, reference frame of the anatomical
    frames and of finger-less hands (None: the rest pose), reasons). MotioncError names missing roles."""
    vocab = vocab or load_vocabulary()
    sk = clip.skeleton
    names = sk.names
    info = classify_names(names, vocab)
    tree = _Tree(sk.parents, sk.offsets)
    why: list[str] = []
    real = [j for j, n in enumerate(names) if not (n.endswith(".end") and not sk.channels[j])]

    # 1. wrists: the most proximal hand/wrist joints
    hands = [j for j in real if info[j].cls == "hand"]
    wrists = [j for j in hands if not any(a in hands for a in tree.ancestors(j)[1:])]
    if len(wrists) > 2:  # more than two: keep the two whose arm chains are the longest
        wrists = sorted(wrists, key=lambda w: -tree.length(0, w))[:2]
    if len(wrists) < 2:
        _missing(clip, ["left_wrist", "right_wrist"] if not wrists else ["a second wrist"],
                 f"no two arm chains ending in hand/wrist joints; found {[names[w] for w in wrists] or 'none'}")
    chest = tree.lca(*wrists)
    if chest in wrists:
        _missing(clip, ["a second wrist"], f"{names[wrists[0]]} and {names[wrists[1]]} are on one chain")
    arms = {}
    for w in wrists:
        chain = tree.path(chest, w)
        elbows = [j for j in chain[:-1] if info[j].cls == "forearm"]
        if elbows:
            e = elbows[0]
        else:  # no name says elbow: the chain joint at a forearm's length from the wrist
            cand = [j for j in chain[:-1] if info[j].cls not in ("twist", "clavicle") and tree.seg[j] > 0]
            reach = tree.length(chest, w)
            if len(cand) < 2 or reach <= 0:
                _missing(clip, [f"elbow of {names[w]}"], "no forearm/elbow joint between the chest and the wrist")
            d = {j: tree.length(j, w) for j in cand}
            e = min(cand[1:], key=lambda j: abs(d[j] - FOREARM_OF_CHAIN * reach))
            why.append(f"elbow of {names[w]}: no forearm/elbow name, the chain joint {names[e]} at a forearm's "
                       "length from the wrist")
        above = chain[: chain.index(e)]
        cands = [j for j in above if info[j].cls == "upper_arm"]
        if cands:
            s, how = cands[0], "the first upper-arm joint above the elbow"
        elif [j for j in above if info[j].cls == "shoulder"]:
            s, how = [j for j in above if info[j].cls == "shoulder"][-1], \
                "a 'shoulder' joint (no upper-arm joint above the elbow)"
        else:
            up = [j for j in above if info[j].cls not in ("twist", "clavicle") and tree.seg[e] > 0]
            if not up:
                _missing(clip, [f"shoulder of {names[w]}"], "no joint above the elbow on the arm chain")
            s, how = up[-1], "the elbow's parent on the arm chain"
        arms[w] = (s, e, how)
        why.append(f"arm chain {names[chest]} -> {names[w]}: shoulder {names[s]} ({how}), elbow {names[e]}, "
                   f"wrist {names[w]}")

    # 2. legs: the two longest chains off the root-to-chest path that split near their top
    spine = set(tree.ancestors(chest))
    in_chest = set(tree.subtree(chest))
    leaves = [j for j in range(len(names)) if not tree.kids[j] and j not in in_chest]

    def attach(j):
        return next(a for a in tree.ancestors(j) if a in spine)

    lens = {j: tree.length(attach(j), j) for j in leaves}
    arm_len = float(np.mean([tree.length(arms[w][0], w) for w in wrists]))
    legs = []
    for j in sorted(leaves, key=lambda k: -lens[k]):
        if not legs:
            legs.append(j)
        elif tree.length(tree.lca(legs[0], j), legs[0]) >= 0.6 * lens[legs[0]]:
            legs.append(j)
            break
    rest = rest_positions(sk)
    hips: dict[int, int] = {}
    if len(legs) < 2 or min(lens[j] for j in legs) < 0.5 * arm_len:  # an upper-body rig, or no humanoid
        legs = []
        moving = [j for j in tree.ancestors(chest)[::-1] if _rotates(clip, j)]
        if not moving:
            _missing(clip, ["left_hip", "right_hip"], "no two leg chains below the arms, and no moving spine")
        pelvis = moving[0]
        leg_len = arm_len
        why.append(f"no legs (an upper-body rig): pelvis {names[pelvis]} (the first moving joint of the spine), "
                   "its frame's left direction from the shoulders")
    else:
        meet = tree.lca(*legs)
        leg_len = float(np.mean([lens[j] for j in legs]))
        for f in legs:
            chain = [j for j in tree.path(meet, f) if info[j].cls != "twist"] or tree.path(meet, f)
            hips[f] = next((j for j in chain if np.linalg.norm(rest[j] - rest[meet]) > 0.02 * leg_len), chain[0])
        pelvis = tree.lca(*hips.values(), chest)
        why.append(f"legs {', '.join(names[h] for h in hips.values())} (longest chains below the arms); "
                   f"pelvis {names[pelvis]} (where legs and spine meet)")
    side_kids = [k for k in tree.kids[chest] if not any(w in tree.subtree(k) for w in wrists)]
    neck = max(side_kids, key=lambda k: tree.seg[k] + max(tree.length(k, x) for x in tree.subtree(k))) \
        if side_kids else chest
    why.append(f"neck {names[neck]} ({'the chest child leading furthest from the arms' if side_kids else 'the chest'})")

    # 3. reference pose and sides
    shoulders = [arms[w][0] for w in wrists]

    def body_shaped(X):
        """Feet below the pelvis; without legs, shoulders apart across the spine."""
        up = X[neck] - X[pelvis]
        n = np.linalg.norm(up)
        if legs:
            return n > 0 and all(np.dot(X[f] - X[pelvis], up / n) < -0.3 * leg_len for f in legs)
        across = X[shoulders[0]] - X[shoulders[1]]
        return n > 0 and np.linalg.norm(np.cross(across, up / n)) > 0.7 * np.linalg.norm(across) > 0.1 * arm_len

    reference = hand_reference = None
    X = rest
    if not body_shaped(rest):
        if clip.n_frames == 0:
            raise MotioncError("rest pose is not shaped like a body and the clip has no frames", clip.path)
        hand_reference = 0
        lr = list(hips.values()) or shoulders
        g0 = forward_kinematics(replace(clip, motion=clip.motion[:1]), 1.0,
                                joints=[*legs, *wrists, *lr, neck, pelvis])
        X, R0 = g0.p_joint[:, 0], g0.R_joint[pelvis, 0]

        def agree(a, b):  # rest-pose direction a and frame-0 direction b (world), in the pelvis frame
            a, b = a, R0.T @ b
            return float(np.dot(a, b)) > np.cos(np.radians(30)) * np.linalg.norm(a) * np.linalg.norm(b) > 0

        if not (agree(rest[neck] - rest[pelvis], X[neck] - X[pelvis]) and agree(rest[lr[0]] - rest[lr[1]],
                                                                                    X[lr[0]] - X[lr[1]])):
            reference = 0
        why.append("rest pose is not shaped like a body (feet not below the pelvis, or shoulders not apart): "
                   "left/right and finger-less hands from frame 0; pelvis frame and finger geometry from "
                   + ("the rest pose (its spine and hip line agree with frame 0's within 30 degrees)"
                      if reference is None else "frame 0 (the rest pose's spine or hip line does not agree)"))
    up = X[neck] - X[pelvis]
    up = up / max(np.linalg.norm(up), 1e-12)
    fwd = np.mean([(X[f] - X[h]) - np.dot(X[f] - X[h], up) * up for f, h in hips.items()], axis=0) if hips \
        else np.zeros(3)
    limbs = {"arm": shoulders, "leg": list(hips.values())} if hips else {"arm": shoulders}
    name_side = {}
    for kind, (a, b) in limbs.items():
        group = {a: [x for x in tree.subtree(a)], b: [x for x in tree.subtree(b)]}
        votes = {k: [info[x].side for x in v if info[x].side] for k, v in group.items()}
        name_side[kind] = {k: max(set(v), key=v.count) if v else None for k, v in votes.items()}
    sides: dict[str, dict[int, str]] = {}
    if np.linalg.norm(fwd) > 0.05 * leg_len:
        left = np.cross(up, fwd / np.linalg.norm(fwd))
        for kind, (a, b) in limbs.items():
            la = "left" if np.dot(X[a] - X[b], left) > 0 else "right"
            sides[kind] = {a: la, b: "right" if la == "left" else "left"}
            if any(name_side[kind][k] not in (None, sides[kind][k]) for k in (a, b)):
                why.append(f"{kind}s: the names say the opposite side of the body's geometry; geometry wins")
        why.append("left/right from the body: up pelvis -> neck, forward from the feet, left = up x forward")
    else:
        for kind, (a, b) in limbs.items():
            na, nb = name_side[kind][a], name_side[kind][b]
            if na is None or nb is None or na == nb:
                raise MotioncError(f"cannot tell left from right: the feet give no forward direction and the "
                                   f"names of {names[a]}, {names[b]} no side; pass --joint-map FILE", clip.path)
            sides[kind] = {a: na, b: nb}
        why.append("left/right from the names (the feet give no forward direction)")

    joints = {"pelvis": names[pelvis], "neck": names[neck]}
    for h in hips.values():
        joints[f"{sides['leg'][h]}_hip"] = names[h]
    if not hips:  # the pelvis frame's left direction from the shoulders
        joints.update({f"{sides['arm'][a]}_hip": names[a] for a in shoulders})
    for w in wrists:
        s, e, _ = arms[w]
        side = sides["arm"][s]
        joints.update({f"{side}_shoulder": names[s], f"{side}_elbow": names[e], f"{side}_wrist": names[w]})
        joints.update({f"{side}_{k}": names[v] for k, v in _hand_points(tree, info, rest, w, e).items()})
        if f"{side}_hand_tip" not in joints:
            why.append(f"{side} hand: no finger geometry; hand frame from the forearm direction and the "
                       "body's forward direction (keypoints.py)")
    return joints, reference, hand_reference, why


def _hand_points(tree: _Tree, info: list[NameInfo], rest: np.ndarray, w: int, e: int) -> dict[str, int]:
    """Palm carrier, tip, thumb-side (and little-finger-side) points of the hand below wrist w."""
    fore = max(np.linalg.norm(rest[w] - rest[e]), 1e-12)
    near = lambda j: np.linalg.norm(rest[j] - rest[w]) < 0.02 * fore  # noqa: E731
    leaves = [j for j in tree.subtree(w) if not tree.kids[j] and j != w]
    thumb = [f for f in leaves if any(info[k].core.find("thumb") >= 0 for k in tree.path(w, f))]
    bases = []
    for f in leaves:
        if f in thumb:
            continue
        b = next((k for k in tree.path(w, f) if not near(k) and info[k].cls != "twist"), None)
        if b is not None and b not in bases and not any(info[k].cls == "twist" for k in tree.path(w, b)):
            bases.append(b)
    if not bases:
        return {"hand": w}
    named = lambda word: [b for b in bases if word in info[b].core]  # noqa: E731
    along = (rest[w] - rest[e]) / fore
    cos = {b: float(np.dot(rest[b] - rest[w], along) / np.linalg.norm(rest[b] - rest[w])) for b in bases}
    if named("middle") or named("mid"):
        tip = (named("middle") or named("mid"))[0]
    else:  # the finger base most in line with the forearm
        tip = max(bases, key=cos.get)
    if not thumb and len(bases) > 1:  # no thumb by name: the finger that points furthest off the forearm
        b = min(bases, key=cos.get)
        if b != tip and cos[b] < cos[tip] - 0.1:
            thumb = [f for f in leaves if b in tree.ancestors(f)]
            bases.remove(b)
    path = tree.path(w, tip)
    hand = ([w] + [k for k in path[:-1] if near(k)])[-1]
    out = {"hand": hand, "hand_tip": tip}
    index, pinky = named("index"), named("pinky") or named("little")
    if index and pinky:
        out.update(hand_radial=index[0], hand_ulnar=pinky[0])
    elif thumb:
        out["hand_radial"] = max(thumb, key=lambda f: tree.length(w, f))
    return out
