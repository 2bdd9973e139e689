"""The test-only write pauses (`MOTIONC_TEST_PAUSE_IN_WRITE` / `_IMAGE`, motionc.fsio) seen from a test:
a child CLI process prints `motionc: test pause in WHERE: TMP` on stderr when it gets there."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path


def wait_for_pause(p: subprocess.Popen, where: str = "write", timeout: float = 120.0) -> Path:
    """Read `p`'s stderr (a text pipe) until its pause line for `where`; return the temporary file it
    names. Kills `p` and fails with its output if the pause never comes (the run ended or hung)."""
    mark = f"test pause in {where}:"
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        line = p.stderr.readline()
        if not line:
            break
        if mark in line:
            return Path(line.split(mark, 1)[1].strip())
    p.kill()
    raise AssertionError(f"the writer never reached the {where} pause: {p.communicate()}")
