"""The one exception type users see: a clear, one-line message naming the input at fault."""

from __future__ import annotations

from pathlib import Path


class MotioncError(Exception):
    """Bad input or an impossible request. The CLI prints `str(err)` on one line and exits 2.

    `source` is the file (or option) at fault, `line` a 1-based line number when known.
    """

    def __init__(self, message: str, source: str | Path | None = None, line: int | None = None):
        self.message = message
        self.source = str(source) if source is not None else None
        self.line = line
        super().__init__(self.__str__())

    def __str__(self) -> str:
        where = ""
        if self.source is not None:
            where = self.source + (f":{self.line}" if self.line is not None else "") + ": "
        return (where + self.message).replace("\n", " ")


def read_toml(path: str | Path, what: str) -> dict:
    """A TOML file's contents; a missing, unreadable or malformed file is one MotioncError naming it
    (`what`: e.g. "joint map")."""
    import tomllib

    path = Path(path)
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise MotioncError(f"{what} not found", path) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise MotioncError(f"malformed TOML: {exc}", path) from None
    except OSError as exc:  # a folder, no permission
        raise MotioncError(f"cannot read the {what}: {exc.strerror}", path) from None
