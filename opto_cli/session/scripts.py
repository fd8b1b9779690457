"""What the experimenter reads aloud: before each phase (the protocol's scripts) and before
each tuned parameter, and how long that takes on a simulated session's clock."""

from __future__ import annotations

from opto_cli.protocol import Protocol

PHASE_TITLES = {
    "practice_before": "Practice before tuning",
    "tuning": "Tuning",
    "practice_after": "Practice at the tuned values",
    "evaluation": "Evaluation",
}


def parameter_script(protocol: Protocol, parameter: str) -> str:
    """What is read aloud before a parameter's tuning (a group's: each of its parameters')."""
    if parameter in protocol.groups:
        says = [protocol.parameters[n].say for n in protocol.groups[parameter].group]
        return f"We are now tuning, all at once, {', '.join(says[:-1])} and {says[-1]}."
    return f"We are now tuning {protocol.parameters[parameter].say}."


def reading_time(text: str, rate: float) -> float:
    """Seconds taken to read `text` aloud at `rate` words a minute (0 without a rate)."""
    return 60.0 * len(text.split()) / rate if rate > 0 else 0.0
