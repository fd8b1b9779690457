"""The handover step: the robot runs the plan's values, handovers.csv and activities.csv
record what it did, and a failure is logged, shown, and checked against the robot's rules."""

from __future__ import annotations

import hashlib

from opto_cli.decimals import fmt
from opto_cli.protocol import Protocol
from opto_cli.robot import RejectedReplyError, Robot
from opto_cli.robot.types import HandoverRequest, HandoverResult
from opto_cli.session import storage
from opto_cli.session.display import Display
from opto_cli.session.failures import log_failure
from opto_cli.session.log import SessionLog
from opto_cli.session.plan import Design, RunHandover
from opto_cli.session.safety import check_robot, rejected_result
from opto_cli.simulation.participant import SimulatedParticipant
from opto_cli.vocab import ACTIVITIES, HANDOVERS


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
        timing = self.person.person_timing(step.values, key)
        started_at = storage.now()
        session = log.writer.path
        request = HandoverRequest(
            self.protocol.controls(step.values),
            timing,
            derive_seed(self.design.seed, key),
            f"{session.parent.name}/{session.name}/{key}",  # robot protocol 2: never run twice
        )
        rejected: RejectedReplyError | None = None
        try:
            result: HandoverResult = self.robot.handover_request(request)
        except RejectedReplyError as exc:  # it may have moved: recorded, never a success
            rejected = exc
            result = rejected_result(request)
        if clock.simulated and rejected is None:
            result = self.person.outcome(result, key)  # the participant's fumbles, the faults
        number = len(log.records.handovers) + 1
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
        log.write(HANDOVERS, self._row(step, number, result, rejected is None, started_at))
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
            log.writer,
            number,
            result,
            rejected,
            log.records.handovers[self.done_at_start :],
            0 if clock.simulated else int(self.protocol.robot.pause_after_failures),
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
        robot, a server without `measured`) or rejected, never the values set (data/README.md)."""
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
