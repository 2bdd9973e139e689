"""Every lossless filter h5py ships, on a real trajectory file: size, write and read time per dataset.

`python benchmarks/h5filters.py FILE.h5 [DATASET...]` (default: the per-sample datasets /q /qd /qdd
/tau /time, and all the per-frame ones together). Also the order-0 entropy of each byte plane of the
byte-shuffled data and of its first differences (bits per value): a lower bound for any byte-wise
coder such as gzip/lzf after shuffle, and why float64 samples do not halve losslessly.
Results go to stdout as a markdown table (docs/trajectory-format.md records one run).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

FILTERS = [("none", {}), ("lzf", {"compression": "lzf"}), ("shuffle+lzf", {"shuffle": True, "compression": "lzf"})]
FILTERS += [(f"gzip-{lv}", {"compression": "gzip", "compression_opts": lv}) for lv in (1, 4, 9)]
FILTERS += [(f"shuffle+gzip-{lv}", {"shuffle": True, "compression": "gzip", "compression_opts": lv})
            for lv in (1, 4, 6, 9)]
CHUNK_ROWS = (2340, 16384, 65536)  # ~256 kB (today's), ~1.8 MB, ~7 MB of (n=14) float64 rows


def plane_entropy(x: np.ndarray) -> float:
    """Sum over byte planes (byte-shuffled) of the order-0 entropy, bits per value."""
    b = np.ascontiguousarray(x).reshape(-1).view(np.uint8).reshape(-1, x.dtype.itemsize)
    bits = 0.0
    for j in range(b.shape[1]):
        p = np.bincount(b[:, j], minlength=256) / b.shape[0]
        p = p[p > 0]
        bits += float(-(p * np.log2(p)).sum())
    return bits


def measure(arr: np.ndarray, opts: dict, chunk_rows: int, d: Path) -> tuple[float, float, float]:
    p = d / "f.h5"
    chunks = (min(chunk_rows, arr.shape[0]),) + arr.shape[1:]
    t0 = time.perf_counter()
    with h5py.File(p, "w") as f:
        f.create_dataset("x", data=arr, chunks=chunks, **opts)
    tw = time.perf_counter() - t0
    t0 = time.perf_counter()
    with h5py.File(p, "r") as f:
        y = f["x"][()]
    tr = time.perf_counter() - t0
    assert np.array_equal(y.view(np.uint8), arr.view(np.uint8))  # lossless, bit for bit
    size = p.stat().st_size
    p.unlink()
    return size, tw, tr


def main(path: str, names: list[str]) -> None:
    with h5py.File(path, "r") as f:
        names = names or [n for n in ("q", "qd", "qdd", "tau", "time") if n in f]
        print(f"file {path}: {Path(path).stat().st_size / 1e6:.1f} MB")
        print("| dataset | filter | chunk rows | MB | ratio | write s | read s |")
        print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
        with tempfile.TemporaryDirectory(dir=Path(path).parent) as d:
            for name in names:
                arr = f[name][()]
                raw = arr.nbytes
                ent = plane_entropy(arr)
                dent = plane_entropy(np.diff(arr.view(np.int64), axis=0)) if arr.dtype.itemsize == 8 else float("nan")
                print(f"| {name} {arr.shape} | entropy of the shuffled bytes: {ent:.1f} bits/value; of first "
                      f"differences (as int64): {dent:.1f} | | {raw / 1e6:.1f} | 1 | | |")
                for fname, opts in FILTERS:
                    rows = CHUNK_ROWS if fname in ("shuffle+lzf", "shuffle+gzip-4") else CHUNK_ROWS[1:2]
                    for cr in rows:
                        size, tw, tr = measure(arr, opts, cr, Path(d))
                        print(f"| {name} | {fname} | {cr} | {size / 1e6:.1f} | {size / raw:.3f} | {tw:.2f} | "
                              f"{tr:.2f} |", flush=True)
                del arr


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
