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
