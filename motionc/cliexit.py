"""How the `motionc` command line ends: exit codes, one-line errors, signals, a closed stdout.

| code | when |
| ---: | --- |
| 0 | success |
| 1 | validation failed; or an internal error (a bug: one line, MOTIONC_DEBUG=1 for the traceback) |
| 2 | bad input or an impossible request (MotioncError: one line naming the file or option) |
| 130 | SIGINT (Ctrl-C): temporary files removed, outputs as they were or complete |
| 141 | stdout closed by its reader (`motionc inspect FILE | head -1`): ends quietly |
| 143 | SIGTERM: as SIGINT |
| 129 | SIGHUP (the terminal went away): as SIGINT |
"""

from __future__ import annotations

import errno
import os
import re
import signal
import sys
from pathlib import Path

import click

from motionc import fsio
from motionc.errors import MotioncError

MAX_LINE = 300
fsio.install_signal_handlers(armed=False)  # while the command line starts up: a signal ends it with 130/143


def _fail(exc: BaseException) -> None:
    msg = str(exc).splitlines()[0] if str(exc) else exc.__class__.__name__
    click.echo(f"motionc: error: {msg[:MAX_LINE]}", err=True)
    sys.exit(2)


# the file system refuses a path (permissions, read-only, full): bad input, not a bug (exit 2)
CANNOT_WRITE = {errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT, errno.ENOTDIR}
_TMP_NAME = re.compile(r"^\.(?P<name>.+)\.\d+-[0-9a-f]{8}(\.[^.]+)?" + re.escape(fsio.TMP_SUFFIX) + "$")


def shown_path(filename: str) -> str:
    """The output a temporary name (`fsio.tmp_path`) stands for; other names as they are."""
    p = Path(filename)
    m = _TMP_NAME.match(p.name)
    return str(p.parent / m.group("name")) if m else filename


def _usage(exc: click.UsageError) -> None:
    """A wrong option value, an unknown option or command, a missing argument (click's check): one line
    naming it, exit 2, as for any bad input (click itself prints usage, a hint and the error: 4 lines)."""
    if isinstance(exc, click.exceptions.NoArgsIsHelpError):  # `motionc` alone: the help, as click shows it
        exc.show()
        sys.exit(exc.exit_code)
    where = f" (see '{exc.ctx.command_path} --help')" if exc.ctx is not None else ""
    _fail(MotioncError(exc.format_message().rstrip(".") + where))


def _internal(exc: BaseException) -> None:
    """A bug: one line (MOTIONC_DEBUG=1 re-raises for the traceback), exit 1."""
    if os.environ.get("MOTIONC_DEBUG"):
        raise exc
    msg = (str(exc).strip().splitlines() or [type(exc).__name__])[-1]
    click.echo(f"motionc: internal error ({type(exc).__name__}): {msg[:MAX_LINE]} "
               "(set MOTIONC_DEBUG=1 for the traceback)", err=True)
    sys.exit(1)


def _stopped(exc: BaseException) -> None:
    """SIGINT (exit 130), SIGTERM (143) or SIGHUP (129): temporary files removed, one line, no traceback."""
    for s in fsio.SIGNALS:
        signal.signal(s, signal.SIG_IGN)  # a second signal must not interrupt the cleanup
    fsio.cleanup_all()
    code = fsio.exit_code(exc)
    what = {130: "interrupted (SIGINT)", 143: "terminated (SIGTERM)", 129: "terminated (SIGHUP)"}.get(code, "stopped")
    try:
        click.echo(f"motionc: {what}; temporary files removed", err=True)
    except OSError:  # SIGHUP: the terminal may be gone
        pass
    sys.exit(code)


def _broken_pipe() -> None:
    """The reader of stdout went away (`motionc inspect FILE | head -1`): end quietly, exit 141."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except OSError:
        pass
    fsio.cleanup_all()
    os._exit(141)  # 128 + SIGPIPE, as a tool killed by SIGPIPE; nothing left to flush


class MotioncGroup(click.Group):
    """Exit codes: 0 success, 1 validation failed (or an internal error: one line), 2 bad input
    (MotioncError: one line naming the file or option), 130 SIGINT, 143 SIGTERM, 141 stdout closed."""

    def main(self, *args, **kwargs):
        fsio.install_signal_handlers(armed=True)
        return super().main(*args, **kwargs)

    def make_context(self, *args, **kwargs):
        try:
            return super().make_context(*args, **kwargs)
        except click.UsageError as exc:  # the group's own options (a subcommand's: in `_invoke`)
            _usage(exc)

    def invoke(self, ctx):
        try:
            return self._invoke(ctx)
        except (KeyboardInterrupt, fsio.Terminated) as exc:
            _stopped(exc)
        except BrokenPipeError:
            _broken_pipe()

    def _invoke(self, ctx):
        try:
            try:
                rv = super().invoke(ctx)
            finally:
                sys.stdout.flush()
            fsio.check_signal()  # a signal whose exception some library swallowed still ends the run
            return rv
        except (KeyboardInterrupt, fsio.Terminated, BrokenPipeError):
            raise
        except MotioncError as exc:
            fsio.check_signal()
            _fail(exc)
        except SystemExit:
            fsio.check_signal()
            raise
        except click.UsageError as exc:
            _usage(exc)
        except (click.exceptions.Exit, click.exceptions.Abort, click.ClickException):
            raise
        except OSError as exc:
            fsio.check_signal()
            if exc.errno not in CANNOT_WRITE or not exc.filename:
                _internal(exc)
            _fail(MotioncError(str(exc.strerror or exc), shown_path(str(exc.filename))))
        except Exception as exc:  # a bug: still one line (MOTIONC_DEBUG=1 shows the traceback)
            fsio.check_signal()
            _internal(exc)
