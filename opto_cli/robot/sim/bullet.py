"""Importing pybullet quietly.

Its C library prints a build banner at import time (on stderr), and the GUI prints OpenGL
diagnostics and its own debug lines (on stdout and stderr: some 27 lines that would flood the
experimenter's console and corrupt `opto handover --gui --json`). These helpers move such
C-level output out of the way by redirecting the file descriptors themselves: the window's
goes to a log file (`window_log`), while Python's own output keeps its terminal.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

from opto_cli.outfolder import private_temp_folder

WINDOW_LOG = "pybullet-window.log"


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


def window_log() -> Path:
    """Where the pybullet window's own output goes: `<tmp>/opto-<uid>/pybullet-window.log`,
    appended to, one header line per window (nothing is written under ~). A folder of that
    name that is not this user's alone is not used: a fresh private one is made."""
    return private_temp_folder("opto-") / WINDOW_LOG


@contextlib.contextmanager
def c_output_to(path: Path) -> Iterator[None]:
    """Everything C code writes on descriptors 1 and 2 goes to `path` (appended) for a while;
    Python's `sys.stdout` and `sys.stderr` write on duplicates of the original descriptors, so
    the console (rich prints to them) and its prompts stay on the terminal."""
    if not (_has_fd(sys.__stdout__, 1) and _has_fd(sys.__stderr__, 2)):
        yield  # no real descriptors behind the streams (embedded, some test runners)
        return
    sys.stdout.flush()
    sys.stderr.flush()
    _flush_c_stdio()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        log = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        os.write(log, f"--- opto: a pybullet window opened (pid {os.getpid()})\n".encode())
    except OSError:  # no writable log: the window's chatter is dropped, never shown
        log = os.open(os.devnull, os.O_WRONLY)
    saved = {fd: os.dup(fd) for fd in (1, 2)}
    streams = sys.stdout, sys.stderr
    out = open(  # noqa: SIM115 - closed in finally
        saved[1], "w", encoding=streams[0].encoding, errors="replace", buffering=1, closefd=False
    )
    err = open(  # noqa: SIM115 - closed in finally
        saved[2], "w", encoding=streams[1].encoding, errors="replace", buffering=1, closefd=False
    )
    try:
        os.dup2(log, 1)
        os.dup2(log, 2)
        sys.stdout, sys.stderr = out, err
        yield
    finally:
        for stream in (out, err):
            with contextlib.suppress(Exception):
                stream.flush()
        _flush_c_stdio()
        sys.stdout, sys.stderr = streams
        for fd, copy in saved.items():
            os.dup2(copy, fd)
            os.close(copy)
        out.close()
        err.close()
        os.close(log)
