"""motionc.robot.robot_cache: a robot seen before loads, and sets up its dynamics, without Pinocchio,
to exactly what the model gives."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from motionc.errors import MotioncError
from motionc.robot import load_robot
from motionc.robot.effort import robot_dynamics

ROOT = Path(__file__).resolve().parent.parent
FIELDS = ("name", "config_file", "model_file", "root_frame", "arms", "locked", "joint_names", "control_rate",
          "cache_key")


def _same(a, b):
    for f in FIELDS:
        assert getattr(a, f) == getattr(b, f), f
    for f in ("q_locked_full", "q_calibration"):
        x, y = getattr(a, f), getattr(b, f)
        assert x.dtype == y.dtype and np.array_equal(x, y), f
    for f in ("lower", "upper", "velocity", "acceleration", "jerk"):
        assert np.array_equal(getattr(a.limits, f), getattr(b.limits, f)), f
    assert a.nq == b.nq == a.model.nq


def test_warm_load_equals_the_model(tmp_path, monkeypatch):
    monkeypatch.setenv("MOTIONC_CACHE", str(tmp_path))
    cold = load_robot("ruina")
    assert cold.models._built is not None  # built from the model, and cached
    entries = list((tmp_path / "robot").glob("*.json"))
    assert len(entries) == 1
    warm = load_robot("ruina")
    assert warm.models._built is None  # from the cache: no model loaded yet
    _same(cold, warm)
    # the lazily built models are the model's (limits narrowed to the servo ranges, as at a cold load)
    for m, n in ((warm.model, cold.model), (warm.full_model, cold.full_model)):
        assert m.nq == n.nq and list(m.names) == list(n.names)
        assert np.array_equal(m.lowerPositionLimit, n.lowerPositionLimit)
        assert np.array_equal(m.upperPositionLimit, n.upperPositionLimit)
    assert np.array_equal(warm.model.lowerPositionLimit, warm.limits.lower)


def test_dynamics_from_the_cache_equal_pinocchios_set_up(tmp_path, monkeypatch):
    monkeypatch.setenv("MOTIONC_CACHE", str(tmp_path))
    cold = robot_dynamics(load_robot("ruina"))  # from the model, checked against pin.rnea, cached
    assert len(list((tmp_path / "dynamics").glob("*.npz"))) == 1
    r = load_robot("ruina")
    warm = robot_dynamics(r)
    assert r.models._built is None  # the cached parameters sufficed: no model was built
    rng = np.random.default_rng(3)
    X = [rng.uniform(-2, 2, (50, r.nq)) for _ in range(3)]
    assert np.array_equal(warm.inverse(*X), cold.inverse(*X))
    for a, b in zip(warm.with_gravity(*X), cold.with_gravity(*X), strict=True):
        assert np.array_equal(a, b)
    assert np.array_equal(warm.damping, cold.damping)
    assert np.array_equal(warm.limits.lower, cold.limits.lower) and np.array_equal(warm.limits.upper,
                                                                                   cold.limits.upper)
    slow = robot_dynamics(r, native=False)  # Pinocchio's own RNEA: the reference
    assert np.allclose(warm.inverse(*X), slow.inverse(*X), rtol=1e-9, atol=1e-9)


def test_warm_load_imports_no_pinocchio(tmp_path):
    env = {**os.environ, "MOTIONC_CACHE": str(tmp_path), "PYTHONPATH": str(ROOT)}
    code = ("import sys; import numpy as np; from motionc.robot import load_robot; "
            "from motionc.robot.effort import robot_dynamics; r = load_robot('ruina'); d = robot_dynamics(r); "
            "z = np.zeros((2, r.nq)); d.inverse(z, z, z); print('pinocchio' in sys.modules)")
    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True,
                           cwd=ROOT).stdout.strip() for _ in range(2)]
    assert runs == ["True", "False"]  # the first run loads the model (and fills the cache); the second not


def test_corrupt_entries_are_rebuilt(tmp_path, monkeypatch):
    monkeypatch.setenv("MOTIONC_CACHE", str(tmp_path))
    ref = load_robot("ruina")
    robot_dynamics(ref)
    (entry,) = (tmp_path / "robot").glob("*.json")
    (dyn,) = (tmp_path / "dynamics").glob("*.npz")
    good = entry.read_text()
    flipped = good.replace(repr(float(ref.limits.upper[0])), repr(float(ref.limits.upper[0]) + 0.5), 1)
    assert flipped != good
    for bad in (b"", b"{not json", b'{"joint_names": [], "locked": {}}', flipped.encode()):
        entry.write_bytes(bad)
        r = load_robot("ruina")
        assert r.models._built is not None  # not usable: the model again
        _same(ref, r)
    z = np.zeros((3, ref.nq))
    want = robot_dynamics(ref).inverse(z, z, z)
    for bad in (b"junk", dyn.read_bytes()[:100]):
        dyn.write_bytes(bad)
        assert np.array_equal(robot_dynamics(load_robot("ruina")).inverse(z, z, z), want)


def test_a_changed_config_is_checked_again(tmp_path, monkeypatch):
    """The key is the config's bytes: an edited config is never served from its old entry, so a value
    that cannot be right is refused even after the original was cached."""
    monkeypatch.setenv("MOTIONC_CACHE", str(tmp_path / "cache"))
    src = load_robot("ruina")
    folder = tmp_path / "robot"
    shutil.copytree(src.folder, folder)
    cfg = folder / src.config_file.name
    load_robot(cfg)  # cached
    j = src.joint_names[0]
    text = cfg.read_text()
    cfg.write_text(text + f"\n[calibration]\n{j} = 100.0\n" if "[calibration]" not in text else
                   text.replace("[calibration]", f"[calibration]\n{j} = 100.0", 1))
    with pytest.raises(MotioncError, match="outside the joint's limits"):
        load_robot(cfg)
