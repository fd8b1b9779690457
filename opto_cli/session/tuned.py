"""The tuned-value step: a parameter's tuning finished, its value written to tuned.csv with
how it got there (comparisons, why it stopped, the handovers and the seconds it took)."""

from __future__ import annotations

from opto_cli.decimals import fmt
from opto_cli.session.display import Display
from opto_cli.session.log import SessionLog
from opto_cli.session.plan import WriteTuned
from opto_cli.vocab import TUNED


def write_tuned(log: SessionLog, display: Display, step: WriteTuned) -> None:
    """tuned.csv's row for `step`'s parameter (its seconds on the session clock: handovers,
    resets and answers), and the screen's line for it."""
    name, state = step.parameter, step.state
    records = log.block
    handovers = [
        row for row in records.handovers if row.phase == "tuning" and row.parameter == name
    ]
    answered = [
        row.response_time
        for row in records.choices
        if row.parameter == name and row.response_time is not None
    ]
    reset = log.clock.reset
    seconds = sum(row.duration + reset for row in handovers) + sum(answered)
    log.write(
        TUNED,
        {
            "parameter": name,
            "value": fmt(state.result),
            "comparisons": state.comparisons,
            "stop_reason": state.stop_reason,
            "reading": state.spec.reading,
            "handovers": len(handovers),
            "seconds": seconds,
        },
    )
    display.tuned(name, state.result, state.comparisons, str(state.stop_reason))
