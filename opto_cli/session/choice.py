"""What the screen says stands: the last choice (or evaluation answer) still counting, after a
resume, at a parameter's start and after an undo; and, resumed at a question, the pair shown
once more before it is asked."""

from __future__ import annotations

from typing import Any

from opto_cli.protocol import Protocol
from opto_cli.session.answers import NO_PREFERENCE
from opto_cli.session.display import Display, shown, shown_all
from opto_cli.session.log import SessionLog
from opto_cli.session.plan import (
    AskGroup,
    AskOwn,
    AskPair,
    Design,
    Records,
    next_step,
    standing_rows,
)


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
    group = name if name in protocol.groups else protocol.group_of(name)
    if group is not None:
        _show_group_choice(protocol, records, display, protocol.groups[group].group)
        return
    standing = standing_rows(records.choices, name)
    if standing and not any(row.parameter == name for row in records.tuned):
        chosen = standing[-1]
        display.choice(
            f"{chosen.choice} ({shown(name, chosen.chosen, protocol)})"
            if chosen.chosen is not None
            else NO_PREFERENCE
        )


def _show_group_choice(
    protocol: Protocol, records: Records, display: Display, members: tuple[str, ...]
) -> None:
    """A group's last standing choice: each of its parameters' chosen value."""
    standing = {name: standing_rows(records.choices, name) for name in members}
    if not standing[members[-1]] or any(r.parameter == members[-1] for r in records.tuned):
        return
    last = {name: rows[-1] for name, rows in standing.items() if rows}
    chosen = last[members[-1]]
    if chosen.chosen is None:
        display.choice(NO_PREFERENCE)
        return
    values = {name: row.chosen for name, row in last.items() if row.chosen is not None}
    display.choice(f"{chosen.choice} ({shown_all(values, protocol)})")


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
    if isinstance(step, AskPair | AskGroup):
        where = {"phase": "tuning", "parameter": step.parameter, "comparison": step.comparison}
    elif isinstance(step, AskOwn):
        where = {"phase": "evaluation", "parameter": step.trial.parameter}
        where["trial"] = step.trial.number
    else:
        return
    log.event("repeat", detail="shown again after the resume", **where)
    display.note("Resumed at the question: showing the pair again before asking.")
