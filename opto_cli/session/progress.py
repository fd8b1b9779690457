"""How far a session is and how long it has taken: the handovers done and still to run (the
fewest and the most, over every path the answers can take) and the time left at this run's
pace, shown with each question: the median handover's and the median answer's wall-clock time
(a pair's two handovers and its question), so one long prompt or one slow handover does not
swing it."""

from __future__ import annotations

import statistics
import time

from opto_cli.protocol import Protocol
from opto_cli.session.display import Progress
from opto_cli.session.plan import (
    Design,
    Records,
    effective_choices,
    practice_done,
    recorded_by,
)


def pair_shown(records: Records, name: str) -> bool:
    """Whether a pair of this parameter has been shown (its first comparison is in progress)."""
    return any(row.phase == "tuning" and row.parameter == name for row in records.handovers)


class Pace:
    """The session's progress and wall-clock time, this run and the earlier ones together."""

    def __init__(
        self, protocol: Protocol, design: Design, records: Records, earlier: float
    ) -> None:
        self.protocol = protocol
        self.design = design
        self.records = records
        self.started = time.monotonic()
        self.done_at_start = len(records.handovers)
        """The handovers the session held when this run began."""
        self._earlier = earlier
        """Wall-clock seconds of earlier runs of this session (pauses between runs left out)."""
        self._ranges: dict[str, tuple[int, int]] = {}  # Protocol.comparison_range, per parameter
        self._handovers: list[float] = []  # wall-clock seconds of each handover of this run
        self._questions: list[float] = []  # and of each question, from asked to answered

    def elapsed(self) -> float:
        return self._earlier + time.monotonic() - self.started

    def took(self, handover: bool, seconds: float) -> None:
        """A handover (or a question) of this run took `seconds` of wall-clock time."""
        (self._handovers if handover else self._questions).append(seconds)

    def progress(self) -> Progress:
        done = len(self.records.handovers)
        low, high = self.remaining()
        elapsed = self.elapsed()
        left = None
        if self._handovers:  # the typical handover and answer: one long wait moves neither
            handovers = (low + high) / 2
            questions = statistics.median(self._questions) if self._questions else 0.0
            left = statistics.median(self._handovers) * handovers + questions * handovers / 2
        return Progress(done, done + low, done + high, elapsed, left)

    def remaining(self) -> tuple[int, int]:
        """The fewest and the most handovers still to run after the question being asked (in
        every block still to finish, for a protocol with objects)."""
        if not self.design.objects:
            return self._remaining(self.records)
        spans = [self._remaining(self.records.of_object(name)) for name in self.design.objects]
        return sum(low for low, _ in spans), sum(high for _, high in spans)

    def _remaining(self, records: Records) -> tuple[int, int]:
        p = self.protocol
        if self.design.kind == "full":
            ran = {
                phase: practice_done(records, phase)[0]
                for phase in ("practice_before", "practice_after")
            }
            practice = max(p.practice_before - ran["practice_before"], 0) + max(
                p.practice_after - ran["practice_after"], 0
            )
            low = high = practice
            for name in p.steps:
                recorded = recorded_by(p, name)
                if any(row.parameter == recorded for row in records.tuned):
                    continue
                if name not in self._ranges:  # walks every answer path: once a session
                    self._ranges[name] = p.comparison_range(name)
                lo, hi = self._ranges[name]
                made = len(effective_choices(records.choices, recorded))
                asked = made + 1 if made or pair_shown(records, name) else made
                low += 2 * max(lo - asked, 0)
                high += 2 * max(hi - asked, 0)
        else:
            low = high = 0
        trials = len(p.evaluation.trials)
        answered = len({row.trial for row in records.evaluation})
        in_flight = sum(
            1
            for row in records.handovers
            if row.phase == "evaluation" and row.trial == answered + 1
        )
        left = 2 * (trials - answered) - min(in_flight, 2)
        return low + left, high + left
