"""When the robot is not fit to go on (docs/robot-protocol.md): the rules that pause a session
after a failed handover, and the safety stop a paused session waits on until the experimenter
confirms the robot is clear."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from opto_cli.errors import OptoError
from opto_cli.robot import RejectedReplyError
from opto_cli.robot.types import HandoverRequest, HandoverResult
from opto_cli.rows import Handover
from opto_cli.session import storage
from opto_cli.session.start import unfinished
from opto_cli.vocab import RECOVERABLE_FAILURES, SAFETY_STOPS


class RobotPauseError(Exception):
    """The robot is not fit to go on: the session pauses (the text says why)."""


def rejected_result(request: HandoverRequest) -> HandoverResult:
    """A handover whose result was refused: a failure; its measurements unknown (not kept)."""
    target = (request.params.x, request.params.y, request.params.z)
    return HandoverResult(
        success=False,
        failure="rejected",
        target=target,
        reached=target,
        peak_speed=0.0,
        release_force=0.0,
        duration=0.0,
    )


def robot_stop(participant_dir: Path, kind: str) -> dict[str, Any] | None:
    """The safety stop the participant's unfinished session paused on, if it did."""
    pending = unfinished(participant_dir, kind) if participant_dir.is_dir() else []
    stop = pending[-1].meta.get("robot_stop") if pending else None
    return stop if isinstance(stop, dict) else None


def stop_text(stop: Mapping[str, Any]) -> str:
    detail = f" ({stop['detail']})" if stop.get("detail") else ""
    return f"{stop.get('code')} at handover {stop.get('handover')}{detail}"


def check_robot_clear(participant_dir: Path, kind: str) -> None:
    """OptoError when the session to resume paused on a safety stop (nothing is confirmed)."""
    stop = robot_stop(participant_dir, kind)
    if stop is not None:
        raise OptoError(
            f"the session paused on a safety stop: {stop_text(stop)}; the experimenter must "
            "confirm that the robot is clear and safe to move before it moves again",
            hint="At a terminal --resume asks; a script passes --robot-clear.",
        )


def check_robot(
    writer: storage.SessionWriter,
    number: int,
    result: HandoverResult,
    rejected: RejectedReplyError | None,
    this_run: Sequence[Handover],
    pause_after_failures: int,
) -> None:
    """RobotPauseError after a failed handover that says the robot is not fit to go on: a
    safety stop (recorded in session.json `robot_stop`), a rejected result, a stopped or
    unknown handover, or `pause_after_failures` recoverable failures in a row among this run's
    handovers (`this_run`; 0: never)."""
    if rejected is not None:
        raise RobotPauseError(f"the robot's result was rejected: {rejected.message}")
    if result.failure in SAFETY_STOPS:
        stop = {
            "code": result.failure,
            "detail": result.detail,
            "handover": number,
            "at": storage.now(),
        }
        writer.update(robot_stop=stop)
        raise RobotPauseError(
            f"safety stop: {stop_text(stop)}; confirm the robot is clear before --resume"
        )
    if result.failure not in RECOVERABLE_FAILURES:  # cancelled, unknown
        detail = f" ({result.detail})" if result.detail else ""
        raise RobotPauseError(
            f"the robot reported handover {number} {result.failure}{detail}: the arm may have moved"
        )
    if pause_after_failures <= 0:
        return
    in_a_row = 0
    for row in reversed(this_run):
        if row.success:
            break
        in_a_row += 1
    if in_a_row >= pause_after_failures:
        raise RobotPauseError(
            f"{in_a_row} handovers failed in a row (the last: {result.failure}): check the "
            "robot and the object"
        )
