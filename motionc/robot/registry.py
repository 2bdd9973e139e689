"""Where robots are found and their `robot.toml` read: bundled names, folders, TOML paths.

Light (no numpy, no Pinocchio): a corpus rerun that skips every clip needs only the robot's name.
`motionc.robot.model.load_robot` builds the model from what `read_config` returns.
"""

from __future__ import annotations

import os
import re
import tomllib
from importlib.resources import files
from pathlib import Path

from motionc.errors import MotioncError
from motionc.robot.config import RobotConfig, key_line, parse_config

# bundled robots ship inside the package (package data), found through importlib.resources
MODELS_DIR = Path(str(files("motionc.robot").joinpath("bundled")))


def bundled_robots() -> list[str]:
    """Names of the robots shipped in `bundled/`."""
    if not MODELS_DIR.is_dir():
        return []
    return sorted(p.name for p in MODELS_DIR.iterdir() if (p / "robot.toml").is_file())


def resolve_config(spec: str | Path) -> Path:
    """The robot.toml of a bundled name, a folder or a TOML path (absolute)."""
    p = Path(spec)
    try:
        p.is_dir()
    except (OSError, ValueError):
        raise MotioncError("not a usable robot path (name too long or invalid)", str(spec)[:200]) from None
    if p.suffix == ".toml":
        if not p.is_file():
            raise MotioncError("robot config not found", p)
        return p.resolve()
    if p.is_dir():
        cfg = p / "robot.toml"
        if not cfg.is_file():
            raise MotioncError("robot folder has no robot.toml", p)
        return cfg.resolve()
    if (MODELS_DIR / str(spec) / "robot.toml").is_file():
        return (MODELS_DIR / str(spec) / "robot.toml").resolve()
    known = ", ".join(bundled_robots()) or "none"
    raise MotioncError(f"unknown robot (bundled robots: {known}; or give a folder or a .toml)", spec)


def with_key_line(exc: MotioncError, cfg_file: Path, text: str) -> MotioncError:
    """`exc` with the line of the key it names in `cfg_file`, when the file tells it."""
    m = re.search(r"'([A-Za-z0-9_.\[\]<>-]+)'", exc.message)
    if exc.source == str(cfg_file) and exc.line is None and m and (line := key_line(text, m.group(1))):
        return MotioncError(exc.message, cfg_file, line)
    return exc


def read_config(spec: str | Path) -> tuple[RobotConfig, Path, str]:
    """The parsed config of a robot, its file and its text. Raises MotioncError (file, key, line)."""
    cfg_file = resolve_config(spec)
    try:
        text = cfg_file.read_text()
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise MotioncError(f"malformed TOML: {exc}", cfg_file) from None
    except OSError as exc:
        raise MotioncError(f"cannot read the robot config: {exc.strerror}", cfg_file) from None
    try:
        return parse_config(data, cfg_file), cfg_file, text
    except MotioncError as exc:
        raise with_key_line(exc, cfg_file, text) from None


def robot_name(spec: str | Path) -> str:
    """The name a robot's outputs carry (its config's `name`, else its folder's), without loading the model."""
    cfg, cfg_file, _ = read_config(spec)
    return cfg.name or cfg_file.parent.name


def model_path(cfg: RobotConfig, cfg_file: Path) -> Path:
    """The model file a config names: `$VARS` expanded, relative to the config's folder (an absolute
    path stays as it is)."""
    return (cfg_file.parent / Path(os.path.expandvars(cfg.model))).resolve()


def require_mjcf(model_file: str | Path) -> None:
    """Validation replays the model in MuJoCo: an MJCF, or a URDF through MuJoCo's importer
    (`robot.mujoco_model`); anything else is refused (before any work is done)."""
    if Path(model_file).suffix.lower() not in (".xml", ".urdf"):
        raise MotioncError("validation needs an MJCF (.xml) or URDF (.urdf) model", model_file)
