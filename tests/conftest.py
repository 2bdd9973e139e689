"""Shared fixtures. ../shared (or $MOTIONC_SHARED) holds third-party clips and robots; under CI
(CI=true) its absence is an error, elsewhere the tests that need it skip with that reason."""

from __future__ import annotations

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


@pytest.fixture(scope="session", autouse=True)
def _cache(tmp_path_factory):
    """Keep the suite's caches out of the user's cache directory."""
    if "MOTIONC_CACHE" not in os.environ:
        os.environ["MOTIONC_CACHE"] = str(tmp_path_factory.mktemp("cache"))
    yield


@pytest.fixture(scope="session")
def ruina():
    from motionc.robot import load_robot

    return load_robot("ruina")
