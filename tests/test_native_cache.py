"""native.compiler_id: remembered per compiler binary, so a warm run starts no `cc --version`."""

from __future__ import annotations

import os
import shutil
import subprocess

import pytest

from motionc import native


@pytest.fixture
def fresh(tmp_path, monkeypatch):
    monkeypatch.setenv("MOTIONC_CACHE", str(tmp_path / "cache"))
    native.compiler_id.cache_clear()
    yield tmp_path
    native.compiler_id.cache_clear()


def _version(cc: str) -> str:
    return subprocess.run([cc, "--version"], capture_output=True, text=True).stdout.splitlines()[0]


def test_remembered_per_binary(fresh, monkeypatch):
    try:
        cc = native.compiler()
    except Exception:  # noqa: BLE001
        pytest.skip("no C compiler")
    want = _version(cc)
    assert native.compiler_id(cc) == want
    assert len(list((fresh / "cache" / "compilers").glob("*.txt"))) == 1
    native.compiler_id.cache_clear()
    real = subprocess.run

    def no_process(cmd, *a, **k):
        if cmd[1:] == ["--version"]:
            raise AssertionError("cc --version was run again")
        return real(cmd, *a, **k)

    monkeypatch.setattr(native.subprocess, "run", no_process)
    assert native.compiler_id(cc) == want  # from the cache, no process
    monkeypatch.setattr(native.subprocess, "run", real)
    # another binary (a copy: another path and inode) is another key, asked once
    other = fresh / "bin" / "cc2"
    other.parent.mkdir()
    shutil.copy2(os.path.realpath(shutil.which(cc)), other)
    native.compiler_id.cache_clear()
    assert native.compiler_id(str(other)) == _version(str(other))
    assert len(list((fresh / "cache" / "compilers").glob("*.txt"))) == 2


def test_a_wrapper_script_is_asked_every_time(fresh):
    script = fresh / "mycc"
    script.write_text("#!/bin/sh\necho 'mycc 1.0'\n")
    script.chmod(0o755)
    assert native.compiler_id(str(script)) == "mycc 1.0"
    assert not list((fresh / "cache" / "compilers").glob("*.txt"))  # not cached: its target may change
    script.write_text("#!/bin/sh\necho 'mycc 2.0'\n")
    native.compiler_id.cache_clear()
    assert native.compiler_id(str(script)) == "mycc 2.0"
