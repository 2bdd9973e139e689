"""Shared fixtures. ../shared (or $MOTIONC_SHARED) holds third-party clips and robots; under CI
(CI=true) its absence is an error, elsewhere the tests that need it skip with that reason.

Parallel runs (`make test` runs `pytest -n auto --dist loadgroup`, pytest-xdist): the workers share
one motionc cache (the build cache is safe for concurrent processes), and the tests that use the same
module-scoped fixtures (and parameters of them) run on one worker, so each such fixture (a compile) is
made once. Other tests spread freely."""

from __future__ import annotations

import itertools
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _shared_dir() -> Path | None:
    env = os.environ.get("MOTIONC_SHARED")
    p = Path(env) if env else ROOT.parent / "shared"
    return p.resolve() if p.is_dir() else None


SHARED = _shared_dir()
if SHARED is None and os.environ.get("CI", "").lower() == "true":
    raise pytest.UsageError("CI=true but ../shared (or $MOTIONC_SHARED) is missing: shared-data tests cannot run")
if SHARED is not None:
    os.environ["MOTIONC_SHARED"] = str(SHARED)  # robot configs in tests/robots expand it

SHARED_CLIPS = ["cmu_mb_01_01.bvh", "cmu_max_131_03.bvh", "cmu_iclone_006_15.bvh"]


@pytest.fixture(scope="session")
def shared() -> Path:
    if SHARED is None:
        pytest.skip("../shared is not present (set MOTIONC_SHARED); it holds the third-party test data")
    return SHARED


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist's loadgroup: tests that share a module-scoped fixture (with the same parameter)
    get one `xdist_group`, so each such fixture is made on one worker; the rest spread freely."""
    parent: dict[str, str] = {}

    def find(k: str) -> str:
        while parent.setdefault(k, k) != k:
            k = parent[k]
        return k

    uses = []
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        defs = getattr(info, "name2fixturedefs", {}) if info is not None else {}
        params = getattr(getattr(item, "callspec", None), "params", {})
        keys = [f"{item.module.__name__}::{n}" + (f"[{params[n]}]" if n in params else "")
                for n, fds in sorted(defs.items()) if fds and fds[-1].scope == "module" and item.module is not None]
        for a, b in itertools.pairwise(keys):
            parent[find(a)] = find(b)
        uses.append((item, keys))
    for item, keys in uses:
        if keys:
            item.add_marker(pytest.mark.xdist_group(find(keys[0])))


@pytest.fixture(scope="session", autouse=True)
def _cache(tmp_path_factory):
    """Keep the suite's caches out of the user's cache directory; pytest-xdist workers share one (the
    parent of their base temporary folders is the run's)."""
    if "MOTIONC_CACHE" not in os.environ:
        if os.environ.get("PYTEST_XDIST_WORKER"):
            d = tmp_path_factory.getbasetemp().parent / "motionc-cache"
            d.mkdir(exist_ok=True)
        else:
            d = tmp_path_factory.mktemp("cache")
        os.environ["MOTIONC_CACHE"] = str(d)
    yield


@pytest.fixture(scope="session")
def ruina():
    from motionc.robot import load_robot

    return load_robot("ruina")
