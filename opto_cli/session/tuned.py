"""The tuned-value step: a parameter's tuning finished, its value written to tuned.csv with
how it got there (comparisons, why it stopped, the handovers and the seconds it took); a
group's, one row per parameter of the group, each with the group's comparisons, handovers and
seconds."""

from __future__ import annotations

from opto_cli.algorithm import stochastic
from opto_cli.decimals import fmt
from opto_cli.session.display import Display
from opto_cli.session.log import SessionLog
from opto_cli.session.plan import WriteTuned
from opto_cli.vocab import TUNED

GROUP_READING = "stochastic"
"""tuned.csv `reading` of a group's parameters (`[oa.groups.NAME]`)."""


def write_tuned(log: SessionLog, display: Display, step: WriteTuned) -> None:
    """tuned.csv's row for `step`'s parameter (its seconds on the session clock: handovers,
    resets and answers), and the screen's line for it."""
    name, state = step.parameter, step.state
    records = log.block
    handovers = [
        row for row in records.handovers if row.phase == "tuning" and row.parameter == name
    ]
    recorded = state.spec.names[-1] if isinstance(state, stochastic.State) else name
    answered = [
        row.response_time
        for row in records.choices
        if row.parameter == recorded and row.response_time is not None
    ]
    reset = log.clock.reset
    seconds = sum(row.duration + reset for row in handovers) + sum(answered)
    if isinstance(state, stochastic.State):
        rows = [
            {
                "parameter": member,
                "value": fmt(value),
                "comparisons": state.comparisons,
                "stop_reason": state.stop_reason,
                "reading": GROUP_READING,
                "handovers": len(handovers),
                "seconds": seconds,
            }
            for member, value in state.result.items()
        ]
        log.write_together(TUNED, rows)
        for member, value in state.result.items():
            display.tuned(member, value, state.comparisons, str(state.stop_reason))
        return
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
