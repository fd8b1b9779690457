"""The session's signal guard: SIGINT, SIGTERM and SIGHUP pause a running session cleanly.

A signal must never cut a row in two, and once a session starts to pause or finish no later
signal may undo the stop: the message printed after it must be true of the files.
"""

from __future__ import annotations

import contextlib
import os
import signal
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

import opto_cli


class Interrupted(Exception):  # noqa: N818 - it is not an error
    """SIGTERM or SIGHUP: pause the session cleanly, as Ctrl-C does."""


class StopSignals:
    """SIGINT, SIGTERM and SIGHUP while a session runs: the first one stops it, no later one
    undoes the stop.

    Armed (while the session's loop runs), the first signal raises KeyboardInterrupt (SIGINT)
    or `Interrupted`, which pause the session; from then on, and from the moment the session
    starts to pause or finish on its own, every further signal is only counted (`later`): the
    pause row and `session.json` are written whole, and the message after them is true. A row
    being written (`deferred`) is never cut in two: a signal then waits for the row. Before it is
    armed (opening the session) a signal does what it did before the guard was installed.
    Signals are left alone outside the main thread, and so is one the process found ignored
    (`nohup`'s SIGHUP: a closed terminal does not pause a run meant to outlive it; a cohort
    worker's SIGINT, which the driver hears and passes on as SIGTERM).
    """

    def __init__(self) -> None:
        self.armed = False
        self.stopping = False
        self.later: list[str] = []
        self._previous: dict[int, Any] = {}
        self._depth = 0
        self._pending: int | None = None

    def arm(self) -> None:
        """The session's loop runs: from now a signal stops it. One that a handler noted
        before (`NOTED`: a cohort's worker, whose SIGTERM came while this session opened)
        stops it at once."""
        self.armed = True
        if NOTED and not self.stopping:
            self._stop(signal.Signals[NOTED[0]])

    def hold(self) -> None:
        """The session is ending (pause, finish, error): later signals are only counted."""
        self.stopping = True

    @contextmanager
    def deferred(self) -> Iterator[None]:
        """A signal that comes meanwhile takes effect once the block is done."""
        self._depth += 1
        try:
            yield
        finally:
            self._depth -= 1
        if not self._depth and self._pending is not None and not self.stopping:
            signum, self._pending = self._pending, None
            self._stop(signum)

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.stopping:
            self.later.append(signal.Signals(signum).name)
        elif not self.armed:
            self._as_before(signum, frame)
        elif self._depth:
            self._pending = self._pending or signum
        else:
            self._stop(signum)

    def _stop(self, signum: int) -> None:
        self.stopping = True
        STOPPED.append(signal.Signals(signum).name)
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise Interrupted(signal.Signals(signum).name)

    def _as_before(self, signum: int, frame: FrameType | None) -> None:
        previous = self._previous.get(signum, signal.SIG_DFL)
        if callable(previous):
            previous(signum, frame)
        elif previous != signal.SIG_IGN:  # the default: end the process as the signal does
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)

    def __enter__(self) -> StopSignals:
        self._previous = catch_stop_signals(self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        hold = self.stopping and opto_cli.HOLD_SIGNALS_AT_EXIT
        for sig, old in self._previous.items():
            signal.signal(sig, signal.SIG_IGN if hold else old)
        self._previous.clear()


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def catch_stop_signals(handler: Callable[[int, FrameType | None], None]) -> dict[int, Any]:
    """`handler` for each stop signal, the handlers it replaced by signal. One the process found
    ignored stays ignored (`nohup`'s SIGHUP, a cohort worker's SIGINT); outside the main thread
    nothing is caught. The rule of the session's guard and of the robot servers alike."""
    previous: dict[int, Any] = {}
    for sig in STOP_SIGNALS:
        with contextlib.suppress(ValueError):  # not in the main thread: leave signals alone
            if signal.getsignal(sig) != signal.SIG_IGN:
                previous[sig] = signal.signal(sig, handler)
    return previous


STOPPED: list[str] = []
"""The signals that stopped a session in this process (a cohort's worker then runs no more)."""
NOTED: list[str] = []
"""Stop signals a process noted instead of acting on (a cohort's worker, `engine._noted`): a
session that opens after one, or while one comes, pauses as soon as its loop starts."""
_guards: list[StopSignals] = []


@contextmanager
def stop_signals() -> Iterator[StopSignals]:
    """The session's signal guard (`StopSignals`), installed once however deeply nested: the
    CLI holds it over the session and the message after it, `run_session` over the session."""
    if _guards:
        yield _guards[-1]
        return
    with StopSignals() as guard:
        _guards.append(guard)
        try:
            yield guard
        finally:
            _guards.remove(guard)
