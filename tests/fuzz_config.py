"""Structured fuzzing of robot configs and scene files: real files (Ruina's robot.toml, the H1-2 test
configs when ../shared is there, the sample scene) parsed, mutated value by value (another type,
NaN/inf, extremes, a wrong name, a deleted or an unknown key, a list cut or grown), written back as
TOML and loaded as motionc loads them.

    python tests/fuzz_config.py --seconds 60        # make fuzz FUZZ_SECONDS=60

An execution passes when it ends in a MotioncError naming the file, or in a successful load whose
result holds (finite positive limits, calibration and locked values inside the limits, a usable
collision setup; for scenes, the collision rows build against Ruina). Anything else - another
exception, a load over 5 s, a result that breaks those invariants - is a finding, written to
outputs/fuzz/ and counted; the exit code is 1 when there are findings.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import random
import resource
import sys
import tempfile
import time
import tomllib
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from motionc.errors import MotioncError  # noqa: E402

RUINA = ROOT / "motionc" / "robot" / "bundled" / "ruina"
SCENES = [ROOT / "mocap" / "box_lift.scene.toml"]
NAMES = ["left_elbow", "right_hand", "hip_pitch", "pelvis", "left_hand_geom", "torso_geom", "world", "default",
         "floating_base_joint", "", " ", "é", "x" * 300, "left_shoulder_pitch_link", "../x", "a/b"]
FLOATS = [0.0, -0.0, 1.0, -1.0, 0.5, 0.49999, 1e-12, -1e-12, 1e308, -1e308, 5e-324, math.nan, math.inf, -math.inf,
          3.14159, 100.0, 1e6, 2.6, -2.6]
INTS = [0, 1, -1, 2, 7, 100, 101, 1000, 10**6, 10**6 + 1, 2**31, 2**63 - 1, -(2**63)]


def _value(rng: random.Random, depth: int = 0):
    """A random TOML value: any type, with the extremes that break code."""
    k = rng.randrange(8 if depth < 2 else 5)
    if k == 0:
        return rng.choice([True, False])
    if k == 1:
        return rng.choice(INTS)
    if k == 2:
        return rng.choice(FLOATS)
    if k == 3:
        return rng.choice(NAMES)
    if k == 4:
        return rng.uniform(-10, 10)
    if k == 5:
        return [_value(rng, depth + 1) for _ in range(rng.randrange(5))]
    if k == 6:
        return [rng.choice(FLOATS) for _ in range(rng.choice([0, 1, 2, 3, 4, 7, 8]))]
    return {rng.choice(NAMES) or "k": _value(rng, depth + 1) for _ in range(rng.randrange(3))}


def _paths(node, prefix=()):
    """Every (container, key) in a TOML tree."""
    out = []
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else []
    for k, v in items:
        out.append((node, k))
        out += _paths(v, prefix + (k,))
    return out


def _similar(rng: random.Random, v):
    """A value of the same kind, nudged to an edge."""
    if isinstance(v, bool):
        return rng.choice(["no", 0, 1, "true"])
    if isinstance(v, int | float):
        return rng.choice([v * -1, v * 1e9, v + 1e-9, 0, -1e-12, math.nan, math.inf, float(v), int(v) if
                           math.isfinite(v) else 0])
    if isinstance(v, str):
        return rng.choice([v[:-1], v + "x", v.upper(), "", rng.choice(NAMES)])
    if isinstance(v, list):
        if not v:
            return [_value(rng)]
        ops = [v[:-1], v + [v[-1]], v[::-1], [v[0]] * len(v), v + [_value(rng)]]
        return rng.choice(ops)
    return _value(rng)


def mutate(data: dict, rng: random.Random) -> dict:
    d = copy.deepcopy(data)
    for _ in range(rng.randint(1, 3)):
        paths = _paths(d)
        if not paths:
            break
        node, k = rng.choice(paths)
        op = rng.randrange(8)
        if op >= 6:  # a number nudged across scales and signs: accepted values must still hold up
            nums = [(n, j) for n, j in paths if isinstance(n[j], int | float) and not isinstance(n[j], bool)]
            if nums:
                n, j = rng.choice(nums)
                n[j] = rng.choice([-1, 1]) * rng.random() * 10.0 ** rng.randint(-6, 4)
                if isinstance(data, dict) and rng.random() < 0.3:
                    n[j] = int(n[j])
        elif op == 0:
            node[k] = _value(rng)
        elif op in (1, 2):
            node[k] = _similar(rng, node[k])
        elif op == 3 and isinstance(node, dict):
            del node[k]
        elif op == 4 and isinstance(node, dict):  # an unknown key: a typo of a real one, or anything
            name = rng.choice([str(k)[:-1], str(k) + "s", rng.choice(NAMES) or "x"])
            node[name] = _value(rng) if rng.random() < 0.5 else node[k]
        elif op == 5:  # move a value elsewhere
            node2, k2 = rng.choice(paths)
            node[k] = copy.deepcopy(node2[k2])
    return d


# --- a TOML writer (tomllib reads only) ---------------------------------------------------------------

def _str(s: str) -> str:
    return json.dumps(s, ensure_ascii=False).replace("\x7f", "\\u007f")


def _scalar(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(max(min(v, 2**63 - 1), -(2**63)))
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return _str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_scalar(x) for x in v) + "]"
    return "{" + ", ".join(f"{_str(str(k))} = {_scalar(x)}" for k, x in v.items()) + "}"


def dumps(data: dict) -> str:
    """TOML text for a dict: top-level values, then one inline table per table (always valid TOML)."""
    return "".join(f"{_str(str(k))} = {_scalar(v)}\n" for k, v in data.items())


# --- targets -----------------------------------------------------------------------------------------

def robot_seeds() -> list[dict]:
    out = []
    cfgs = [RUINA / "robot.toml"]
    if os.environ.get("MOTIONC_SHARED") or (ROOT.parent / "shared").is_dir():
        os.environ.setdefault("MOTIONC_SHARED", str(ROOT.parent / "shared"))
        cfgs += sorted((ROOT / "tests" / "robots").glob("*.toml"))
    for p in cfgs:
        d = tomllib.loads(p.read_text())
        model = Path(os.path.expandvars(d["model"]))
        d["model"] = str(model if model.is_absolute() else (p.parent / model).resolve())
        if Path(d["model"]).is_file():
            out.append(d)
    return out


def scene_seeds() -> list[dict]:
    seeds = [tomllib.loads(p.read_text()) for p in SCENES]
    seeds.append({"d_safe": 0.02, "links": ["left_hand_geom", "right_forearm_geom"],
                  "obstacle": [{"name": "ball", "type": "sphere", "center": [0.4, 0.0, 0.2], "radius": 0.05},
                               {"type": "capsule", "from": [0.3, -0.3, 0.0], "to": [0.3, 0.3, 0.0], "radius": 0.02}]})
    return seeds


def check_robot(path: Path) -> None:
    """Load; a loaded robot must hold up (the oracle of 'accepted')."""
    import numpy as np

    from motionc.robot import load_robot
    from motionc.robot.collision import load_collision
    from motionc.solver.options import SolverOptions

    r = load_robot(path)
    lim = r.limits
    for a in (lim.velocity, lim.acceleration, lim.jerk):
        assert np.all(np.isfinite(a)) and np.all(a > 0), "non-positive or non-finite derivative limit accepted"
    assert np.all(lim.lower - 1e-6 <= r.q_calibration) and np.all(r.q_calibration <= lim.upper + 1e-6)
    assert np.all(np.isfinite(r.q_locked_full)), "non-finite locked value accepted"
    assert math.isfinite(r.control_rate) and r.control_rate > 0
    opts = SolverOptions.from_robot(r)
    assert opts.iterations >= 1 and opts.gain > 0 and opts.damping >= 0
    ws = r.config.workspace
    assert 0 <= ws.shrink < 0.5 and ws.samples >= 1
    if r.config.collision.pairs and r.model_file.suffix == ".xml":
        cc = load_collision(r)
        assert cc is not None and all(p[2] >= 0 and p[2] < cc.d_influence for p in cc.pairs)


_RUINA = None


def check_scene(path: Path) -> None:
    global _RUINA
    from motionc.robot import load_robot
    from motionc.robot.collision import load_collision
    from motionc.robot.scene import load_scene

    s = load_scene(path)
    assert s.obstacles and all(o.radius > 0 for o in s.obstacles) and s.d_safe >= 0
    _RUINA = _RUINA or load_robot("ruina")
    cc = load_collision(_RUINA, s)
    assert cc is not None and len(cc.pairs) >= len(s.obstacles)


def fuzz(seconds: float, seed: int = 0, out_dir: Path | None = None) -> dict[str, tuple[int, list[str]]]:
    """Split the time between robot configs and scenes; per kind (executions, findings)."""
    rng = random.Random(seed)
    kinds = {"robot": (robot_seeds(), check_robot), "scene": (scene_seeds(), check_scene)}
    result = {k: (0, []) for k in kinds}
    end = time.monotonic() + seconds
    with tempfile.TemporaryDirectory() as d:
        i = 0
        while time.monotonic() < end:
            kind = "robot" if i % 2 == 0 else "scene"
            i += 1
            pool, check = kinds[kind]
            path = Path(d) / f"fuzz_{kind}.toml"
            text = dumps(mutate(rng.choice(pool), rng))
            path.write_text(text)
            n, findings = result[kind]
            t0 = time.monotonic()
            found = None
            try:
                check(path)
            except MotioncError as exc:
                if exc.source != str(path) or not str(exc) or "\n" in str(exc):
                    found = f"error without the file: {exc}"
            except Exception:  # noqa: BLE001 - anything else is what we look for
                found = traceback.format_exc(limit=4)
            if time.monotonic() - t0 > 5.0:
                found = f"slow input: {time.monotonic() - t0:.1f} s"
            if found:
                findings.append(found)
                if out_dir is not None:
                    out_dir.mkdir(parents=True, exist_ok=True)
                    (out_dir / f"finding_{kind}_{len(findings)}.toml").write_text(text)
            result[kind] = (n + 1, findings)
    return result


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    resource.setrlimit(resource.RLIMIT_AS, (6 << 30, 6 << 30))  # a memory blow-up becomes a finding
    res = fuzz(a.seconds, a.seed, ROOT / "outputs" / "fuzz")
    total = 0
    for kind, (n, findings) in res.items():
        print(f"fuzz_config: {kind} files: {n} executions, {len(findings)} findings")
        for f in findings[:3]:
            print(f)
        total += len(findings)
    print(f"fuzz_config: {sum(n for n, _ in res.values())} executions in {a.seconds:g} s, {total} findings")
    return 1 if total else 0


if __name__ == "__main__":
    sys.exit(main())
