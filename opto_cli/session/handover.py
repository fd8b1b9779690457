"""The handover step: the robot runs the plan's values, handovers.csv and activities.csv
record what it did, and a failure is logged, shown, and checked against the robot's rules."""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from opto_cli.decimals import fmt
from opto_cli.protocol import Protocol
from opto_cli.robot import RejectedReplyError, Robot, unknown_result
from opto_cli.robot.types import HandoverRequest, HandoverResult
from opto_cli.session import storage
from opto_cli.session.display import Display
from opto_cli.session.failures import log_failure
from opto_cli.session.log import SessionLog
from opto_cli.session.plan import Design, RunHandover
from opto_cli.session.safety import NOT_STOPS, check_robot, rejected_result, safety_stop
from opto_cli.simulation.participant import SimulatedParticipant
from opto_cli.vocab import ACTIVITIES, HANDOVERS


def robot_key(meta: Mapping[str, Any], session: Path, key: str) -> str:
    """The key a robot server gets for a handover (robot protocol 2: never run twice).

    The session's segment carries the session's random `id`, so two studies' `P01/S1` never
    share a key in one server's record (a journal outlives a study); sessions from before the
    id have none."""
    token = meta.get("id")
    name = f"{session.name}-{token}" if isinstance(token, str) and token else session.name
    return f"{session.parent.name}/{name}/{key}"


def echoed(request: HandoverRequest, result: HandoverResult) -> bool:
    """A success whose peak speed and release force are exactly the V_max and F_min asked: an
    echo, not a measurement (no sensor reads the set point to the last bit). Its measurements
    are not recorded; the client refuses the third such success in a row (`RemoteRobot`), and
    the two before it then stand recorded without them."""
    asked = request.params
    return result.success and (result.peak_speed, result.release_force) == (
        asked["v_max"],
        asked["f_min"],
    )


def derive_seed(seed: int, key: str) -> int:
    """A 31-bit seed for one handover or question, from the session's seed and its identity."""
    return int(hashlib.sha256(f"{seed}/{key}".encode()).hexdigest()[:8], 16) & 0x7FFFFFFF


class Handover:
    """Runs a `RunHandover` step on the robot and records it; RobotPauseError when the robot
    is not fit to go on (the handover is recorded first: --resume shows the pair again)."""

    def __init__(
        self,
        protocol: Protocol,
        design: Design,
        log: SessionLog,
        display: Display,
        person: SimulatedParticipant,
        robot: Robot,
        measured: bool,
        done_at_start: int,
    ) -> None:
        self.protocol = protocol
        self.design = design
        self.log = log
        self.display = display
        self.person = person
        self.robot = robot
        self.measured = measured
        """Whether the robot measures speed, force and position (`runs`)."""
        self.done_at_start = done_at_start
        """The handovers recorded before this run (failures in a row count from there)."""

    def __call__(self, step: RunHandover) -> None:
        key = step.key.text()
        log, clock = self.log, self.log.clock
        self.display.handover(step, self.protocol)
        person = self.person.holding(step.object)
        timing = person.person_timing(step.values, key)
        started_at = storage.now()
        session = log.writer.path
        sent = robot_key(log.meta, session, key)
        was = log.meta.get("inflight")
        request = HandoverRequest(
            self.protocol.controls(step.values),
            timing,
            derive_seed(self.design.seed, key),
            sent,
            resent=isinstance(was, dict) and was.get("robot_key") == sent,
            payload=self.protocol.objects[step.object].payload() if step.object else None,
        )
        holder = self.robot.key_holder()
        if holder is not None:  # before it is sent: a resume then knows what may have moved
            log.writer.update(
                inflight={
                    "key": key,
                    "robot_key": request.key,
                    "address": self.robot.spec,
                    "record": holder.record,
                    "instance": holder.instance,
                    "started_at": started_at,
                }
            )
        rejected: RejectedReplyError | None = None
        try:
            result: HandoverResult = self.robot.handover_request(request)
        except RejectedReplyError as exc:  # it may have moved: recorded, never a success
            rejected = exc
            result = rejected_result(request)
        number = len(log.records.handovers) + 1
        stop = safety_stop(number, result, rejected)
        if (
            clock.simulated
            and rejected is None
            and stop is None
            and result.failure not in NOT_STOPS
        ):
            result = person.outcome(result, key)  # the participant's fumbles, the faults
        if stop is not None:  # first: a kill before the row leaves the stop, never the reverse
            log.writer.update(robot_stop=stop)
        log.writer.append_many(
            ACTIVITIES,
            [
                {
                    "handover": number,
                    "agent": i.agent,
                    "activity": i.activity,
                    "start": i.start,
                    "end": i.end,
                }
                for i in result.timeline
            ],
        )
        kept = rejected is None and not echoed(request, result)
        log.write(HANDOVERS, self._row(step, number, result, kept, started_at))
        clock.seconds += float(storage.fmt_float(result.duration)) + clock.reset  # as resumed
        self.display.handover_done(step, result)
        if result.success:
            return
        note = rejected.message if rejected is not None else result.detail
        log_failure(log, log.records.handovers[-1], note)
        if step.key.phase in ("tuning", "evaluation"):
            why = "" if step.blind else f" ({result.failure})"  # blind: the summary says
            self.display.note(f"The handover failed{why}: the pair is shown again.")
        check_robot(
            number,
            result,
            rejected,
            stop,
            log.records.handovers[self.done_at_start :],
            0 if clock.simulated else int(self.protocol.robot.pause_after_failures),
        )

    def settle_lost(self, step: RunHandover) -> None:
        """On a resume: when `step` was in flight as the session stopped (session.json
        `inflight`, and no row of it) and the robot's server cannot show it has the key's
        record (a volatile record restarted, protocol 1, a server that does not say), record
        it as an `unknown` attempt: the plan then runs it again under a new key, and the old
        key is never sent to a server that would run it a second time."""
        log = self.log
        was = log.meta.get("inflight")
        holder = self.robot.key_holder()
        if not isinstance(was, dict) or holder is None or was.get("key") != step.key.text():
            return
        if holder.shows(was, self.robot.spec):
            return  # sent again: the record answers it (`repeated`), never a second run
        detail = (
            f"in flight when the session stopped; the robot server ({holder.record} record) "
            "cannot say how it ended, so it is not sent again"
        )
        result = unknown_result(self.protocol.controls(step.values), detail)
        number = len(log.records.handovers) + 1
        started_at = str(was.get("started_at") or storage.now())
        log.write(HANDOVERS, self._row(step, number, result, False, started_at))
        log.clock.seconds += log.clock.reset  # as after any handover (it took no known time)
        log_failure(log, log.records.handovers[-1], detail)
        self.display.note(
            f"Handover {number} was in flight when the session stopped: recorded as unknown "
            "(the robot server cannot say how it ended); it runs again as a new attempt."
        )

    def _row(
        self,
        step: RunHandover,
        number: int,
        result: HandoverResult,
        accepted: bool,
        started_at: str,
    ) -> dict[str, object]:
        """handovers.csv's row; speed, force and position empty when not measured (a manual
        robot, a server without `measured`), rejected or echoed (`accepted` false), never the
        values set (data/README.md)."""
        active = {"robot": 0.0, "person": 0.0}
        for i in result.timeline:
            if i.activity != "wait":
                active[i.agent] += i.end - i.start
        k = step.key
        return {
            "handover": number,
            "phase": k.phase,
            "parameter": k.parameter,
            "comparison": k.comparison,
            "trial": k.trial,
            "slot": k.slot,
            "attempt": k.attempt,
            **{name: fmt(step.values[name]) for name in self.protocol.parameters},
            "success": result.success,
            "failure": result.failure,
            "duration": result.duration,
            "sim_start": self.log.clock.seconds,
            **{
                name: value if self.measured and accepted else None
                for name, value in (
                    ("peak_speed", result.peak_speed),
                    ("release_force", result.release_force),
                    ("reached_x", result.reached[0]),
                    ("reached_y", result.reached[1]),
                    ("reached_z", result.reached[2]),
                )
            },
            "robot_active": active["robot"],
            "person_active": active["person"],
            "started_at": started_at,
        }
