"""Joint force limits (N m for hinges, N for slides) from whatever the robot's files state.

Sources, combined per joint by taking the tightest bound of each sign:
- MJCF actuator `forcerange` (with `forcelimited`), times the joint transmission's gear;
- MJCF joint `actuatorfrcrange` (with `actuatorfrclimited`);
- URDF `<limit effort=...>` (symmetric);
- the robot config: `[limits.<joint>] effort` or `[limits.default] effort` (symmetric).
A joint none of them limits gets (-inf, inf); `sources` names what was found, per joint. What MuJoCo
compiles from an MJCF is cached (keyed by the bytes of the file and its includes), so a compile
loads no MuJoCo for them once the robot has been seen.

`robot_dynamics`: Pinocchio's RNEA over many samples in one C call (runtime/motionc_rnea.c, for trees
of 1-DoF revolute/prismatic joints, checked against `pin.rnea` on the model when it is set up; 1.5x
Pinocchio's `rneaInParallel` on one thread, 2x `pin.rnea` per sample), else `rneaInParallel`.
`Dynamics.split` gives the forces and gravity's part of them from one such pass (the time
parametrisation's `tau(x) = g + b x + c x^2`, with the damping `b` known analytically).
"""

from __future__ import annotations

import hashlib
import json
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MJCF_CACHE_VERSION = "2"  # bump when _mjcf reads something else


@dataclass(frozen=True)
class EffortLimits:
    lower: np.ndarray  # (n,) most negative force the joint can get
    upper: np.ndarray  # (n,)
    sources: list[list[str]]  # per joint: "actuator forcerange", "joint actuatorfrcrange", "URDF effort", "config"

    @property
    def limited(self) -> np.ndarray:
        return np.isfinite(self.lower) & np.isfinite(self.upper)


def _mjcf(model_file: Path, names: list[str], lo, hi, src, cmd_lo, cmd_hi) -> None:
    """Force ranges (lo, hi, src) and the position range the joint's position servos can be commanded
    to (cmd_lo, cmd_hi: `ctrlrange` / gear of a ctrllimited actuator with an affine position bias)."""
    import mujoco as mj

    m = mj.MjModel.from_xml_path(str(model_file))
    for i, n in enumerate(names):
        j = mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, n)
        if j < 0:
            continue
        for a in range(m.nu):
            if (m.actuator_trntype[a] == mj.mjtTrn.mjTRN_JOINT and m.actuator_trnid[a][0] == j
                    and m.actuator_ctrllimited[a] and m.actuator_biastype[a] == mj.mjtBias.mjBIAS_AFFINE
                    and m.actuator_biasprm[a][1] < 0 and m.actuator_gear[a][0] != 0):
                r = np.sort(np.array(m.actuator_ctrlrange[a]) / float(m.actuator_gear[a][0]))
                cmd_lo[i], cmd_hi[i] = max(cmd_lo[i], r[0]), min(cmd_hi[i], r[1])
        if m.jnt_actfrclimited[j]:
            lo[i], hi[i] = max(lo[i], m.jnt_actfrcrange[j][0]), min(hi[i], m.jnt_actfrcrange[j][1])
            src[i].append("joint actuatorfrcrange")
        for a in range(m.nu):
            if m.actuator_trntype[a] != mj.mjtTrn.mjTRN_JOINT or m.actuator_trnid[a][0] != j:
                continue
            if m.actuator_forcelimited[a]:
                g = float(m.actuator_gear[a][0])
                r = np.sort(np.array(m.actuator_forcerange[a]) * g)
                lo[i], hi[i] = max(lo[i], r[0]), min(hi[i], r[1])
                src[i].append("actuator forcerange")


def _mjcf_files(model_file: Path) -> list[Path]:
    """The MJCF file and the files its <include>s name (recursively; relative to the model's folder,
    as MuJoCo resolves them); missing ones are left to MuJoCo to report."""
    seen, todo = [], [model_file]
    while todo:
        f = todo.pop()
        if f in seen or not f.is_file():
            continue
        seen.append(f)
        try:
            root = ET.parse(f).getroot()
        except ET.ParseError:
            continue  # MuJoCo says what is wrong
        todo += [model_file.parent / e.get("file") for e in root.iter("include") if e.get("file")]
    return seen


def _read_entry(entry: Path, n: int):
    """(lower, upper, sources, cmd_lower, cmd_upper) of a cache entry for n joints, or None (missing or
    not one)."""
    try:
        d = json.loads(entry.read_text())
        lo, hi, src = np.asarray(d["lower"], dtype=float), np.asarray(d["upper"], dtype=float), d["sources"]
        clo, chi = np.asarray(d["cmd_lower"], dtype=float), np.asarray(d["cmd_upper"], dtype=float)
    except (OSError, ValueError, KeyError, TypeError):
        return None
    ok = (lo.shape == hi.shape == clo.shape == chi.shape == (n,) and isinstance(src, list) and len(src) == n
          and all(isinstance(x, list) and all(isinstance(y, str) for y in x) for x in src))
    return (lo, hi, src, clo, chi) if ok else None


def _mjcf_read(model_file: Path, names: list[str]):
    """`_mjcf` through the user cache: MuJoCo (0.2-0.4 s to import and compile a model) runs only the
    first time a model file (with its includes) and joint list are seen. Without a usable cache
    folder, MuJoCo every time."""
    from motionc.cache import atomic_write_bytes, cache_dir
    from motionc.errors import MotioncError

    h = hashlib.sha256(f"{MJCF_CACHE_VERSION}|{'|'.join(names)}".encode())
    for f in _mjcf_files(model_file):
        h.update(hashlib.sha256(f.read_bytes()).digest())
    try:
        entry = cache_dir("effort") / f"{h.hexdigest()[:32]}.json"
    except MotioncError:
        entry = None
    got = _read_entry(entry, len(names)) if entry is not None else None
    if got is None:
        n = len(names)
        got = (np.full(n, -np.inf), np.full(n, np.inf), [[] for _ in range(n)], np.full(n, -np.inf),
               np.full(n, np.inf))
        _mjcf(model_file, names, *got)
        if entry is not None:
            try:
                atomic_write_bytes(entry, json.dumps({"lower": got[0].tolist(), "upper": got[1].tolist(),
                                                      "sources": got[2], "cmd_lower": got[3].tolist(),
                                                      "cmd_upper": got[4].tolist()}).encode())
            except OSError:
                pass  # a read-only cache only costs the next run the same work
    return got


def _mjcf_cached(model_file: Path, names: list[str], lo, hi, src) -> None:
    got = _mjcf_read(model_file, names)
    lo[:], hi[:] = np.maximum(lo, got[0]), np.minimum(hi, got[1])
    for i, x in enumerate(got[2]):
        src[i] += x


def command_limits(model_file: Path, joint_names) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) (n,) rad or m: the positions the joints' position servos can be commanded to (an
    MJCF position actuator's `ctrlrange` over its gear); (-inf, inf) where none bounds a joint or the
    model is a URDF. A trajectory beyond them cannot be followed whatever the joint's `range` says."""
    names = [str(n) for n in joint_names]
    if Path(model_file).suffix.lower() != ".xml":
        return np.full(len(names), -np.inf), np.full(len(names), np.inf)
    got = _mjcf_read(Path(model_file), names)
    return got[3].copy(), got[4].copy()


def _urdf(model_file: Path, names: list[str], lo, hi, src) -> None:
    root = ET.parse(model_file).getroot()
    eff = {}
    for j in root.iter("joint"):
        lim = j.find("limit")
        if lim is not None and lim.get("effort") is not None and float(lim.get("effort")) > 0:
            eff[j.get("name")] = float(lim.get("effort"))
    for i, n in enumerate(names):
        if n in eff:
            lo[i], hi[i] = max(lo[i], -eff[n]), min(hi[i], eff[n])
            src[i].append("URDF effort")


def effort_limits(model_file: Path, joint_names, config=None) -> EffortLimits:
    """The force limits of `joint_names` from the model file (MJCF or URDF) and the robot config
    (`motionc.robot.config.RobotConfig`: `[limits.<joint>] effort`, else `[limits.default] effort`)."""
    names = [str(n) for n in joint_names]
    n = len(names)
    lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
    src: list[list[str]] = [[] for _ in range(n)]
    if Path(model_file).suffix.lower() == ".xml":
        _mjcf_cached(Path(model_file), names, lo, hi, src)
    else:
        _urdf(Path(model_file), names, lo, hi, src)
    lim = config.limits if config is not None else {}
    for i, j in enumerate(names):
        e = next((x.effort for x in (lim.get(j), lim.get("default")) if x is not None and x.effort is not None),
                 None)
        if e is not None:
            lo[i], hi[i] = max(lo[i], -float(e)), min(hi[i], float(e))
            src[i].append("config")
    return EffortLimits(lo, hi, src)


@dataclass(frozen=True)
class Dynamics:
    """Inverse dynamics of the robot's driven joints (locked joints and base held as `Robot` locks
    them) and their force limits: what the time parametrisation keeps within and `/tau` reports."""

    limits: EffortLimits
    inverse: object  # (q, qd, qdd) each (M, n) -> (M, n) joint forces, N m
    damping: np.ndarray | None = None  # (n,) viscous damping in `inverse`, N m s/rad (None: not known)
    with_gravity: object = None  # (q, qd, qdd) -> (inverse, gravity) in one pass; None: two calls

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """(M, n) forces holding q at rest."""
        z = np.zeros_like(q)
        return self.inverse(q, z, z)

    def split(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(g, b, c), each (M, n) N m, with `inverse(q, x qd, x^2 qdd) = g + b x + c x^2` for every x:
        g gravity, b = damping * qd (viscous, the only part linear in the velocity scale), c the
        rest (inertia, armature, Coriolis and centrifugal: quadratic). Exact; one RNEA pass with the C
        evaluator, two otherwise (three when the damping is not known: b from the forces at x = 1/2)."""
        q, qd, qdd = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, qd, qdd))
        if self.with_gravity is not None:
            tau, g = self.with_gravity(q, qd, qdd)
        else:
            tau, g = self.inverse(q, qd, qdd), self.gravity(q)
        if self.damping is not None:
            b = qd * self.damping
        else:  # tau(1/2) - g = b / 2 + c / 4
            b = 4 * (self.inverse(q, qd / 2, qdd / 4) - g) - (tau - g)
        return g, b, tau - g - b


def _tree(model) -> dict | None:
    """The arrays of runtime/motionc_rnea.c for a Pinocchio model whose joints are all 1-DoF
    revolute or prismatic (motion subspace a unit angular or linear axis); None otherwise."""
    b = {k: [] for k in ("parent", "R0", "p0", "kind", "axis", "mass", "com", "inertia", "iv")}
    for i in range(1, model.njoints):
        j = model.joints[i]
        if j.nq != 1 or j.nv != 1:
            return None
        jd = j.createData()
        j.calc(jd, np.zeros(1))
        S = np.asarray(jd.S, dtype=float).ravel()
        kind = 0 if np.allclose(S[:3], 0.0) else 1 if np.allclose(S[3:], 0.0) else -1
        axis = S[3:] if kind == 0 else S[:3]
        if kind < 0 or abs(np.linalg.norm(axis) - 1.0) > 1e-12:
            return None
        X, inert = model.jointPlacements[i], model.inertias[i]
        b["parent"].append(model.parents[i] - 1)
        b["R0"].append(X.rotation.ravel())
        b["p0"].append(X.translation)
        b["kind"].append(kind)
        b["axis"].append(axis)
        b["mass"].append(inert.mass)
        b["com"].append(inert.lever)
        b["inertia"].append(np.asarray(inert.inertia).ravel())
        b["iv"].append(j.idx_v)
    ints = ("parent", "kind", "iv")
    return {k: np.ascontiguousarray(v, dtype=np.int64 if k in ints else float) for k, v in b.items()}


def _rnea_params(model) -> dict | None:
    """What runtime/motionc_rnea.c needs of a Pinocchio model (`_tree`, gravity, armature) plus its
    joint damping and friction, as float64/int64 arrays; None where the C evaluator does not apply."""
    tree = _tree(model) if model.nq == model.nv and model.njoints > 1 else None
    if tree is None:
        return None
    return {**tree, "gravity": np.ascontiguousarray(model.gravity.linear, dtype=float),
            "armature": np.asarray(model.armature, dtype=float).copy(),
            "damping": np.asarray(model.damping, dtype=float).copy(),
            "friction": np.asarray(model.friction, dtype=float).copy()}


def _rnea_from(p: dict):
    """(Q, Qd, Qdd) -> RNEA forces (M, nv) by runtime/motionc_rnea.c on `_rnea_params`, or None (no
    C compiler, a build failure)."""
    import ctypes

    try:
        from motionc.native import build_helper

        lib = ctypes.CDLL(str(build_helper("motionc_rnea")))
    except Exception:  # no compiler, or a build failure: pin.rnea per sample
        return None
    f = lib.motionc_rnea
    f.restype = None
    f.argtypes = [ctypes.c_long] * 3 + [ctypes.c_void_p] * 16
    tree = {k: p[k] for k in _TREE_KEYS}
    nb, nv = len(tree["kind"]), len(p["armature"])
    g, arm = p["gravity"], p["armature"]
    work = np.empty(nb * 42)

    def rnea(Q, Qd, Qdd, gravity: bool = False):
        """RNEA forces (M, nv); with `gravity`, (forces, gravity forces) from the same pass."""
        ptrs = [tree[k].ctypes.data for k in _TREE_KEYS]  # `tree` is kept alive by this closure
        Q, Qd, Qdd = (np.ascontiguousarray(x, dtype=float) for x in (Q, Qd, Qdd))
        out = np.empty_like(Q)
        grav = np.empty_like(Q) if gravity else None
        f(len(Q), nb, nv, *ptrs, g.ctypes.data, Q.ctypes.data, Qd.ctypes.data, Qdd.ctypes.data,
          out.ctypes.data, grav.ctypes.data if gravity else None, work.ctypes.data)
        out += arm * Qdd
        return (out, grav) if gravity else out

    return rnea


_TREE_KEYS = ("parent", "R0", "p0", "kind", "axis", "mass", "com", "inertia", "iv")


def _c_rnea(model):
    """(Q, Qd, Qdd) -> RNEA forces (M, nv) by runtime/motionc_rnea.c, or None (a joint it does not
    model, no C compiler, a build failure, or results that disagree with `pin.rnea`)."""
    p = _rnea_params(model)
    rnea = None if p is None else _rnea_from(p)
    return rnea if rnea is not None and _agrees_with_pinocchio(model, rnea) else None


def _agrees_with_pinocchio(model, rnea) -> bool:
    """The C evaluator's forces (and gravity forces) equal `pin.rnea`'s at random states (to 1e-9)."""
    import pinocchio as pin

    nv = model.nv
    rng = np.random.default_rng(0)
    X = [rng.uniform(-2.0, 2.0, (3, nv)) for _ in range(3)]
    data = model.createData()
    ref = np.array([pin.rnea(model, data, *(x[i] for x in X)) for i in range(3)])
    gref = np.array([pin.rnea(model, data, X[0][i], np.zeros(nv), np.zeros(nv)) for i in range(3)])
    got, grav = rnea(*X, gravity=True)
    return all(np.allclose(a, b, rtol=1e-9, atol=1e-9) for a, b in ((rnea(*X), ref), (got, ref), (grav, gref)))


def robot_dynamics(robot, native: bool = True) -> Dynamics:
    """Pinocchio RNEA on the reduced model (armature included), plus the model's viscous joint damping
    (`damping * qd`, a force the actuator must overcome); Coulomb friction is not in `inverse`: where it is
    a large share of a limit, the limit is lowered for it (`planning_limits`). `native`:
    the C evaluator where it applies (`_c_rnea`; its parameters cached per robot once it agreed with
    Pinocchio, so no Pinocchio is loaded for a robot seen before), else Pinocchio's batch (or
    per-sample) RNEA."""
    from motionc.robot import robot_cache

    p, entry = robot_cache.read_dynamics(robot, (*_TREE_KEYS, "gravity", "armature", "damping", "friction"),
                                         _TREE_KEYS) if native else (None, None)
    fast = _rnea_from(p) if p is not None else None
    if fast is not None:
        damping, friction = p["damping"], p["friction"]
        pool = model = data = None
    else:
        import pinocchio as pin

        model = robot.model
        data = model.createData()
        damping = np.asarray(model.damping, dtype=float).copy()
        friction = np.asarray(model.friction, dtype=float)
        p = _rnea_params(model) if native else None
        fast = None if p is None else _rnea_from(p)
        if fast is not None and not _agrees_with_pinocchio(model, fast):
            fast = None
        if fast is not None:
            robot_cache.write_dynamics(entry, p)
        # otherwise batches go to Pinocchio's own loop (one thread: a corpus runs one process per core),
        # bit for bit pin.rnea without a Python call per sample
        pool = pin.ModelPool(model, 1) if fast is None and hasattr(pin, "rneaInParallel") else None

    def inverse(Q, Qd, Qdd):
        Q, Qd, Qdd = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (Q, Qd, Qdd))
        if fast is not None:
            out = fast(Q, Qd, Qdd)
            out += damping * Qd
            return out
        import pinocchio as pin

        if pool is not None and len(Q) > 1:
            tau = np.empty((model.nv, len(Q)), order="F")
            pin.rneaInParallel(1, pool, *(np.asfortranarray(x.T) for x in (Q, Qd, Qdd)), tau)
            out = tau.T
        else:
            out = np.empty_like(Q)
            for i in range(len(Q)):
                out[i] = pin.rnea(model, data, Q[i], Qd[i], Qdd[i])
        return out + damping * Qd

    def with_gravity(Q, Qd, Qdd):
        Q, Qd, Qdd = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (Q, Qd, Qdd))
        out, g = fast(Q, Qd, Qdd, gravity=True)
        out += damping * Qd
        return out, g

    return Dynamics(planning_limits(effort_limits(robot.model_file, robot.joint_names, robot.config), friction),
                    inverse, damping, with_gravity if fast is not None else None)


FRICTION_SHARE = 0.05  # of a limit, dry friction the timing's reserve covers (half of smooth's 10 %)


def planning_limits(lim: EffortLimits, friction: np.ndarray, share: float = FRICTION_SHARE) -> EffortLimits:
    """The effort limits the timing plans within, N m: where a joint's dry (Coulomb) friction (MuJoCo's
    `frictionloss`, URDF `friction`; a moving joint needs |inverse| + friction) exceeds `share` of its
    limit, the limit is lowered to (limit - friction) / (1 - share), so that friction takes no more of
    the timing's reserve than a friction of `share` would; otherwise unchanged. Never below zero."""
    f = np.maximum(np.nan_to_num(friction, nan=0.0), 0.0)
    lo = np.where(np.isfinite(lim.lower), np.maximum(lim.lower, np.minimum((lim.lower + f) / (1 - share), 0.0)),
                  lim.lower)
    hi = np.where(np.isfinite(lim.upper), np.minimum(lim.upper, np.maximum((lim.upper - f) / (1 - share), 0.0)),
                  lim.upper)
    if np.array_equal(lo, lim.lower) and np.array_equal(hi, lim.upper):
        return lim
    src = [s + ["less friction"] if (a != b or c != d) else s
           for s, a, b, c, d in zip(lim.sources, lo, lim.lower, hi, lim.upper, strict=True)]
    return EffortLimits(lo, hi, src)
