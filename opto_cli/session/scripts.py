"""What the experimenter reads aloud: before each phase (the protocol's scripts) and before
each tuned parameter, and how long that takes on a simulated session's clock."""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import date

from opto_cli.protocol import Protocol

PHASE_TITLES = {
    "practice_before": "Practice before tuning",
    "tuning": "Tuning",
    "practice_after": "Practice at the tuned values",
    "evaluation": "Evaluation",
}
FOLLOW_UP = "evaluation_followup"
"""`[script]`'s optional text read before an evaluation session on a later day than its tuning
(absent: the `evaluation` text, with a note to the experimenter)."""


def parameter_script(protocol: Protocol, parameter: str) -> str:
    """What is read aloud before a parameter's tuning (a group's: each of its parameters')."""
    if parameter in protocol.groups:
        says = [protocol.parameters[n].say for n in protocol.groups[parameter].group]
        return f"We are now tuning, all at once, {', '.join(says[:-1])} and {says[-1]}."
    return f"We are now tuning {protocol.parameters[parameter].say}."


def reading_time(text: str, rate: float) -> float:
    """Seconds taken to read `text` aloud at `rate` words a minute (0 without a rate)."""
    return 60.0 * len(text.split()) / rate if rate > 0 else 0.0


@dataclass(frozen=True)
class SessionScripts:
    """What a session reads aloud before each phase, and a note to the experimenter before one."""

    texts: Mapping[str, str]
    notes: Mapping[str, str] = field(default_factory=dict)


def session_scripts(protocol: Protocol, tuned_on: date | None, today: date) -> SessionScripts:
    """The protocol's texts, except an evaluation on a later day than the tuning it evaluates
    (`tuned_on`: the day of its last choice): `[script] evaluation_followup` when the protocol
    has one; else the `evaluation` text, which was written for the day of the tuning (the
    paper's says "the handover you chose today"), under a note naming the day to say instead.
    The paper's protocol keeps its text, and its sha256, as every recorded session names it."""
    texts = {p: t for p, t in protocol.scripts.items() if p != FOLLOW_UP}
    if tuned_on is None or tuned_on >= today:
        return SessionScripts(texts)
    later = protocol.scripts.get(FOLLOW_UP)
    if later is not None:
        return SessionScripts({**texts, "evaluation": later})
    text = texts.get("evaluation", "")
    days = (today - tuned_on).days
    ago = "yesterday" if days == 1 else f"{days} days ago"
    note = f"Follow-up: the handover was tuned on {tuned_on.isoformat()}, {ago}."
    if re.search(r"\btoday\b", text, re.IGNORECASE):
        note += ' The text was written for that day: say "that day" where it says "today".'
    return SessionScripts(texts, {"evaluation": note})
