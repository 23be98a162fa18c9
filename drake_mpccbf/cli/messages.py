"""What a command prints on stderr: one line, ``drake-mpccbf COMMAND: error: ...`` (or ``warning:``)."""

from __future__ import annotations

import contextlib
import sys
import warnings
from collections.abc import Iterator

PROG = "drake-mpccbf"


class UsageError(ValueError):
    """A bad argument or input found before the work starts; the message names the option or key."""


def one_line(text: str) -> str:
    """``text`` on one line (line breaks of every kind, as str.splitlines sees them, become spaces)."""
    return " ".join(part.strip() for part in str(text).splitlines() if part.strip())


def fail(command: str, error: BaseException | str) -> int:
    """Print ``error`` as the one line ``PROG COMMAND: error: ...`` on stderr; returns the exit code, 2."""
    print(f"{PROG} {command}: error: {one_line(str(error))}", file=sys.stderr)
    return 2


@contextlib.contextmanager
def warnings_as_lines(command: str) -> Iterator[None]:
    """Within: this package's warnings show as one line, ``PROG COMMAND: warning: ...``, without the file and line
    of the code that raised them (they say nothing to a user); other warnings as usual."""
    with warnings.catch_warnings():
        show = warnings.showwarning

        def line(message, category, *where):  # where: showwarning's filename, lineno and (optional) file, line
            if category.__module__.split(".")[0] != "drake_mpccbf":
                return show(message, category, *where)
            file = where[2] if len(where) > 2 else None
            print(f"{PROG} {command}: warning: {one_line(str(message))}", file=file or sys.stderr, flush=True)

        warnings.showwarning = line
        yield
