"""C3D marker input: the file (read with the `c3d` package, docs/markers.md says why), marker maps
(TOML, presets in `markers/`), gap filling, joint centres from markers -> OperatorKeypoints.

A marker map names, for the body frame and each arm, the markers whose mean is a point:
- body frame (x forward, y left, z up): origin, `left` = mean(first list) - mean(second list) is y,
  `up` (first minus second) the hint for z (made orthogonal to y); x = y x z;
- per arm: shoulder (e.g. the acromion marker, `down` metres along -z: the glenohumeral centre lies
  below the acromion), elbow (midpoint of the epicondyles), wrist (midpoint of the styloids), and
  the hand frame: x from the wrist centre to `hand_tip`, y from `hand_ulnar` to `hand_radial`.
Labels match case-insensitively after the subject prefix (`Daphnee:STYLr` is `STYLr`); `A|B` takes
the first present. An arm whose markers are absent is held at the robot's calibration pose
(`OperatorKeypoints.held`). Gaps (invalid samples: negative residual, or exactly 0,0,0) are filled
by linear interpolation (held at the ends); a gap longer than `max_gap_s` is filled the same way but
its frames are flagged (`OperatorKeypoints.gap`, /ik/status STATUS_MARKER_GAP).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

import numpy as np

from motionc.errors import MotioncError, read_toml
from motionc.sources.keypoints import ARM_RANGE_M, SIDES, UNITS, OperatorKeypoints, _frame_from_axes, check_sides

MARKER_DIR = Path(str(files("motionc.sources").joinpath("markers")))  # package data
C3D_UNITS = {"mm": 0.001, "cm": 0.01, "m": 1.0, "dm": 0.1, "in": 0.0254, "inch": 0.0254}
ARM_POINTS = ("shoulder", "elbow", "wrist", "hand_tip", "hand_radial", "hand_ulnar")
FRAME_POINTS = ("origin", "up")  # and "left" or "forward"
# the anatomical hand frame of a hanging arm, palm to the thigh (retarget.R_HAND_HANGING)
_R_HANGING = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class MarkerClip:
    """A C3D file's marker trajectories: (F, M, 3) in file units, NaN where a sample is invalid."""

    path: Path
    sha256: str
    labels: tuple[str, ...]
    points: np.ndarray
    frame_time: float  # s
    units: str  # POINT:UNITS as written

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def n_frames(self) -> int:
        return self.points.shape[0]


def _c3d_module():
    try:
        import c3d
    except ImportError:
        raise MotioncError("reading C3D needs the `c3d` package: pip install c3d", "c3d") from None
    return c3d


def read_c3d(path: str | Path) -> MarkerClip:
    """Parse a C3D file (any processor format the `c3d` package reads). MotioncError names the file."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise MotioncError("file not found", path) from None
    except OSError as exc:
        raise MotioncError(f"cannot read: {exc.strerror}", path) from None
    c3d = _c3d_module()
    import io
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = c3d.Reader(io.BytesIO(raw))
            labels = tuple(str(x).strip() for x in r.point_labels)
            frames = [p[:, :4].copy() for _, p, _ in r.read_frames(copy=False)]
            expected = int(r.last_frame) - int(r.first_frame) + 1
            units = r.get("POINT:UNITS").string_value.strip() if r.get("POINT:UNITS") else ""
            rate = float(r.point_rate)
    except MotioncError:
        raise
    except Exception as exc:  # the package raises ValueError, struct.error, IndexError... on bad bytes
        raise MotioncError(f"not a readable C3D file ({type(exc).__name__}: {str(exc)[:80]})", path) from None
    if not frames or not labels:
        raise MotioncError("C3D file has no marker data (no frames or no point labels)", path)
    if len(frames) != expected:  # the reader stops quietly at the end of the bytes
        raise MotioncError(f"truncated: the header says {expected} frames, the file holds {len(frames)}", path)
    if not (np.isfinite(rate) and rate > 0):
        raise MotioncError(f"C3D point rate must be positive, found {rate}", path)
    A = np.stack(frames).astype(float)[:, : len(labels)]
    P = A[:, :, :3]
    bad = (A[:, :, 3] < 0) | np.all(P == 0, axis=2) | ~np.all(np.isfinite(P), axis=2)
    P[bad] = np.nan
    return MarkerClip(path, hashlib.sha256(raw).hexdigest(), labels, P, 1.0 / rate, units)


@dataclass(frozen=True)
class MarkerMap:
    name: str
    source: str
    frame: dict  # origin: [labels]; left, up: [[labels], [labels]]
    arms: dict  # side -> point -> {"markers": [labels], "down": m}
    max_gap_s: float


def _labels(v, where: str, source: str) -> list[str]:
    if isinstance(v, str):
        v = [v]
    if not isinstance(v, list) or not v or not all(isinstance(x, str) and x for x in v):
        raise MotioncError(f"{where} must be a marker label or a list of labels", source)
    return v


def _parse_marker_map(d: dict, source: str) -> MarkerMap:
    fr = d.get("frame")
    if not isinstance(fr, dict) or any(k not in fr for k in FRAME_POINTS):
        raise MotioncError(f"marker map needs a [frame] table with {', '.join(FRAME_POINTS)}", source)
    if ("left" in fr) == ("forward" in fr):
        raise MotioncError("[frame] needs one of left or forward", source)
    frame = {"origin": _labels(fr["origin"], "frame.origin", source)}
    for k in [k for k in ("left", "forward", "up") if k in fr]:
        if not (isinstance(fr[k], list) and len(fr[k]) == 2):
            raise MotioncError(f"frame.{k} must be two lists of labels (from, to reversed: first minus second)",
                               source)
        frame[k] = [_labels(x, f"frame.{k}", source) for x in fr[k]]
    arms = {}
    for s in SIDES:
        t = d.get(s)
        if t is None:
            continue
        if not isinstance(t, dict):
            raise MotioncError(f"[{s}] must be a table", source)
        unknown = [k for k in t if k not in ARM_POINTS]
        missing = [k for k in ARM_POINTS if k not in t]
        if unknown or missing:
            raise MotioncError(f"[{s}] " + (f"has unknown points {', '.join(unknown)}" if unknown
                                             else f"lacks {', '.join(missing)}"), source)
        arm = {}
        for k, v in t.items():
            spec = v if isinstance(v, dict) else {"markers": v}
            down = spec.get("down", 0.0)
            if not isinstance(down, int | float) or not abs(down) < 0.5:
                raise MotioncError(f"{s}.{k}.down must be metres (|down| < 0.5)", source)
            arm[k] = {"markers": _labels(spec.get("markers"), f"{s}.{k}", source), "down": float(down)}
        arms[s] = arm
    if not arms:
        raise MotioncError("marker map has neither a [left] nor a [right] arm", source)
    gap = d.get("max_gap_s", 0.2)
    if not isinstance(gap, int | float) or not gap >= 0:
        raise MotioncError("max_gap_s must be a non-negative number of seconds", source)
    return MarkerMap(str(d.get("name", Path(source).stem)), source, frame, arms, float(gap))


def load_marker_map(path: str | Path) -> MarkerMap:
    path = Path(path)
    return _parse_marker_map(read_toml(path, "marker map"), str(path))


def builtin_marker_maps() -> list[MarkerMap]:
    return [load_marker_map(p) for p in sorted(MARKER_DIR.glob("*.toml"))]


def _index(clip: MarkerClip) -> dict[str, int]:
    """Lower-case label without subject prefix -> column (usable markers only: not all invalid)."""
    out = {}
    for i, lab in enumerate(clip.labels):
        if np.all(np.isnan(clip.points[:, i, 0])):
            continue
        out.setdefault(lab.split(":")[-1].strip().lower(), i)
    return out


def _find(label: str, idx: dict[str, int]) -> int | None:
    return next((idx[a.lower()] for a in label.split("|") if a.lower() in idx), None)


def _needed(mmap: MarkerMap, side: str | None) -> list[str]:
    if side is None:
        f = mmap.frame
        side = f.get("left", f.get("forward"))
        return f["origin"] + side[0] + side[1] + f["up"][0] + f["up"][1]
    return [m for p in mmap.arms[side].values() for m in p["markers"]]


def coverage(clip: MarkerClip, mmap: MarkerMap) -> tuple[list[str], dict[str, list[str]]]:
    """Missing markers of the body frame, and per mapped arm."""
    idx = _index(clip)
    miss = lambda labels: sorted({m for m in labels if _find(m, idx) is None})  # noqa: E731
    return miss(_needed(mmap, None)), {s: miss(_needed(mmap, s)) for s in mmap.arms}


def detect_marker_map(clip: MarkerClip) -> MarkerMap:
    """The preset whose body-frame markers and at least one arm are all in the file (the most markers
    found wins). MotioncError names what the closest preset misses."""
    best, fits = None, []
    for m in builtin_marker_maps():
        fmiss, amiss = coverage(clip, m)
        n_miss = len(fmiss) + min(len(v) for v in amiss.values())
        if not fmiss and any(not v for v in amiss.values()):
            fits.append((sum(not v for v in amiss.values()), m))
        if best is None or n_miss < best[0]:
            best = (n_miss, m, fmiss, amiss)
    if fits:
        return max(fits, key=lambda t: t[0])[1]
    _, m, fmiss, amiss = best
    parts = ([f"body frame: {', '.join(fmiss)}"] if fmiss else []) + [f"{s} arm: {', '.join(v)}"
                                                                    for s, v in amiss.items() if v]
    raise MotioncError(f"no marker map fits: closest preset '{m.name}' misses markers ({'; '.join(parts)}); "
                       "pass --joint-map FILE (a marker map, docs/markers.md)", clip.path)


def fill_gaps(x: np.ndarray, max_gap: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(F, 3) with NaN rows -> filled copy, mask of frames filled within short gaps, mask of frames in
    gaps longer than `max_gap` frames (filled the same way: linear inside, held at the ends)."""
    bad = np.isnan(x[:, 0])
    if bad.all():
        raise ValueError("no valid sample")
    t = np.arange(len(x))
    out = x.copy()
    for k in range(3):
        out[bad, k] = np.interp(t[bad], t[~bad], x[~bad, k])
    long_ = np.zeros(len(x), dtype=bool)
    if bad.any():
        edges = np.flatnonzero(np.diff(np.r_[0, bad.astype(int), 0]))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            if b - a > max_gap:
                long_[a:b] = True
    return out, bad & ~long_, long_


def c3d_scale(clip: MarkerClip, units: str | float | None) -> tuple[float, str]:
    """Metres per file unit: `units` (a name or a number) if given, else POINT:UNITS."""
    if units is not None:
        v = UNITS.get(units) if isinstance(units, str) else None
        try:
            v = v if v is not None else float(units)
        except (TypeError, ValueError):
            raise MotioncError(f"unknown unit '{units}' (use {', '.join(UNITS)} or metres per unit)",
                               "--units") from None
        if not (np.isfinite(v) and v > 0):
            raise MotioncError(f"units must be a positive number of metres, got {units}", "--units")
        return v, str(units)
    u = clip.units.lower()
    if u not in C3D_UNITS:
        raise MotioncError(f"POINT:UNITS is '{clip.units}', not a length unit motionc knows (pass --units)",
                           clip.path)
    return C3D_UNITS[u], u


def marker_keypoints(clip: MarkerClip, mmap: MarkerMap, scale: float, frames: slice | None = None
                     ) -> tuple[OperatorKeypoints, list[str]]:
    """Keypoints in the body frame from markers (metres), and notes. Gaps are filled over the whole clip."""
    fmiss, amiss = coverage(clip, mmap)
    live = [s for s in SIDES if s in amiss and not amiss[s]]
    if fmiss or not live:
        parts = ([f"body frame: {', '.join(fmiss)}"] if fmiss else []) + [
            f"{s} arm: {', '.join(v)}" for s, v in amiss.items() if v]
        raise MotioncError(f"C3D lacks the markers of map '{mmap.name}' ({'; '.join(parts)})", clip.path)
    idx = _index(clip)
    max_gap = int(round(mmap.max_gap_s / clip.frame_time))
    sl = frames or slice(0, clip.n_frames)
    filled = np.zeros(clip.n_frames, dtype=bool)
    flagged = np.zeros(clip.n_frames, dtype=bool)
    cache: dict[int, np.ndarray] = {}
    gap_markers: set[str] = set()

    def marker(label: str) -> np.ndarray:
        i = _find(label, idx)
        if i not in cache:
            x, short, long_ = fill_gaps(clip.points[:, i] * scale, max_gap)
            filled[:] |= short
            flagged[:] |= long_
            if long_.any():
                gap_markers.add(clip.labels[i])
            cache[i] = x
        return cache[i][sl]

    mean = lambda labels: np.mean([marker(m) for m in labels], axis=0)  # noqa: E731
    f = mmap.frame
    origin = mean(f["origin"])
    up = mean(f["up"][0]) - mean(f["up"][1])
    if "left" in f:
        R = _frame_from_axes(mean(f["left"][0]) - mean(f["left"][1]), up, "body frame (left direction)",
                             clip.path)  # columns y, z, x of the body frame
        R_wp = np.stack([np.cross(R[..., 0], R[..., 1]), R[..., 0], R[..., 1]], axis=-1)
    else:
        R = _frame_from_axes(up, mean(f["forward"][0]) - mean(f["forward"][1]), "body frame (up direction)",
                             clip.path)  # columns z, x, y of the body frame
        R_wp = np.stack([R[..., 1], np.cross(R[..., 0], R[..., 1]), R[..., 0]], axis=-1)
    to_root = lambda p: np.einsum("fba,fb->fa", R_wp, p - origin)  # noqa: E731
    kp = {k: {} for k in ("wrist_pos", "wrist_rot", "elbow_pos", "shoulder_pos")}
    upper, fore, notes = {}, {}, []
    for s in live:
        a = mmap.arms[s]
        pt = {k: mean(a[k]["markers"]) - a[k]["down"] * R_wp[..., 2] for k in ARM_POINTS}
        R_h = _frame_from_axes(pt["hand_tip"] - pt["wrist"], pt["hand_radial"] - pt["hand_ulnar"],
                               f"{s} hand (wrist to hand tip)", clip.path)
        kp["wrist_rot"][s] = np.einsum("fba,fbc->fac", R_wp, R_h)
        for k, role in (("wrist_pos", "wrist"), ("elbow_pos", "elbow"), ("shoulder_pos", "shoulder")):
            kp[k][s] = to_root(pt[role])
        upper[s] = float(np.median(np.linalg.norm(pt["elbow"] - pt["shoulder"], axis=1)))
        fore[s] = float(np.median(np.linalg.norm(pt["wrist"] - pt["elbow"], axis=1)))
        if not (ARM_RANGE_M[0] <= upper[s] + fore[s] <= ARM_RANGE_M[1]):
            raise MotioncError(f"{s} arm would be {upper[s] + fore[s]:.3g} m long: wrong units? (pass --units)",
                               clip.path)
    check_sides(kp["shoulder_pos"], {s: f"marker map '{mmap.name}': {s} shoulder "
                                     f"({', '.join(mmap.arms[s]['shoulder']['markers'])})" for s in live}, clip.path,
                above=False)
    N = len(origin)
    for s in SIDES:
        if s in live:
            continue
        o = live[0]  # held: an arm hanging from the mirrored shoulder, palm to the thigh
        sh = np.mean(kp["shoulder_pos"][o], axis=0) * np.array([1.0, -1.0, 1.0])
        upper[s], fore[s] = upper[o], fore[o]
        kp["shoulder_pos"][s] = np.tile(sh, (N, 1))
        kp["elbow_pos"][s] = np.tile(sh - [0, 0, upper[s]], (N, 1))
        kp["wrist_pos"][s] = np.tile(sh - [0, 0, upper[s] + fore[s]], (N, 1))
        kp["wrist_rot"][s] = np.tile(_R_HANGING, (N, 1, 1))
        why = f"markers missing: {', '.join(amiss[s])}" if s in amiss else "the marker map has no such arm"
        notes.append(f"{s} arm held at the calibration pose ({why})")
    fl, gp = filled[sl], flagged[sl]
    if fl.any():
        notes.append(f"{int(fl.sum())} frame(s) with marker gaps up to {mmap.max_gap_s:g} s filled by interpolation")
    if gp.any():
        notes.append(f"{int(gp.sum())} frame(s) in marker gaps longer than {mmap.max_gap_s:g} s "
                     f"({', '.join(sorted(gap_markers))}): interpolated and flagged")
    fr = np.arange(clip.n_frames)[sl]
    return OperatorKeypoints(frames=fr, time=(fr - fr[0]) * clip.frame_time, upper_arm=upper, forearm=fore,
                             held={s: s not in live for s in SIDES}, gap=gp, gap_filled=fl, **kp), notes
