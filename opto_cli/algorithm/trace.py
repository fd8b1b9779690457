"""Walk the OA for one parameter of a protocol without a robot (`opto protocol trace`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from opto_cli import algorithm
from opto_cli.decimals import fmt, parse
from opto_cli.errors import OptoError
from opto_cli.protocol import Protocol


@dataclass(frozen=True)
class Trace:
    parameter: str
    reading: str
    state: algorithm.State

    def to_json(self) -> dict[str, Any]:
        return {
            "parameter": self.parameter,
            "reading": self.reading,
            "pairs": [[fmt(c.option_1), fmt(c.option_2), c.choice] for c in self.state.history],
            "result": fmt(self.state.result),
            "stop_reason": self.state.stop_reason,
        }


def parse_choices(text: str) -> list[int]:
    """`1,2,0,1` (spaces allowed) as a list of choices (0: no preference); OptoError naming
    the bad item."""
    items = [item.strip() for item in text.split(",")]
    out = []
    for i, item in enumerate(items, start=1):
        if item not in ("1", "2", "0"):
            raise OptoError(
                f"--choices: item {i} is {item!r}; each choice is 1, 2 or 0 (no preference)",
                hint="For example --choices 1,2,0,1",
            )
        out.append(int(item))
    return out


def trace(
    protocol: Protocol,
    parameter: str,
    *,
    reading: str | None = None,
    choices: str | None = None,
    ideal: str | None = None,
) -> Trace:
    """The complete walk for `choices` or for a participant whose ideal is `ideal`."""
    if parameter not in protocol.parameters:
        raise OptoError(
            f"unknown parameter {parameter!r}",
            hint=f"The protocol's parameters are: {', '.join(protocol.parameters)}.",
        )
    if reading is not None and reading not in algorithm.READINGS:
        raise OptoError(
            f"unknown reading {reading!r}", hint=f"Use one of: {', '.join(algorithm.READINGS)}."
        )
    if (choices is None) == (ideal is None):
        raise OptoError(
            "give exactly one of --choices and --ideal",
            hint="For example --choices 1,2,2,1 or --ideal 0.35",
        )
    spec = protocol.spec(parameter, reading)
    if ideal is not None:
        try:
            target = parse(ideal)
        except ValueError as exc:
            raise OptoError(f"--ideal: {exc}") from None
        return Trace(parameter, spec.reading, algorithm.walk_ideal(spec, target))
    assert choices is not None
    sequence = parse_choices(choices)
    state = algorithm.start(spec)
    for i, choice in enumerate(sequence, start=1):
        if state.done:
            raise OptoError(
                f"too many choices: the walk stopped after {state.comparisons} "
                f"({state.stop_reason}), but {len(sequence)} were given",
                hint=f"Drop the last {len(sequence) - i + 1}.",
            )
        state = state.choose(choice)
    if not state.done:
        o1, o2 = state.pair
        more = algorithm.fewest_to_finish(state)
        raise OptoError(
            f"too few choices: after {len(sequence)} the walk goes on with {fmt(o1)} vs "
            f"{fmt(o2)}; it needs at least {more} more",
            hint="Add the choices for the remaining pairs, or use --ideal VALUE.",
        )
    return Trace(parameter, spec.reading, state)
