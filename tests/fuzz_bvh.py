"""Fuzz target for the BVH reader: mutated real and generated files must give a Clip or a
MotioncError naming the file; anything else (another exception, more than 5 s, memory) is a finding.

    python tests/fuzz_bvh.py --seconds 60        # make fuzz FUZZ_SECONDS=60
Prints executions and findings; findings are written to outputs/fuzz/ and make the exit code 1.
"""

from __future__ import annotations

import argparse
import random
import resource
import sys
import tempfile
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from motionc.errors import MotioncError  # noqa: E402
from motionc.sources.bvh import read_bvh  # noqa: E402

TOKENS = [b"HIERARCHY", b"ROOT", b"JOINT", b"End", b"Site", b"{", b"}", b"OFFSET", b"CHANNELS", b"MOTION",
          b"Frames:", b"Frame", b"Time:", b"Xrotation", b"Yposition", b"nan", b"inf", b"-1", b"1e308", b"0",
          b"999999999", b"\r\n", b"\t", b"\x00", b"\xff", b"6", b".5"]


def seeds() -> list[bytes]:
    out = []
    for p in sorted((ROOT / "mocap").glob("*.bvh")):
        data = p.read_bytes()
        head = data[: data.index(b"MOTION")]
        body = data[data.index(b"MOTION"):].split(b"\n")[:40]
        out.append(head + b"\n".join(body).replace(b"Frames: 540", b"Frames: 36").replace(b"Frames: 600",
                                                                                         b"Frames: 36"))
    return out


def mutate(data: bytes, rng: random.Random) -> bytes:
    b = bytearray(data)
    for _ in range(rng.randint(1, 8)):
        op = rng.randrange(6)
        i = rng.randrange(max(1, len(b)))
        if op == 0 and b:
            b[i] = rng.randrange(256)
        elif op == 1:
            del b[i:i + rng.randint(1, 64)]
        elif op == 2:
            b[i:i] = rng.choice(TOKENS) + b" "
        elif op == 3:
            j = rng.randrange(max(1, len(b)))
            b[i:i] = b[j:j + rng.randint(1, 200)]
        elif op == 4:
            b = b[: rng.randrange(max(1, len(b)))]
        else:
            w = rng.choice([b"1", b"0", b"-7", b"1e9", b"nan", b"x"])
            b[i:i + 1] = w
    return bytes(b)


def fuzz(seconds: float, seed: int = 0, out_dir: Path | None = None) -> tuple[int, list[str]]:
    rng = random.Random(seed)
    pool = seeds()
    findings: list[str] = []
    n = 0
    end = time.monotonic() + seconds
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "fuzz.bvh"
        while time.monotonic() < end:
            data = mutate(rng.choice(pool), rng)
            path.write_bytes(data)
            t0 = time.monotonic()
            try:
                read_bvh(path)
            except MotioncError as exc:
                if exc.source != str(path) or not str(exc):
                    findings.append(f"error without the file: {exc}")
            except Exception:  # noqa: BLE001 - anything else is what we look for
                findings.append(traceback.format_exc(limit=3))
            if time.monotonic() - t0 > 5.0:
                findings.append(f"slow input: {time.monotonic() - t0:.1f} s")
            if findings and out_dir is not None and len(findings) > len(list(out_dir.glob("*.bvh"))):
                out_dir.mkdir(parents=True, exist_ok=True)
                (out_dir / f"finding_{len(findings)}.bvh").write_bytes(data)
            n += 1
    return n, findings


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))  # a memory blow-up becomes a finding
    n, findings = fuzz(a.seconds, a.seed, ROOT / "outputs" / "fuzz")
    print(f"fuzz_bvh: {n} executions in {a.seconds:g} s, {len(findings)} findings")
    for f in findings[:5]:
        print(f)
    return 1 if findings else 0


if __name__ == "__main__":
    sys.exit(main())
