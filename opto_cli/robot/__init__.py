"""The robot side of a handover: the interfaces, and the simulated Sawyer behind them.

Three rooms: the backends (the simulated Sawyer in `sim`, `manual`, a remote server through
`remote`, a ROS arm), the wire protocol (`wire`, the client `remote`, the reference server
`server`), and the conformance check (`conformance`). A session drives a `Robot`; the reference
server hosts a `Backend` (any `Robot` becomes one through `RobotBackend`), which is where cancel,
the handover key, progress and the robot's safety state reach the arm.

Import this package freely: pybullet is loaded only when a robot is opened.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Protocol, Self

from opto_cli.errors import OptoError
from opto_cli.robot.config import RobotConfig
from opto_cli.robot.controls import PAPER

if TYPE_CHECKING:
    from opto_cli.robot.control import HandoverControl, SafetyStop
    from opto_cli.robot.types import Controls, HandoverRequest, HandoverResult, PersonTiming

__all__ = [
    "SIMULATED_SAWYER",
    "Backend",
    "ClosesOnExit",
    "KeyHolder",
    "RejectedReplyError",
    "Robot",
    "RobotBackend",
    "RobotConnectionError",
    "open_robot",
]


SIMULATED_SAWYER = "Sawyer (simulated, pybullet)"
"""The simulated Sawyer's name (`SimRobot.name`), as session.json records it."""


class RobotConnectionError(OptoError):
    """The robot server could not be reached, went away, timed out or broke the protocol.

    The session pauses on it (nothing of the handover in flight is kept) and resumes when the
    robot is back; it lives here, not with the TCP client, so the session needs no sockets."""


class PauseAtRobotError(Exception):
    """The experimenter paused at the robot's own prompt (the manual robot's `p`): the
    session pauses with nothing of this handover recorded, and `--resume` runs it again."""


class RejectedReplyError(RobotConnectionError):
    """A reply to a handover that came but cannot be its result (`field` names why: a speed
    above the cap, a reach far off the target, a reply of another type, id or key).

    The handover may have moved the arm: the session records it as a failed handover
    (`rejected`, the reason in events.csv) and pauses. `stop` is the safety stop the refused
    result stated (`wire.stop_code`: an e-stop with an impossible duration is still an e-stop),
    None when it stated none: with one, the pause is a safety stop's."""

    def __init__(self, message: str, field: str, stop: str | None = None) -> None:
        super().__init__(message, hint="Check the robot and its server, then --resume.")
        self.field = field
        self.stop = stop


@dataclass(frozen=True)
class KeyHolder:
    """Who keeps the record of the handover keys a robot is sent (robot protocol 2's `hello`):
    `record` `durable` (it survives a restart), `volatile` (it does not), `none` (no keys: a
    protocol-1 server) or `unknown` (the server does not say); `instance` the server's identity,
    fresh each time it starts ("" when it does not say)."""

    record: str
    instance: str = ""

    def shows(self, before: Mapping[str, Any], address: str) -> bool:
        """Whether a key sent to `before` (session.json `inflight`) is in this record: kept by
        a durable record at the same address both times, or by the same instance."""
        if self.instance and self.instance == before.get("instance"):
            return True
        return self.record == before.get("record") == "durable" and before.get("address") == address


class ClosesOnExit:
    """A robot's `with` block: leaving it closes the robot."""

    def close(self) -> None:
        """Release what the robot holds; safe to call twice."""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Robot(ClosesOnExit, ABC):
    """A robot that performs handovers, one call each; reusable for a whole session.

    The session's seam: every backend (the simulated Sawyer, a remote server, the manual
    robot, a test's fake) derives from it and implements `handover`; what a session asks of a
    robot besides (who it is, its workspace, what `runs` records of it, a keyed handover) is
    declared here, with the defaults of a robot that says no more of itself."""

    name: str
    """Who the robot is: session.json `robot`."""
    backend: str
    """What kind of robot it is: session.json `robot_backend` (simulated, tcp, manual)."""
    spec: str = ""
    """How `--robot` names it, for the command that resumes its session ("": the default)."""
    workspace_reply: Mapping[str, Any] = MappingProxyType({})
    """The workspace the robot states (`ranges`, `statement`); empty when it states none."""
    controls: tuple[str, ...] = PAPER
    """The controls it applies (`robot.controls.CONTROLS` names): a protocol that sets another
    is refused before its session starts. A robot that names none applies the paper's five."""
    control_ranges: Mapping[str, tuple[float, float]] = MappingProxyType({})
    """The (low, high) it states for its controls (robot protocol 3's `hello`): a protocol
    whose range for one is wider is refused, as for the workspace's `ranges`."""

    @abstractmethod
    def handover(self, params: Controls, person: PersonTiming, seed: int) -> HandoverResult:
        """Run one handover. The result depends only on the arguments and the robot's config."""

    def handover_request(self, request: HandoverRequest) -> HandoverResult:
        """Run `request`; a robot that takes the session's key for it (a remote one) sends it."""
        return self.handover(request.params, request.person, request.seed)

    def key_holder(self) -> KeyHolder | None:
        """Who keeps the record of the keys this robot is sent; None for a robot in this
        process (the simulated Sawyer, the manual one), which no key reaches."""
        return None

    def provenance(self) -> dict[str, Any]:
        """What session.json `runs` records of the robot for a run (a measuring robot that
        records its timeline, unless it says otherwise)."""
        return {
            "backend": self.backend,
            "robot": self.name,
            "measured": True,
            "capabilities": ["timeline", "measured"],
        }


class Backend(Protocol):
    """What the reference server (`opto robot serve`, `RobotServer`) hosts: one arm.

    `run` performs one handover and returns its result; it may raise `SafetyStopError` (the arm
    stopped for safety), or return a result whose failure is a safety stop. It should watch
    `control.cancel` and stop the arm when it is set. `safety` is the arm's state before a
    handover: a `SafetyStop` when it may not move (the server then answers without moving it),
    None when it may. The server calls `run` for one handover at a time.

    `stops_mid_handover` says whether `run` stops the arm when `control.cancel` is set while it
    moves: the server's answer to a cancel says `stopping` only then (`finishing` otherwise, in
    version 3), so a client is never told the arm stops when it goes on."""

    stops_mid_handover: bool

    def run(self, request: HandoverRequest, control: HandoverControl) -> HandoverResult: ...

    def safety(self) -> SafetyStop | None: ...


class RobotBackend:
    """Any `Robot` as a `Backend`: it cannot be stopped mid-handover (the simulated Sawyer runs
    one in well under a second headless), so a cancel before the start is all it hears."""

    stops_mid_handover = False

    def __init__(self, robot: Robot) -> None:
        self.robot = robot

    def run(self, request: HandoverRequest, control: HandoverControl) -> HandoverResult:
        if control.cancelled():
            return cancelled_result(request.params)
        # the object travels (the simulated Sawyer holds it); the key stays the server's own
        return self.robot.handover_request(replace(request, key=""))

    def safety(self) -> SafetyStop | None:
        return None


def cancelled_result(params: Controls, detail: str = "cancelled before it began") -> HandoverResult:
    """The result of a handover stopped before anything moved."""
    from opto_cli.robot.types import HandoverResult

    target = (params["x"], params["y"], params["z"])
    return HandoverResult(
        success=False,
        failure="cancelled",
        target=target,
        reached=target,
        peak_speed=0.0,
        release_force=0.0,
        duration=0.0,
        detail=detail,
    )


def stopped_result(params: Controls, stop: SafetyStop) -> HandoverResult:
    """The result of a handover a safety stop ended (or kept from starting)."""
    return replace(cancelled_result(params, stop.detail), failure=stop.code)  # type: ignore[arg-type]


def unknown_result(params: Controls, detail: str) -> HandoverResult:
    """The result of a handover whose end the robot does not know (asked again after a crash)."""
    return replace(cancelled_result(params, detail), failure="unknown")


def open_robot(
    config: RobotConfig = RobotConfig(), gui: bool = False, pull: str = "stepped"
) -> Robot:
    """Load the simulated Sawyer scene: headless pybullet (as fast as it goes) unless `gui`.

    With `gui` a pybullet window opens and every handover is paced to real time; while it is
    open, output on file descriptor 1 goes to stderr, because the window prints its OpenGL
    diagnostics there. Loading takes well under a second headless; the robot is meant to be
    reused for every handover of a session, and each handover starts from the same state.
    Raises OptoError when the configuration's fixed poses are out of reach, a value makes no
    sense, or no display is available for the window. `pull="extrapolated"` computes the end of
    each pull rather than stepping it (for sweeps: opto_cli.robot.sim).
    """
    from opto_cli.robot.sim import SimRobot

    return SimRobot(config, gui=gui, pull=pull)
