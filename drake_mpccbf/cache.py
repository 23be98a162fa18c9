"""The user's cache folder: built kernel tables and compiled code, never inside the installed package.

The folder is ``$DRAKE_MPCCBF_CACHE`` if set, else ``$XDG_CACHE_HOME/drake_mpccbf``, else
``~/.cache/drake_mpccbf``; subfolders are created on demand (``kernels/``: the tables `drake-mpccbf kernels`
builds; ``numba/``: the compiled viability query). ``compiled`` is numba's ``njit`` with its on-disk cache in
``numba/``; where that cannot be written it compiles in memory (a few seconds per process) and warns once.
"""

from __future__ import annotations

import contextlib
import functools
import os
import tempfile
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path

ENVIRONMENT = "DRAKE_MPCCBF_CACHE"


class CacheWarning(UserWarning):
    """The cache folder cannot be written: code is compiled in memory in every process (shown once)."""


def cache_root() -> Path:
    """The cache folder (not created) [folder]; OSError when neither it nor a home folder is set."""
    chosen = os.environ.get(ENVIRONMENT, "")
    if chosen:
        return Path(chosen).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    if os.path.isabs(xdg):  # the XDG spec: a relative value is ignored
        return Path(xdg) / "drake_mpccbf"
    try:
        return Path.home() / ".cache" / "drake_mpccbf"
    except RuntimeError as error:  # no HOME and no passwd entry
        raise OSError(f"no cache folder ({error}): set {ENVIRONMENT}") from error


def cache_folder(*parts: str) -> Path:
    """A subfolder of the cache folder, e.g. ``cache_folder("kernels")`` (not created) [folder]."""
    return cache_root().joinpath(*parts)


def why_unwritable(*, folder: Path | None = None) -> str | None:
    """None where ``folder`` (default: the cache folder) can be written, else why not (the error met): it is
    created if missing, then a file made and deleted in it (the only check that also holds for root, and on a
    read-only mount)."""
    try:
        folder = cache_root() if folder is None else folder
        folder.mkdir(parents=True, exist_ok=True)
        handle, name = tempfile.mkstemp(prefix=".probe-", dir=folder)
        os.close(handle)
        os.unlink(name)
    except OSError as error:
        return f"{type(error).__name__}: {error.strerror or error}"
    return None


def _numba_folder() -> Path | None:
    """Where numba caches our compiled functions, or None (with the warning) where it cannot be written."""
    try:
        folder = cache_folder("numba")
    except OSError as error:
        return _in_memory("(none)", str(error), stacklevel=4)
    reason = why_unwritable(folder=folder)
    return folder if reason is None else _in_memory(str(folder), reason, stacklevel=4)


_warned: list[str] = []  # one warning per process, however many functions are compiled


def _in_memory(folder: str, reason: str, stacklevel: int) -> None:
    """Warn (once) that compiled code is not cached; ``stacklevel`` points the warning at the decorated function."""
    if not _warned:
        _warned.append(folder)
        warnings.warn(
            f"drake_mpccbf: cannot write the cache folder {folder} ({reason}): the viability query is compiled in "
            f"memory, a few seconds in every process; set {ENVIRONMENT} to a writable folder to cache it",
            CacheWarning,
            stacklevel=stacklevel,
        )


@contextlib.contextmanager
def _numba_cache_dir(folder: Path) -> Iterator[None]:
    """numba's user-provided cache folder for the decorations inside, and the user's own setting after.

    numba picks a function's cache locator when it is decorated; with ``config.CACHE_DIR`` set the first
    locator it tries is the one that writes there (else it writes beside the module, into the package).
    Setting it for our decorations only leaves every other library's numba caching as the user set it."""
    from numba.core import config

    saved = {name: getattr(config, name) for name in ("CACHE_DIR", "CACHE_LOCATOR_CLASSES") if hasattr(config, name)}
    config.CACHE_DIR = str(folder)
    if "CACHE_LOCATOR_CLASSES" in saved:
        config.CACHE_LOCATOR_CLASSES = ""  # numba's own order, whose first locator reads CACHE_DIR
    try:
        yield
    finally:
        for name, value in saved.items():
            setattr(config, name, value)


def compiled(function: Callable | None = None, **options) -> Callable:
    """``numba.njit(cache=True, **options)`` with the cache in ``cache_folder("numba")``; in memory
    (``cache=False``) where that folder cannot be written. Use as ``@compiled`` or ``@compiled(...)``."""
    if function is None:
        return functools.partial(compiled, **options)
    import numba

    folder = _numba_folder()
    if folder is None:
        return numba.njit(cache=False, **options)(function)
    with _numba_cache_dir(folder):
        dispatcher = numba.njit(cache=True, **options)(function)
    where = dispatcher.stats.cache_path
    if where is None or not Path(where).resolve().is_relative_to(folder.resolve()):
        # numba fell through to its next locator (our subfolder could not be made), which writes beside the
        # module: compile in memory instead, so nothing is ever written into the package
        _in_memory(str(folder), f"numba could not use it, chose {where}", stacklevel=3)
        return numba.njit(cache=False, **options)(function)
    return dispatcher
