"""Robot configs, joint maps and scenes that cannot be right are refused through the real CLI: exit 2,
one stderr line naming the file and the key, no output written. One case per mistake class; the
schema and docs/robots.md agree key for key; valid configs load as before."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
RUINA = ROOT / "motionc" / "robot" / "bundled" / "ruina"
CLIP = ROOT / "mocap" / "ellipse.bvh"


def _ruina_text() -> str:
    text = (RUINA / "robot.toml").read_text()
    return text.replace('model = "ruina.xml"', f'model = "{RUINA / "ruina.xml"}"')


def _edit(text: str, section: str | None, key: str, value: str | None) -> str:
    """Set (value) or delete (None) `key` inside `[section]` (None: top level), adding it if absent."""
    lines = text.splitlines()
    start = 0
    if section is not None:
        start = next(i for i, ln in enumerate(lines) if ln.strip() == f"[{section}]") + 1
    end = next((i for i in range(start, len(lines)) if lines[i].startswith("[")), len(lines))
    pat = re.compile(rf"^{re.escape(key)}\s*=")
    for i in range(start, end):
        if pat.match(lines[i]):
            j, depth = i + 1, lines[i].count("[") - lines[i].count("]")
            while j < end and depth > 0:  # a list continued on the next lines
                depth += lines[j].count("[") - lines[j].count("]")
                j += 1
            lines[i:j] = [] if value is None else [f"{key} = {value}"]
            return "\n".join(lines) + "\n"
    assert value is not None, f"{key} not in [{section}]"
    lines.insert(start, f"{key} = {value}")
    return "\n".join(lines) + "\n"


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "motionc.cli", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=300)


# The CLI's own entry point (`motionc.cli.main`, as `python -m motionc.cli` runs it) called once per
# case inside one subprocess: each case's exit code and stderr, without paying the solver stack's
# import per case. Cases that must also hold in a fresh process use `run` above.
DRIVER = """
import contextlib, io, json, sys
from motionc.cli import main
out = []
for argv in json.load(open(sys.argv[1])):
    err, std = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(std):
        try:
            main(argv, prog_name="motionc")
            code = 0
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else int(e.code is not None)
    out.append({"code": code, "stderr": err.getvalue()})
json.dump(out, open(sys.argv[2], "w"))
"""


class Result:
    def __init__(self, code: int, stderr: str):
        self.returncode, self.stderr = code, stderr


def run_batch(folder: Path, argvs: list[list[str]]) -> list[Result]:
    (folder / "argv.json").write_text(json.dumps(argvs))
    r = subprocess.run([sys.executable, "-c", DRIVER, str(folder / "argv.json"), str(folder / "out.json")],
                       capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert r.returncode == 0, r.stderr
    return [Result(x["code"], x["stderr"]) for x in json.loads((folder / "out.json").read_text())]


def run_cases(d: Path, texts: dict[str, str], name: str, option: str, *extra: str) -> dict:
    """Each case's text written to d/ID/NAME and compiled by the CLI (one batch) with `OPTION FILE -o
    d/ID/out/o.h5 EXTRA`: case id -> (file, output path, result)."""
    files = {}
    for cid, text in texts.items():
        (d / cid / "out").mkdir(parents=True)
        (d / cid / name).write_text(text)
        files[cid] = (d / cid / name, d / cid / "out" / "o.h5")
    res = run_batch(d, [["compile", str(CLIP), option, str(f), "-o", str(o), *extra] for f, o in files.values()])
    return {cid: (*files[cid], r) for cid, r in zip(files, res, strict=True)}


def _refused(r: subprocess.CompletedProcess, path: Path, key: str, out: Path, *words: str) -> str:
    err = r.stderr.strip()
    assert r.returncode == 2, (r.returncode, err)
    assert len(err.splitlines()) == 1, err
    assert str(path) in err, err
    assert not key or f"'{key}'" in err, (key, err)
    for w in words:
        assert w in err, (w, err)
    assert "Traceback" not in err and "internal error" not in err
    assert not out.exists() and not list(out.parent.glob("*.h5*")), "an output was written"
    return err


LEFT = '["left_shoulder_pitch", "left_shoulder_roll", "left_shoulder_yaw", "left_elbow", "left_wrist_yaw", ' \
       '"left_wrist_pitch", "left_wrist_roll"]'

# (case id, [section, key, value (None: delete)], key named in the error, further words it must hold)
CASES = [
    ("unknown-key", ("solver", "iteratons", "5"), "solver.iteratons", "did you mean 'solver.iterations'"),
    ("unknown-section", (None, "retargett", "{ max_scale = 1.0 }"), "retargett", "did you mean 'retarget'"),
    ("string-for-bool", ("collision", "enabled", '"no"'), "collision.enabled", "true or false"),
    ("bool-for-number", ("workspace", "shrink", "true"), "workspace.shrink", "must be a number"),
    ("float-for-int", ("solver", "iterations", "2.5"), "solver.iterations", "integer"),
    ("string-for-number", (None, "control_rate", '"fast"'), "control_rate", "must be a number"),
    ("number-for-string", (None, "description", "3"), "description", "string"),
    ("nan", ("solver", "gain", "nan"), "solver.gain", "finite"),
    ("inf", ("solver", "damping", "inf"), "solver.damping", "finite"),
    ("iterations-zero", ("solver", "iterations", "0"), "solver.iterations", "in [1, 100]"),
    ("gain-negative", ("solver", "gain", "-1"), "solver.gain", "> 0"),
    ("damping-negative", ("solver", "damping", "-1e-3"), "solver.damping", ">= 0"),
    ("shrink-inverts-box", ("workspace", "shrink", "0.6"), "workspace.shrink", "[0, 0.5)"),
    ("samples-zero", ("workspace", "samples", "0"), "workspace.samples", ""),
    ("rate-zero", (None, "control_rate", "0.0"), "control_rate", ""),
    ("threshold-zero", ("validation", "max_task_error", "0"), "validation.max_task_error", "> 0"),
    ("negative-distance", ("collision", "d_influence", "-0.05"), "collision.d_influence", "> 0"),
    ("negative-pair-distance", ("collision", "pairs", '[["left_hand_geom", "head_geom", -0.01]]'),
     "collision.pairs[0]", ">= 0"),
    ("influence-below-safe", ("collision", "d_influence", "0.004"), "collision.d_influence", "d_safe"),
    ("bad-levels", ("solver", "levels", '[["elbow_position"], ["wrist_position"]]'), "solver.levels", "level 1"),
    ("unknown-choice", ("solver", "solver", '"hqp"'), "solver.solver", "hqp-nullspace"),
    ("missing-key", (None, "root_frame", None), "root_frame", "missing"),
    ("model-not-found", (None, "model", '"nothere.xml"'), "model", "not found"),
    ("model-name-too-long", (None, "model", '"' + "x" * 300 + '.xml"'), "model", "not found"),
    ("bad-name", (None, "name", '"../x"'), "name", ""),
    ("unknown-geom", ("collision", "pairs", '[["left_hand_geom", "hed_geom"]]'), "collision.pairs[0]", "hed_geom"),
    ("unknown-body", ("validation", "environment_bodies", '["world", "bass"]'), "validation.environment_bodies",
     "bass"),
    ("locked-nan", ("locked", "hip_pitch", "nan"), "locked.hip_pitch", "finite"),
    ("locked-outside-limits", ("locked", "waist_yaw", "2.0"), "locked.waist_yaw", "limits"),
    ("locked-arm-joint", ("locked", "left_elbow", "0.0"), "locked.left_elbow", "arm joint"),
    ("locked-not-in-model", ("locked", "tail_joint", "0.0"), "locked.tail_joint", "not in the model"),
    ("calibration-outside-limits", ("calibration", "left_elbow", "0.5"), "calibration.left_elbow", "limits"),
    ("calibration-not-arm", ("calibration", "hip_pitch", "0.1"), "calibration.hip_pitch", "arm joint"),
    ("joint-twice", ("arms.left", "joints", LEFT.replace('"left_wrist_pitch"', '"left_wrist_yaw"')),
     "arms.left.joints", "twice"),
    ("joint-in-both-arms", ("arms.right", "joints", LEFT.replace("left_", "right_").replace('"right_elbow"',
                                                                                          '"left_elbow"')),
     "arms.right.joints", "arms.left"),
    ("out-of-chain-order", ("arms.left", "joints", LEFT.replace('"left_shoulder_roll", "left_shoulder_yaw"',
                                                                '"left_shoulder_yaw", "left_shoulder_roll"')),
     "arms.left.joints", "chain order"),
    ("joint-not-in-model", ("arms.left", "joints", LEFT.replace("left_shoulder_yaw", "left_shoulder_yw")),
     "arms.left.joints", "not in the model"),
    ("fewer-than-7-joints", ("arms.left", "joints", LEFT.replace(', "left_wrist_roll"', "")), "arms.left.joints",
     "at least 7"),
    ("wrist-frame-not-moved-by-arm", ("arms.left", "wrist_frame", '"right_hand"'), "arms.left.wrist_frame",
     "moved by 0"),
    ("wrist-frame-before-wrist", ("arms.left", "wrist_frame", '"left_elbow_link"'), "arms.left.wrist_frame",
     "all of them"),
    ("elbow-frame-at-wrist", ("arms.left", "elbow_frame", '"left_hand"'), "arms.left.elbow_frame", "elbow"),
    ("shoulder-after-elbow", ("arms.left", "shoulder_frame", '"left_elbow_link"'), "arms.left.shoulder_frame",
     "before the elbow"),
    ("root-moved-by-arm", (None, "root_frame", '"left_hand"'), "root_frame", "moved by the left arm"),
    ("frame-not-in-model", ("arms.right", "elbow_frame", '"right_elbow_lnk"'), "arms.right.elbow_frame",
     "not in the model"),
    ("limits-not-arm-joint", (None, "limits", None), "limits.hip_pitch", "no arm joint"),
    ("limit-zero", ("limits.default", "velocity", "0.0"), "limits.default.velocity", "> 0"),
    ("limit-missing", ("limits.default", "jerk", None), "limits.default.jerk", "missing"),
    ("wrist-first-word", ("retarget", "wrist_first", '"sometimes"'), "retarget.wrist_first", '"auto"'),
    ("elbow-mode-unknown", ("retarget", "elbow", '"mapped"'), "retarget.elbow", "swivel, nearest"),
]


def _config_text(edit) -> str:
    section, k, v = edit
    text = _ruina_text()
    if k == "limits":  # a [limits.<joint>] table for a locked joint
        return text + "\n[limits.hip_pitch]\nvelocity = 1.0\n"
    return _edit(text, section, k, v)


@pytest.fixture(scope="module")
def config_runs(tmp_path_factory):
    """Every bad config of CASES compiled by the CLI: case id -> (config file, output path, result)."""
    return run_cases(tmp_path_factory.mktemp("configs"), {cid: _config_text(edit) for cid, edit, *_ in CASES},
                     "bad.toml", "--robot")


@pytest.mark.parametrize("cid, key, words", [(c[0], c[2], c[3]) for c in CASES], ids=[c[0] for c in CASES])
def test_bad_robot_config_is_refused(config_runs, cid, key, words):
    cfg, out, r = config_runs[cid]
    _refused(r, cfg, key, out, *filter(None, [words]))


def test_a_bad_config_in_a_fresh_process(tmp_path):
    """One case of each file kind through `python -m motionc.cli` itself (a process of its own)."""
    cfg = tmp_path / "bad.toml"
    cfg.write_text(_config_text(("collision", "enabled", '"no"')))
    out = tmp_path / "out" / "o.h5"
    out.parent.mkdir()
    _refused(run("compile", str(CLIP), "--robot", str(cfg), "-o", str(out)), cfg, "collision.enabled", out)


def test_unknown_key_iteratons_exits_2_naming_it(tmp_path):
    """Issue 12's acceptance: `iteratons = 5` is not silently ignored."""
    cfg = tmp_path / "robot.toml"
    cfg.write_text(_ruina_text().replace("[solver]\n", "[solver]\niteratons = 5\n"))
    out = tmp_path / "o.h5"
    r = run("compile", str(CLIP), "--robot", str(cfg), "-o", str(out))
    assert r.returncode == 2 and "iteratons" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert str(cfg) in r.stderr and not out.exists()
    line = int(re.search(rf"{re.escape(str(cfg))}:(\d+): ", r.stderr).group(1))  # and the line it is on
    assert cfg.read_text().splitlines()[line - 1].startswith("iteratons = 5")


def test_every_mistake_class_bites_only_by_its_edit(tmp_path):
    """The unedited text loads: each case above fails because of its edit, not of the harness."""
    from motionc.robot import load_robot

    cfg = tmp_path / "robot.toml"
    cfg.write_text(_ruina_text())
    r = load_robot(cfg)
    ref = load_robot("ruina")
    assert r.joint_names == ref.joint_names and r.config.solver == ref.config.solver
    assert (r.q_calibration == ref.q_calibration).all()


def test_valid_configs_parse_with_defaults_from_the_schema(shared):
    from dataclasses import replace

    from motionc.robot import load_robot
    from motionc.robot.config import SolverConfig
    from motionc.solver.options import SolverOptions

    ruina = load_robot("ruina")
    assert ruina.config.solver.orientation_weight == 0.1 and ruina.config.collision.enabled is True  # issue 13
    assert len(ruina.config.collision.pairs) == 30 and ruina.config.validation.environment_bodies == ("world", "base")
    for variant in ("mjcf", "urdf"):
        h1 = load_robot(ROOT / "tests" / "robots" / f"unitree_h1_2_{variant}.toml")
        # the MJCF config puts the wrist position first (as `robot init` does for its short wrist pitch)
        levels = (("wrist_position",), ("wrist_orientation",), ("elbow_position",)) if variant == "mjcf" else \
            SolverConfig().levels
        assert h1.config.solver == replace(SolverConfig(), levels=levels) and h1.nq == 14
    # one default for collision avoidance: off in the schema and SolverOptions(); a robot's config turns it
    # on (Ruina does, issue 13), the option overrides
    assert SolverOptions().collision is False and SolverOptions.from_robot(ruina).collision is True
    assert SolverOptions.from_robot(ruina, collision=False).collision is False
    # levels: data of [solver], checked at load, the paper's order by default
    assert SolverOptions.from_robot(ruina).levels == (("wrist_position", "wrist_orientation"), ("elbow_position",))


def test_docs_list_every_key_of_the_schema():
    """docs/robots.md's key table is the schema's: every key documented, every documented key real."""
    from motionc.robot.config import markdown_table, schema_rows

    doc = (ROOT / "docs" / "robots.md").read_text()
    documented = set(re.findall(r"^\| `([^`]+)` \|", doc, flags=re.M))
    keys = {r[0] for r in schema_rows()}
    assert documented == keys, (sorted(keys - documented), sorted(documented - keys))
    assert markdown_table() in doc, "docs/robots.md: regenerate the table with `python -m motionc.robot.config`"


def test_schema_keys_are_the_keys_the_bundled_config_uses():
    """Every key of ruina's robot.toml is in the schema (it parses), and its sections are the schema's."""
    from motionc.robot.config import parse_config

    data = tomllib.loads((RUINA / "robot.toml").read_text())
    cfg = parse_config(data, RUINA / "robot.toml")
    assert cfg.limits["left_wrist_yaw"].velocity == 25.0 and cfg.joint_limit("left_elbow", "jerk") == 20000.0


# --- joint maps --------------------------------------------------------------------------------------

MAP = ROOT / "motionc" / "sources" / "skeletons" / "motionc.toml"
MAP_CASES = [
    ("unknown-key", lambda t: "detects = []\n" + t, "detects", "did you mean 'detect'"),
    ("unknown-role", lambda t: t.replace("left_elbow =", "left_elbw ="), "", "left_elbw"),
    ("number-for-name", lambda t: t.replace('left_elbow = "l_forearm"', "left_elbow = 3"), "joints.left_elbow",
     "joint name"),
    ("left-and-right", lambda t: t.replace('right_wrist = "r_hand"', 'right_wrist = "l_hand"'), "", "left and a right"),
    ("same-joint-twice", lambda t: t.replace('left_elbow = "l_forearm"', 'left_elbow = "l_upperarm"'),
     "joints.left_elbow", "must differ"),
    ("detect-not-list", lambda t: re.sub(r"^detect = .*$", "detect = 'pelvis'", t, flags=re.M), "detect", ""),
]


@pytest.fixture(scope="module")
def map_runs(tmp_path_factory):
    return run_cases(tmp_path_factory.mktemp("maps"), {cid: change(MAP.read_text()) for cid, change, *_ in MAP_CASES},
                     "map.toml", "--joint-map")


@pytest.mark.parametrize("cid, key, words", [(c[0], c[2], c[3]) for c in MAP_CASES], ids=[c[0] for c in MAP_CASES])
def test_bad_joint_map_is_refused(map_runs, cid, key, words):
    jm, out, r = map_runs[cid]
    _refused(r, jm, key, out, words)


# --- scenes ------------------------------------------------------------------------------------------

def _sphere(i: int, centre="[2.0, 1.5, 0.0]", radius="0.05", extra="") -> str:
    return f'[[obstacle]]\nname = "s{i}"\ntype = "sphere"\ncentre = {centre}\nradius = {radius}\n{extra}'


SCENE_CASES = [
    ("bool-radius", _sphere(0, radius="true"), "obstacle[0].radius", "positive number"),
    ("nan-centre", _sphere(0, centre="[nan, 0.0, 0.0]"), "obstacle[0].centre", "finite"),
    ("unknown-key", _sphere(0, extra="radious = 0.1\n"), "obstacle[0].radious", "did you mean"),
    ("unknown-top-key", "d_saf = 0.01\n" + _sphere(0), "d_saf", "did you mean 'd_safe'"),
    ("key-of-other-type", _sphere(0, extra="to = [0.0, 0.0, 0.0]\n"), "obstacle[0].to", ""),
    ("too-many", "".join(_sphere(i) for i in range(1000)), "", "at most"),
    ("sphere-around-robot", _sphere(0, centre="[0.0, 0.0, 0.3]", radius="5.0"), "obstacle[0]", "no motion"),
    ("inside-the-base", _sphere(0, centre="[0.0, 0.0, -0.5]", radius="0.1"), "obstacle[0]", "fixed geom 'platform'"),
    ("holds-a-shoulder", _sphere(0, centre="[0.0, 0.25, 0.55]", radius="0.06"), "obstacle[0]", "left shoulder"),
    ("d_safe-above-influence", "d_safe = 0.2\n" + _sphere(0), "d_safe", "d_influence"),
]


@pytest.fixture(scope="module")
def scene_runs(tmp_path_factory):
    return run_cases(tmp_path_factory.mktemp("scenes"), {cid: text for cid, text, *_ in SCENE_CASES}, "scene.toml",
                     "--scene", "--frames", "0:30")


@pytest.mark.parametrize("cid, key, words", [(c[0], c[2], c[3]) for c in SCENE_CASES],
                         ids=[c[0] for c in SCENE_CASES])
def test_bad_scene_is_refused(scene_runs, cid, key, words):
    scene, out, r = scene_runs[cid]
    _refused(r, scene, key, out, words)


def test_bad_map_and_scene_in_a_fresh_process(tmp_path):
    (tmp_path / "out").mkdir()
    out = tmp_path / "out" / "o.h5"
    jm = tmp_path / "map.toml"
    jm.write_text(MAP_CASES[0][1](MAP.read_text()))
    _refused(run("compile", str(CLIP), "--joint-map", str(jm), "-o", str(out)), jm, "detects", out)
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENE_CASES[0][1])
    _refused(run("compile", str(CLIP), "--scene", str(scene), "-o", str(out)), scene, "obstacle[0].radius", out)


# --- fuzzing -----------------------------------------------------------------------------------------

def test_fuzz_configs_and_scenes_briefly():
    """A few seconds of tests/fuzz_config.py (make fuzz runs it longer): no findings."""
    sys.path.insert(0, str(ROOT / "tests"))
    from fuzz_config import fuzz

    res = fuzz(4.0, seed=11)
    for kind, (n, findings) in res.items():
        assert n > 20, (kind, n)
        assert not findings, findings[0]


def _schema_scalars():
    from dataclasses import fields, is_dataclass
    from typing import get_type_hints

    from motionc.robot.config import RobotConfig

    out = []
    for f in fields(RobotConfig):
        hint = get_type_hints(RobotConfig).get(f.name)
        if is_dataclass(hint) and f.name != "arms":
            out += [(f.name, g.name) for g in fields(hint)]
    return out


def test_any_toml_value_at_any_key_is_parsed_or_refused_naming_it():
    """hypothesis: any TOML value at any key of a section gives a typed config whose value is in range,
    or a MotioncError naming the file and that key - never another exception."""
    from dataclasses import fields as dc_fields

    from hypothesis import given, settings
    from hypothesis import strategies as st

    from motionc.errors import MotioncError
    from motionc.robot.config import parse_config

    base = tomllib.loads((RUINA / "robot.toml").read_text())
    scalar = st.one_of(st.booleans(), st.integers(min_value=-(2**63), max_value=2**63 - 1),
                       st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12))
    value = st.recursive(scalar, lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=6), c,
                                                                                      max_size=3), max_leaves=8)

    @settings(max_examples=150, deadline=None, database=None)
    @given(st.sampled_from(_schema_scalars()), value)
    def check(where, v):
        section, k = where
        data = {**base, section: {**base.get(section, {}), k: v}}
        try:
            cfg = parse_config(data, "fuzz.toml")
        except MotioncError as exc:
            assert exc.source == "fuzz.toml" and f"'{section}.{k}" in exc.message, exc
            return
        got = getattr(getattr(cfg, section), k)
        meta = next(f.metadata for f in dc_fields(type(getattr(cfg, section))) if f.name == k)
        if isinstance(got, float):
            assert got == got and abs(got) != float("inf")
        if meta.get("range") is not None and isinstance(got, int | float) and not isinstance(got, bool):
            assert got in meta["range"], (section, k, got)
        if meta.get("choices"):
            assert got in meta["choices"]

    check()
