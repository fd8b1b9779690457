"""What a running handover hears and says on a backend: the client's cancel, its progress, and
the arm's safety stops (`docs/robot-protocol.md`).

Apart from the package's interfaces so that what imports `opto_cli.robot` for its limits or types
(loading a protocol) does not build these.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field

from opto_cli.vocab import STOP_CODES


@dataclass(frozen=True)
class SafetyStop:
    """The robot is not safe to move: `code` one of `STOP_CODES` (`estop`, `protective_stop`,
    `controller_fault`: docs/robot-protocol.md says which is which), `detail` the robot's own
    words (shown to the experimenter and recorded)."""

    code: str
    detail: str = ""

    def __post_init__(self) -> None:
        if self.code not in STOP_CODES:
            raise ValueError(f"safety stop {self.code!r} is not one of {', '.join(STOP_CODES)}")


class SafetyStopError(Exception):
    """Raised by a backend's `run` when the arm stops for safety mid-handover."""

    def __init__(self, stop: SafetyStop) -> None:
        super().__init__(f"{stop.code}: {stop.detail}" if stop.detail else stop.code)
        self.stop = stop


@dataclass(eq=False)
class HandoverControl:
    """What a running handover can hear and say: `cancel` is set when the client cancels the
    handover or its connection drops (stop the arm: return outcome `cancelled`); `progress`
    tells the client which activity is under way (it keeps the line alive). Each is its own
    handover's (equal only to itself, so a server can keep the running ones in a set)."""

    cancel: threading.Event = field(default_factory=threading.Event)
    report: Callable[[str], None] = field(default=lambda activity: None)

    def cancelled(self) -> bool:
        return self.cancel.is_set()

    def progress(self, activity: str) -> None:
        self.report(activity)
