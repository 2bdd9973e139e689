"""BVH reader and vectorised forward kinematics.

`read_bvh(path)` parses any channel layout on any joint (position and rotation channels in any order),
End Sites (kept as channel-less joints named `<parent>.end`), CRLF/LF/CR line endings, tabs, unindented
lines and any number format Python's float() accepts. `forward_kinematics(clip, scale)` gives the world
pose of every joint for all frames at once: the Python loop runs over joints, never over frames.

Rotation channels compose in the order listed: `Zrotation Xrotation Yrotation` means
R_local = Rz(a) @ Rx(b) @ Ry(c) (angles in degrees in the file).
Root position channels: BVH exporters disagree whether they replace the OFFSET or add to it. We treat
them as replacing the OFFSET when the first frame's position is closer to the OFFSET than to zero, as
added to it otherwise (this only moves the whole skeleton; everything downstream is pelvis-relative).
The same rule holds for position channels on any other joint (rigs with 6 channels per joint
write the local translation, i.e. the OFFSET, there; others write a displacement).

Over 400 lines because the strict reader (every malformed case reported with its line), its C fast
path and the FK that consumes its arrays share one data layout; the writer (`format_bvh`) is its inverse.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motionc.errors import MotioncError
from motionc.so3 import axis_rotation

_AXES = {"X": 0, "Y": 1, "Z": 2}
_CHANNELS = {f"{a}{kind}" for a in "XYZ" for kind in ("position", "rotation")}
MAX_FRAMES = 10_000_000
MAX_JOINTS = 10_000
_TOKEN = re.compile(r"\S+")
_NON_SPACE = re.compile(rb"[^ \t\n\r\f\v\x1c-\x1f]")  # a byte str.split() does not split at (ASCII)


MIN_FRAME_TIME = 1e-4  # s: 10 kHz, beyond any motion capture system
MAX_FRAME_TIME = 1.0  # s: 1 Hz; a slower "clip" is a file with a wrong Frame Time


@dataclass(frozen=True)
class Skeleton:
    """Joint tree. Joints are in file order, so a parent always precedes its children."""

    names: tuple[str, ...]
    parents: np.ndarray  # (J,) int, -1 for the root
    offsets: np.ndarray  # (J, 3) file units, relative to the parent
    channels: tuple[tuple[str, ...], ...]  # per joint, e.g. ("Zrotation", "Xrotation", "Yrotation")
    channel_start: np.ndarray  # (J,) int, first column of the joint in the motion matrix

    def index(self, name: str) -> int:
        return self.names.index(name)


@dataclass(frozen=True)
class Clip:
    """A parsed BVH file: skeleton, raw motion (frames x channels, file units and degrees), timing."""

    path: Path
    sha256: str
    skeleton: Skeleton
    motion: np.ndarray  # (F, C) float64
    frame_time: float  # s
    motion_line: int  # 1-based line of the first motion row (for error messages)

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def n_frames(self) -> int:
        return self.motion.shape[0]


@dataclass(frozen=True)
class GlobalPoses:
    """World poses of every joint on every frame, stored joint-major (each joint contiguous)."""

    R_joint: np.ndarray  # (J, F, 3, 3) world rotation
    p_joint: np.ndarray  # (J, F, 3) world position, metres (after scaling)

    @property
    def R(self) -> np.ndarray:
        """(F, J, 3, 3) view."""
        return np.swapaxes(self.R_joint, 0, 1)

    @property
    def p(self) -> np.ndarray:
        """(F, J, 3) view."""
        return np.swapaxes(self.p_joint, 0, 1)


def _tokens(lines: list[str], start: int, stop: int):
    for ln in range(start, stop):
        for tok in lines[ln].split():
            yield tok, ln + 1


def _float(tok: str, path: Path, line: int, what: str) -> float:
    try:
        v = float(tok)
    except ValueError:
        raise MotioncError(f"expected a number for {what}, found '{tok[:40]}'", path, line) from None
    if not np.isfinite(v):
        raise MotioncError(f"{what} is not finite ('{tok[:40]}')", path, line)
    return v


def read_bvh(path: str | Path) -> Clip:
    """Parse a BVH file. Raises MotioncError (file and line) on anything malformed."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise MotioncError("file not found", path) from None
    except IsADirectoryError:
        raise MotioncError("is a directory, not a BVH file", path) from None
    except OSError as exc:
        raise MotioncError(f"cannot read: {exc.strerror}", path) from None
    sha = hashlib.sha256(raw).hexdigest()
    text_is_raw = b"\r" not in raw and raw.isascii()  # then offsets into text are offsets into raw
    if text_is_raw:  # the usual case: only the header is decoded (a long clip's body is read from `raw`)
        text = raw[:_header_end(raw)].decode("ascii")
    else:
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            text = raw.decode("latin-1")
    if "\x00" in text[:65536] or (text_is_raw and b"\x00" in raw[:65536]):
        raise MotioncError("not a text file (NUL bytes)", path)
    text = text.replace("\r\n", "\n").replace("\r", "\n")
    mm = re.search(r"(?im)^[ \t]*MOTION\b", text)
    if mm is None:
        raise MotioncError("no MOTION section (not a BVH file?)", path)
    lines = text[: mm.start()].split("\n")  # the hierarchy; the motion body is never split into lines
    motion_ln = len(lines) - 1  # 0-based line of MOTION

    names: list[str] = []
    parents: list[int] = []
    offsets: list[tuple[float, float, float]] = []
    channels: list[tuple[str, ...]] = []
    it = _tokens(lines, 0, motion_ln)

    def nxt(expect: str) -> tuple[str, int]:
        try:
            return next(it)
        except StopIteration:
            raise MotioncError(f"unexpected end of HIERARCHY, expected {expect}", path, motion_ln + 1) from None

    tok, ln = nxt("HIERARCHY")
    if tok.upper() != "HIERARCHY":
        raise MotioncError(f"expected HIERARCHY, found '{tok[:40]}'", path, ln)
    stack: list[int] = []
    pending_parent = -1
    seen_root = False
    while True:
        try:
            tok, ln = next(it)
        except StopIteration:
            break
        up = tok.upper()
        if up in ("ROOT", "JOINT"):
            if up == "ROOT" and (seen_root or stack):
                raise MotioncError("more than one ROOT (only one skeleton per file is supported)", path, ln)
            if up == "JOINT" and not stack:
                raise MotioncError("JOINT outside of ROOT", path, ln)
            seen_root = True
            name, _ = nxt("a joint name")
            if name == "{":
                raise MotioncError(f"{tok} without a name", path, ln)
            if name in names:
                raise MotioncError(f"duplicate joint name '{name}'", path, ln)
            names.append(name)
            parents.append(stack[-1] if stack else -1)
            offsets.append((0.0, 0.0, 0.0))
            channels.append(())
            pending_parent = len(names) - 1
            b, bln = nxt("{")
            if b != "{":
                raise MotioncError(f"expected '{{' after {tok} {name}, found '{b[:40]}'", path, bln)
            stack.append(pending_parent)
        elif up == "END":
            site, sln = nxt("Site")
            if site.upper() != "SITE":
                raise MotioncError(f"expected 'End Site', found 'End {site[:40]}'", path, sln)
            if not stack:
                raise MotioncError("End Site outside of a joint", path, ln)
            base = names[stack[-1]] + ".end"
            name = base
            k = 1
            while name in names:
                k += 1
                name = f"{base}{k}"
            names.append(name)
            parents.append(stack[-1])
            offsets.append((0.0, 0.0, 0.0))
            channels.append(())
            b, bln = nxt("{")
            if b != "{":
                raise MotioncError(f"expected '{{' after End Site, found '{b[:40]}'", path, bln)
            stack.append(len(names) - 1)
        elif up == "OFFSET":
            if not stack:
                raise MotioncError("OFFSET outside of a joint", path, ln)
            vals = []
            for _ in range(3):
                vt, vln = nxt("a number")
                vals.append(_float(vt, path, vln, "OFFSET"))
            offsets[stack[-1]] = (vals[0], vals[1], vals[2])
        elif up == "CHANNELS":
            if not stack:
                raise MotioncError("CHANNELS outside of a joint", path, ln)
            if names[stack[-1]].endswith(".end") and parents[stack[-1]] >= 0 and not channels[stack[-1]]:
                pass
            ntok, nln = nxt("a channel count")
            try:
                n = int(ntok)
            except ValueError:
                raise MotioncError(f"expected a channel count, found '{ntok[:40]}'", path, nln) from None
            if not 0 <= n <= 6:
                raise MotioncError(f"channel count must be 0..6, found {n}", path, nln)
            chans = []
            for _ in range(n):
                c, cln = nxt("a channel name")
                canon = c[0].upper() + c[1:].lower() if c else c
                if canon not in _CHANNELS:
                    raise MotioncError(f"unknown channel '{c[:40]}'", path, cln)
                if canon in chans:
                    raise MotioncError(f"channel '{c}' listed twice", path, cln)
                chans.append(canon)
            channels[stack[-1]] = tuple(chans)
        elif tok == "}":
            if not stack:
                raise MotioncError("unbalanced '}'", path, ln)
            stack.pop()
        else:
            raise MotioncError(f"unexpected '{tok[:40]}' in HIERARCHY", path, ln)
        if len(names) > MAX_JOINTS:
            raise MotioncError(f"more than {MAX_JOINTS} joints", path, ln)
    if stack:
        raise MotioncError("HIERARCHY ends with an unclosed '{'", path, motion_ln + 1)
    if not names:
        raise MotioncError("HIERARCHY has no ROOT", path, motion_ln + 1)

    # MOTION header: "Frames: N" and "Frame Time: t", tolerant of spacing.
    hdr = []  # (token, line, end offset in text); the motion body is never copied out of `text`
    for t in _TOKEN.finditer(text, mm.end()):
        hdr.append((t.group(), motion_ln + 1 + text.count("\n", mm.end(), t.start()), t.end()))
        if len(hdr) == 5:
            break
    if len(hdr) < 2 or hdr[0][0].upper() != "FRAMES:":
        raise MotioncError("expected 'Frames: N' after MOTION", path, hdr[0][1] if hdr else motion_ln + 2)
    try:
        n_frames = int(hdr[1][0])
    except ValueError:
        raise MotioncError(f"bad frame count '{hdr[1][0][:40]}'", path, hdr[1][1]) from None
    if len(hdr) < 5 or [t[0].upper() for t in hdr[2:4]] != ["FRAME", "TIME:"]:
        raise MotioncError("expected 'Frame Time: t' after 'Frames:'", path, hdr[1][1] + 1)
    frame_time = _float(hdr[4][0], path, hdr[4][1], "Frame Time")
    if not MIN_FRAME_TIME <= frame_time <= MAX_FRAME_TIME:
        raise MotioncError(f"Frame Time {frame_time:g} s is not a motion capture rate (between {1 / MAX_FRAME_TIME:g} "
                           f"and {1 / MIN_FRAME_TIME:g} frames per second)", path, hdr[4][1])
    if n_frames < 0 or n_frames > MAX_FRAMES:
        raise MotioncError(f"frame count {n_frames} out of range", path, hdr[1][1])
    data_ln = hdr[4][1]  # 1-based line of the Frame Time value; the numbers follow it
    off = hdr[4][2]  # the motion body is text[off:]
    n_ch = sum(len(c) for c in channels)
    expected = n_frames * n_ch
    size = len(raw) if text_is_raw else len(text)

    def body() -> str:  # the motion section as text (an error's slow path, or numpy's parser)
        return raw[off:].decode("ascii") if text_is_raw else text[off:]

    if expected > (size - off + 1) // 2:  # every number takes at least 2 characters with its separator
        _motion_error(path, body(), data_ln, n_frames, n_ch)  # truncated: raises before allocating
    motion = _fast_numbers(body, off, expected, raw if text_is_raw else None)
    if motion is None or motion.size != expected or not np.all(np.isfinite(motion)):
        _motion_error(path, body(), data_ln, n_frames, n_ch)  # raises with file and line
    motion = motion.reshape(n_frames, n_ch)

    starts = np.cumsum([0] + [len(c) for c in channels])[:-1]
    skel = Skeleton(tuple(names), np.array(parents, dtype=int), np.array(offsets, dtype=float),
                    tuple(channels), starts.astype(int))
    return Clip(path=path, sha256=sha, skeleton=skel, motion=motion, frame_time=frame_time,
                motion_line=data_ln + 1)


_PARSER = None


def _c_parser():
    """The C number parser (runtime/motionc_parse.c), built once into the cache; None without a C
    compiler (numpy parses then)."""
    global _PARSER
    if _PARSER is None:
        _PARSER = False
        try:
            import ctypes

            from motionc.native import build_helper

            lib = ctypes.CDLL(str(build_helper("motionc_parse")))
            f = lib.motionc_parse_doubles
            f.argtypes = [ctypes.c_void_p, ctypes.c_long, ctypes.c_void_p, ctypes.c_long]
            f.restype = ctypes.c_long
            _PARSER = f
        except Exception:  # no compiler, or a build failure: fall back to numpy
            _PARSER = False
    return _PARSER or None


def _header_end(raw: bytes) -> int:
    """For an ASCII file without CR: a byte offset past the MOTION line's 'Frames: N' and 'Frame Time: t'
    (the 5th token after MOTION, plus one byte) or the file's end. `raw[:it]` decoded tokenises as the
    whole file does up to there (str whitespace is a superset of the bytes one, so no str token of the
    prefix runs past its end)."""
    mm = re.search(rb"(?im)^[ \t]*MOTION\b", raw)
    if mm is None:
        return len(raw)
    end = mm.end()
    for i, t in enumerate(re.finditer(rb"\S+", raw[mm.end():mm.end() + 4096])):
        end = mm.end() + t.end()
        if i == 4:
            return min(len(raw), end + 1)
    return len(raw)  # no complete header in reach: the whole file (the parser reports what is wrong)


def _fast_numbers(body, off: int, expected: int, raw: bytes | None = None) -> np.ndarray | None:
    """All whitespace-separated numbers of the motion section (`body()`: its text, made only when
    needed); None if any token is not a number or the count is not `expected` (the slow path then
    finds the fault and reports its line). With `raw` (the file's bytes, when they equal the text,
    the body at `off`) the C parser reads them in place and the body's text is never made."""
    import warnings

    if raw is not None:
        if _NON_SPACE.search(raw, off) is None:  # str whitespace (\x1c-\x1f too), as _TOKEN sees it
            return np.empty(0)
    elif _TOKEN.search(body()) is None:
        return np.empty(0)
    parse = _c_parser()
    if parse is not None:
        import ctypes

        # the body is the end of the file: parse the file's own bytes when they are plain ASCII
        data = raw if raw is not None else body().encode("ascii", errors="replace")
        start = off if raw is not None else 0
        out = np.empty(expected)
        n = parse(ctypes.cast(ctypes.c_char_p(data), ctypes.c_void_p).value + start, len(data) - start,
                  out.ctypes.data, expected)
        return out if n == expected else None
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            return np.fromstring(body(), dtype=np.float64, sep=" ")
        except (ValueError, DeprecationWarning):
            return None


def _motion_error(path: Path, body: str, data_ln: int, n_frames: int, n_ch: int):
    """Raise the MotioncError that describes what is wrong with the motion section. `body` is the
    text after the Frame Time value, which stands on line `data_ln`."""
    expected = n_frames * n_ch
    toks, tok_lines = [], []
    for ln, line in enumerate(body.split("\n")):
        for t in line.split():
            toks.append(t)
            tok_lines.append(data_ln + ln)
        if len(toks) > expected:
            break
    for i, t in enumerate(toks[: expected + 1]):
        if not _is_float(t):
            raise MotioncError(f"non-numeric value '{t[:40]}' in motion frame {i // max(n_ch, 1)}", path,
                               tok_lines[i])
        if not np.isfinite(float(t)):
            raise MotioncError(f"non-finite value ({t[:40]}) in motion frame {i // n_ch}, channel {i % n_ch}",
                               path, tok_lines[i])
    if len(toks) < expected:
        have = len(toks) // n_ch if n_ch else 0
        raise MotioncError(
            f"motion section truncated: header says {n_frames} frames of {n_ch} channels, "
            f"found {len(toks)} values ({have} complete frames)", path, data_ln + 1)
    if len(toks) > expected:
        raise MotioncError(f"motion section has values beyond {n_frames} frames x {n_ch} channels", path,
                           tok_lines[expected])
    # every token a number and the count right: a separator the number parser refuses (\x1c-\x1f,
    # which str.split takes for whitespace)
    bad = re.search(r"[^0-9eE+\-. \t\n\r\f\v]", body)
    at = bad.start() if bad else 0
    raise MotioncError(f"unexpected character {body[at:at + 1]!r} in the motion section (numbers are separated by "
                       "spaces, tabs or line ends)", path, data_ln + body.count("\n", 0, at))


def _is_float(t: str) -> bool:
    try:
        float(t)
        return True
    except ValueError:
        return False


def _needed(parents: np.ndarray, joints) -> np.ndarray:
    """Boolean mask of `joints` and all their ancestors."""
    need = np.zeros(len(parents), dtype=bool)
    for j in joints:
        while j >= 0 and not need[j]:
            need[j] = True
            j = int(parents[j])
    return need


def _absolute(sk: Skeleton, m: np.ndarray, j: int, scale: float) -> bool:
    """Position channels replace the OFFSET when the first frame is nearer to it than to 0 (rigs that
    give every joint 6 channels write its local translation there, i.e. the OFFSET)."""
    if m.shape[0] == 0 or not any(c.endswith("position") for c in sk.channels[j]):
        return False
    pos = np.zeros(3)
    for k, c in enumerate(sk.channels[j]):
        if c.endswith("position"):
            pos[_AXES[c[0]]] = m[0, sk.channel_start[j] + k] * scale
    return bool(np.linalg.norm(pos - sk.offsets[j] * scale) < np.linalg.norm(pos))


def forward_kinematics(clip: Clip, scale: float = 1.0, joints=None, use_c: bool = True,
                       absolute: list[bool] | None = None) -> GlobalPoses:
    """World rotation and position (metres) of every joint on every frame.

    `joints` (indices) restricts the work to those joints and their ancestors; the others are left
    as NaN. Rotation channels compose in the listed order; position channels: see the module
    docstring. Runs in C (runtime/motionc_fk.c) when a compiler is available, else in numpy,
    vectorised over frames; both give the same result (a test checks it). `absolute`: per joint,
    whether its position channels replace the OFFSET [default: decided on this clip's first frame]."""
    sk, m = clip.skeleton, clip.motion
    F, J = m.shape[0], len(sk.names)
    need = _needed(sk.parents, range(J) if joints is None else joints)
    if absolute is None:
        absolute = [_absolute(sk, m, j, scale) for j in range(J)]
    fk = _c_fk() if use_c else None
    if fk is None or F == 0:
        return _forward_kinematics_numpy(clip, scale, need, absolute)
    R = np.empty((J, F, 3, 3))
    p = np.empty((J, F, 3))
    R[~need] = np.nan
    p[~need] = np.nan
    chans = [c for ch in sk.channels for c in ch]
    i32 = lambda a: np.ascontiguousarray(a, dtype=np.int32)  # noqa: E731
    args = [i32(sk.parents), np.ascontiguousarray(sk.offsets * scale), i32(need),
            i32(absolute),
            i32(np.r_[sk.channel_start, len(chans)]), i32([c.endswith("rotation") for c in chans]),
            i32([_AXES[c[0]] for c in chans]), np.ascontiguousarray(m, dtype=np.float64)]
    fk(J, F, m.shape[1], *[a.ctypes.data for a in args], scale, R.ctypes.data, p.ctypes.data)
    return GlobalPoses(R_joint=R, p_joint=p)


FK_CHUNK = 8192  # frames per chunk in `joint_poses`


def position_channels_absolute(clip: Clip, scale: float) -> list[bool]:
    """Per joint, whether its position channels replace the OFFSET, decided on the clip's first frame
    (`forward_kinematics`'s default; pass it when computing poses of the clip in pieces)."""
    return [_absolute(clip.skeleton, clip.motion, j, scale) for j in range(len(clip.skeleton.names))]


def joint_poses(clip: Clip, scale: float, joints, absolute: list[bool] | None = None) -> GlobalPoses:
    """World poses of `joints` only (indices): a GlobalPoses whose row i is joints[i] (not the joint
    index). Frames are processed in chunks of FK_CHUNK, so the ancestors' poses and every other joint
    never take memory proportional to the clip: O(len(joints) x frames) instead of O(J x frames).
    `absolute`: see `position_channels_absolute` [default: decided on this clip's first frame]."""
    sk, m = clip.skeleton, clip.motion
    F, joints = m.shape[0], [int(j) for j in joints]
    R = np.empty((len(joints), F, 3, 3))
    p = np.empty((len(joints), F, 3))
    if absolute is None:
        absolute = position_channels_absolute(clip, scale)
    for a in range(0, F, FK_CHUNK):
        g = forward_kinematics(Clip(clip.path, clip.sha256, sk, m[a:a + FK_CHUNK], clip.frame_time, clip.motion_line),
                               scale, joints, absolute=absolute)
        for i, j in enumerate(joints):  # row by row: no gathered temporary
            R[i, a:a + FK_CHUNK] = g.R_joint[j]
            p[i, a:a + FK_CHUNK] = g.p_joint[j]
    return GlobalPoses(R_joint=R, p_joint=p)


_FK = None


def _c_fk():
    global _FK
    if _FK is None:
        _FK = False
        try:
            import ctypes

            from motionc.native import build_helper

            f = ctypes.CDLL(str(build_helper("motionc_fk"))).motionc_bvh_fk
            f.argtypes = [ctypes.c_int] * 3 + [ctypes.c_void_p] * 8 + [ctypes.c_double] + [ctypes.c_void_p] * 2
            f.restype = None
            _FK = f
        except Exception:  # no compiler, or a build failure: numpy computes FK
            _FK = False
    return _FK or None


def _forward_kinematics_numpy(clip: Clip, scale: float, need: np.ndarray, absolute: list[bool]) -> GlobalPoses:
    """numpy FK, vectorised over frames (a Python loop over joints only)."""
    sk, m = clip.skeleton, clip.motion
    F, J = m.shape[0], len(sk.names)
    R = np.empty((J, F, 3, 3))
    p = np.empty((J, F, 3))
    R[~need] = np.nan
    p[~need] = np.nan
    for j in np.flatnonzero(need):
        chans = sk.channels[j]
        c0 = sk.channel_start[j]
        off = sk.offsets[j] * scale
        t = None
        Rl = None
        if chans:
            pos_cols = [(c0 + k, _AXES[c[0]]) for k, c in enumerate(chans) if c.endswith("position")]
            if pos_cols:
                pos = np.zeros((F, 3))
                for col, ax in pos_cols:
                    pos[:, ax] = m[:, col] * scale
                t = pos if absolute[j] else off + pos
            for k, c in enumerate(chans):
                if c.endswith("rotation"):
                    Rk = axis_rotation(_AXES[c[0]], np.deg2rad(m[:, c0 + k]))
                    Rl = Rk if Rl is None else Rl @ Rk
        par = sk.parents[j]
        if par < 0:
            R[j] = np.eye(3) if Rl is None else Rl
            p[j] = off if t is None else t
        else:
            Rp = R[par]
            if Rl is None:
                R[j] = Rp
            else:
                np.matmul(Rp, Rl, out=R[j])
            p[j] = p[par] + (Rp @ off if t is None else np.einsum("fab,fb->fa", Rp, t))
    return GlobalPoses(R_joint=R, p_joint=p)


def rest_positions(skeleton: Skeleton, scale: float = 1.0) -> np.ndarray:
    """(J, 3) joint positions of the rest pose (all channels zero, OFFSETs only)."""
    p = np.zeros((len(skeleton.names), 3))
    for j, par in enumerate(skeleton.parents):
        p[j] = skeleton.offsets[j] * scale + (p[par] if par >= 0 else 0.0)
    return p


def format_bvh(skeleton: Skeleton, motion: np.ndarray, frame_time: float, precision: int = 17) -> str:
    """BVH text of a skeleton and motion (End Sites are the joints named `<parent>.end`)."""
    sk = skeleton
    kids: dict[int, list[int]] = {i: [] for i in range(len(sk.names))}
    for j, p in enumerate(sk.parents):
        if p >= 0:
            kids[int(p)].append(j)
    fmt = f"{{:.{precision}g}}"
    lines = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        ind = "  " * depth
        off = " ".join(fmt.format(v) for v in sk.offsets[j])
        if sk.names[j].endswith(".end") and not sk.channels[j] and not kids[j]:
            lines.extend([f"{ind}End Site", f"{ind}{{", f"{ind}  OFFSET {off}", f"{ind}}}"])
            return
        lines.append(f"{ind}{'ROOT' if sk.parents[j] < 0 else 'JOINT'} {sk.names[j]}")
        lines.append(f"{ind}{{")
        lines.append(f"{ind}  OFFSET {off}")
        lines.append(f"{ind}  CHANNELS {len(sk.channels[j])} {' '.join(sk.channels[j])}".rstrip())
        for k in kids[j]:
            emit(k, depth + 1)
        lines.append(f"{ind}}}")

    emit(0, 0)
    lines.extend(["MOTION", f"Frames: {motion.shape[0]}", f"Frame Time: {fmt.format(frame_time)}"])
    lines.extend(" ".join(fmt.format(v) for v in row) for row in motion)
    return "\n".join(lines) + "\n"
