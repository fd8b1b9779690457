"""When the robot is not fit to go on (docs/robot-protocol.md): the rules that pause a session
after a failed handover, and the safety stop a paused session waits on until the experimenter
confirms the robot is clear."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from opto_cli.errors import OptoError
from opto_cli.robot import RejectedReplyError, Robot
from opto_cli.robot.types import HandoverRequest, HandoverResult
from opto_cli.rows import Handover
from opto_cli.session import storage
from opto_cli.session.start import unfinished
from opto_cli.vocab import RECOVERABLE_FAILURES


class RobotPauseError(Exception):
    """The robot is not fit to go on: the session pauses (the text says why)."""


def rejected_result(request: HandoverRequest) -> HandoverResult:
    """A handover whose result was refused: a failure; its measurements unknown (not kept)."""
    target = (request.params["x"], request.params["y"], request.params["z"])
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


RESUME_WITH = {"simulated": "--robot simulated", "manual": "--robot manual"}
"""How `--robot` names a robot of each backend kind, for a resume that must name it again (a
robot server's address is recorded in its run)."""


def check_same_robot(participant_dir: Path, kind: str, robot: Robot) -> None:
    """OptoError when the session to resume last ran on a robot of another kind than `robot`.

    `--robot` defaults to the simulated Sawyer, so a session started with `--robot manual` or a
    robot server and resumed without `--robot` would otherwise go on in simulation without a
    word, and its runs read manual, simulated. The same kind at another address (a server
    moved) is a new run of its own in `runs`, not refused."""
    pending = unfinished(participant_dir, kind)
    runs = pending[-1].meta.get("runs") if pending else None
    last = runs[-1] if isinstance(runs, list) and runs else None
    if not isinstance(last, Mapping):
        return
    was = str(last.get("backend") or "")
    if not was or was == robot.backend:
        return
    how = RESUME_WITH.get(was) or (
        f"--robot {last['address']}" if last.get("address") else f"the --robot of its {was} robot"
    )
    raise OptoError(
        f"{pending[-1].path.name} ran on {last.get('robot') or was} ({was}); this resume would go "
        f"on with {robot.name} ({robot.backend})",
        hint=f"Resume with {how}, the robot it ran on (or start a new session: --new-session).",
    )


def safety_stop(
    number: int, result: HandoverResult, rejected: RejectedReplyError | None
) -> dict[str, Any] | None:
    """session.json's `robot_stop` for handover `number`, when it ended in a safety stop: a
    stop code, a rejected result that stated one, or a failure the session cannot classify as
    recoverable, `cancelled` or `unknown`; None otherwise."""
    if rejected is not None:
        code, detail = rejected.stop, rejected.message
    elif result.failure in (None, *RECOVERABLE_FAILURES, *NOT_STOPS):
        code, detail = None, ""
    else:
        code, detail = result.failure, result.detail
    if code is None:
        return None
    return {"code": code, "detail": detail, "handover": number, "at": storage.now()}


NOT_STOPS = ("cancelled", "unknown", "rejected")
"""Failures that pause a session without a safety stop (the robot stopped it on request, or
cannot say how it ended; a refused result that stated no stop)."""


def check_robot(
    number: int,
    result: HandoverResult,
    rejected: RejectedReplyError | None,
    stop: Mapping[str, Any] | None,
    this_run: Sequence[Handover],
    pause_after_failures: int,
) -> None:
    """RobotPauseError after a failed handover that says the robot is not fit to go on: a
    safety stop (`stop`, already in session.json `robot_stop`), a rejected result, a stopped
    or unknown handover, or `pause_after_failures` recoverable failures in a row among this
    run's handovers (`this_run`; 0: never)."""
    if stop is not None:
        raise RobotPauseError(
            f"safety stop: {stop_text(stop)}; confirm the robot is clear before --resume"
        )
    if rejected is not None:
        raise RobotPauseError(f"the robot's result was rejected: {rejected.message}")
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
