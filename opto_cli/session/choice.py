"""What the screen says stands: the last choice (or evaluation answer) still counting, after a
resume, at a parameter's start and after an undo; and, resumed at a question, the pair shown
once more before it is asked."""

from __future__ import annotations

from typing import Any

from opto_cli.protocol import Protocol
from opto_cli.session.answers import NO_PREFERENCE
from opto_cli.session.display import Display, shown
from opto_cli.session.log import SessionLog
from opto_cli.session.plan import AskOwn, AskPair, Design, next_step, standing_rows


def show_last_choice(
    protocol: Protocol, log: SessionLog, display: Display, parameter: str | None = None
) -> None:
    """After a resume (or at a parameter's start), the last standing choice, if any."""
    records = log.block
    phase = log.meta.get("phase")
    if phase == "evaluation" and records.evaluation:
        row = records.evaluation[-1]
        display.choice(f"handover {row.answer} (trial {row.trial})")
        return
    name = parameter or (records.choices[-1].parameter if records.choices else None)
    if name is None:
        return
    standing = standing_rows(records.choices, name)
    if standing and not any(row.parameter == name for row in records.tuned):
        chosen = standing[-1]
        display.choice(
            f"{chosen.choice} ({shown(name, chosen.chosen, protocol)})"
            if chosen.chosen is not None
            else NO_PREFERENCE
        )


def show_pair_again(
    protocol: Protocol, design: Design, log: SessionLog, display: Display, source: str
) -> None:
    """Resumed at a pair's question: a participant back from a break feels the pair once
    more before answering (a `repeat` event with no answer, so a scripted resume still
    reads on from its next line). Only at the keyboard: a file's or a simulated
    participant's answers do not forget."""
    if source != "keyboard":
        return
    step = next_step(protocol, log.records, design)
    log.object = step.object
    where: dict[str, Any]
    if isinstance(step, AskPair):
        where = {"phase": "tuning", "parameter": step.parameter, "comparison": step.comparison}
    elif isinstance(step, AskOwn):
        where = {"phase": "evaluation", "parameter": step.trial.parameter}
        where["trial"] = step.trial.number
    else:
        return
    log.event("repeat", detail="shown again after the resume", **where)
    display.note("Resumed at the question: showing the pair again before asking.")
