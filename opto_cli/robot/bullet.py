"""Importing pybullet quietly.

Its C library prints a build banner at import time (on stderr), and the GUI prints OpenGL
diagnostics (on stdout, which would corrupt `opto handover --gui --json`). These helpers move
such C-level output out of the way by redirecting the file descriptor itself.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib
import os
import sys
from collections.abc import Iterator
from types import ModuleType


def _flush_c_stdio() -> None:
    with contextlib.suppress(Exception):  # no C runtime to flush (e.g. Windows): nothing to do
        ctypes.CDLL(None).fflush(None)


def _has_fd(stream: object, fd: int) -> bool:
    try:
        return stream is not None and stream.fileno() == fd  # type: ignore[attr-defined]
    except (AttributeError, OSError, ValueError):
        return False


@contextlib.contextmanager
def redirect(fd: int, target: str | int) -> Iterator[None]:
    """Send everything written to file descriptor `fd` (C code included) to `target` for a
    while: a path (e.g. os.devnull) or another file descriptor."""
    if not _has_fd(sys.__stdout__ if fd == 1 else sys.__stderr__, fd):
        yield  # no real descriptor behind the stream (embedded, some test runners)
        return
    sys.stdout.flush()
    sys.stderr.flush()
    _flush_c_stdio()
    saved = os.dup(fd)
    opened = os.open(target, os.O_WRONLY) if isinstance(target, str) else None
    try:
        os.dup2(opened if opened is not None else int(target), fd)
        yield
    finally:
        _flush_c_stdio()
        os.dup2(saved, fd)
        os.close(saved)
        if opened is not None:
            os.close(opened)


def pybullet() -> ModuleType:
    """The pybullet module, imported without its build banner."""
    module = sys.modules.get("pybullet")
    if module is not None:
        return module
    with redirect(2, os.devnull):
        return importlib.import_module("pybullet")
