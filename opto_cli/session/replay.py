"""Whether a session's answers are what its plan would have recorded: pure, no I/O.

choices.csv holds each pair as it was shown, and the OA is a pure function of the choices, so
replaying a parameter's standing choices gives, at every row, the comparison and the pair that
row must name; tuned.csv's value is where the replay ends, and evaluation.csv's trials follow
from the tuned values and the session's seed. A row deleted or a value edited by hand breaks
that chain at a row this module names (issue 31: a resume refuses such a session, and the
analysis would read a tuned value the choices do not give).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path

from opto_cli import algorithm
from opto_cli.decimals import fmt
from opto_cli.protocol import Protocol
from opto_cli.rows import Choice
from opto_cli.session.plan import (
    Design,
    Records,
    evaluation_trials,
    standing_rows,
    tuned_values,
)
from opto_cli.vocab import CHOICES, EVALUATION, TUNED


@dataclass(frozen=True)
class Mismatch:
    """The first row that is not what the plan would have written: its table, its row number
    (1 = the first row under the header), and what was expected."""

    table: str
    row: int
    message: str

    def at(self, folder: Path) -> str:
        """The mismatch as the resume and the analysis report it: file, row, line, what."""
        return f"{folder / self.table}: row {self.row} (line {self.row + 1}): {self.message}"


def check(
    protocol: Protocol, records: Records, design: Design, seeded: bool = True
) -> Mismatch | None:
    """The first row of choices.csv, tuned.csv or evaluation.csv the session could not have
    written, or None when every row replays (each object's block on its own, for a protocol
    with objects: a row of an object no block names is one the plan could not have written).

    `seeded` False (the analysis): of an evaluation row, only what the choices give (its tuned
    value, and whether the answer named the tuned handover), not what the seed draws (the
    trials' order, the side shown, a move's direction), which sessions of earlier versions
    and the committed fixtures drew otherwise."""
    if not design.objects:
        return _block(protocol, records, design, None, seeded)
    written = (
        (CHOICES, [r.object for r in records.choices]),
        (TUNED, [r.object for r in records.tuned]),
        (EVALUATION, [r.object for r in records.evaluation]),
    )
    for table, objects in written:
        for row, held in enumerate(objects, start=1):
            if held not in design.objects:
                return Mismatch(
                    table,
                    row,
                    f"object {held!r} is not one of this session's blocks "
                    f"({', '.join(design.objects)})",
                )
    for name in design.objects:
        found = _block(protocol, records, design, name, seeded)
        if found is not None:
            return found
    return None


def _block(
    protocol: Protocol, records: Records, design: Design, block: str | None, seeded: bool
) -> Mismatch | None:
    """`check` of one object's block (`block`; None: the session without objects)."""
    if design.kind == "full":
        for name in protocol.order:
            found = _choices(protocol, records.choices, name, block)
            if found is not None:
                return found
        found = _tuned(protocol, records, block)
        if found is not None:
            return found
    if not seeded:
        return _evaluation_values(protocol, records, design, block)
    return _evaluation(protocol, records, design, block)


def _choices(
    protocol: Protocol, choices: Sequence[Choice], name: str, block: str | None
) -> Mismatch | None:
    spec = protocol.spec(name)
    standing: list[Choice] = []
    for row, choice in enumerate(choices, start=1):
        if choice.parameter != name or (block is not None and choice.object != block):
            continue
        where = f"{name}'s choices"
        if choice.action == "undo":
            last = standing[-1] if standing else None
            if last is None or _pair_of(last) != _pair_of(choice):
                said = "no standing choice" if last is None else _said(last)
                return Mismatch(
                    CHOICES, row, f"an undo of {_said(choice)}, but {where} stand at {said}"
                )
            standing.pop()
            continue
        state = algorithm.replay(spec, [c.choice for c in standing])
        if state.done:
            return Mismatch(
                CHOICES,
                row,
                f"a choice on comparison {choice.comparison} after {where} replay to a tuned "
                f"value ({fmt(state.result)}, after {state.comparisons} comparisons)",
            )
        o1, o2 = state.pair
        expected = (state.comparisons + 1, o1, o2)
        if (choice.comparison, choice.option_1, choice.option_2) != expected:
            return Mismatch(
                CHOICES,
                row,
                f"comparison {choice.comparison} of {fmt(choice.option_1)} and "
                f"{fmt(choice.option_2)}, but {where} replay to comparison {expected[0]} of "
                f"{fmt(o1)} and {fmt(o2)}",
            )
        chosen = None if choice.choice == 0 else (o1 if choice.choice == 1 else o2)
        if choice.chosen != chosen:
            return Mismatch(
                CHOICES,
                row,
                f"chosen {_text(choice.chosen)} for choice {choice.choice} of {fmt(o1)} and "
                f"{fmt(o2)}: expected {_text(chosen)}",
            )
        standing.append(choice)
    return None


def _tuned(protocol: Protocol, records: Records, block: str | None) -> Mismatch | None:
    held = records if block is None else records.of_object(block)
    for row, tuned in enumerate(records.tuned, start=1):
        if block is not None and tuned.object != block:
            continue
        if tuned.parameter not in protocol.parameters:
            return Mismatch(TUNED, row, f"{tuned.parameter!r} is not a parameter of the protocol")
        standing = [c.choice for c in standing_rows(held.choices, tuned.parameter)]
        state = algorithm.replay(protocol.spec(tuned.parameter), standing)
        if not state.done:
            return Mismatch(
                TUNED,
                row,
                f"{tuned.parameter} tuned to {fmt(tuned.value)}, but its choices have not "
                f"settled ({state.comparisons} comparisons)",
            )
        if (tuned.value, tuned.comparisons) != (state.result, state.comparisons):
            return Mismatch(
                TUNED,
                row,
                f"{tuned.parameter} tuned to {fmt(tuned.value)} after {tuned.comparisons} "
                f"comparisons, but its choices replay to {fmt(state.result)} after "
                f"{state.comparisons}",
            )
    return None


def _evaluation(
    protocol: Protocol, records: Records, design: Design, block: str | None
) -> Mismatch | None:
    if not records.evaluation:
        return None
    held = records if block is None else records.of_object(block)
    values = tuned_values(protocol, held, design)
    trials = {t.number: t for t in evaluation_trials(protocol, values, design.seed, block or "")}
    for row, answer in enumerate(records.evaluation, start=1):
        if block is not None and answer.object != block:
            continue
        trial = trials.get(answer.trial)
        if trial is None:
            return Mismatch(
                EVALUATION, row, f"trial {answer.trial}: the protocol has no such trial"
            )
        found = (
            answer.parameter,
            answer.tuned_value,
            answer.moved_value,
            answer.tuned_slot,
            answer.correct,
        )
        wanted = (
            trial.parameter,
            trial.tuned_value,
            trial.moved_value,
            trial.tuned_slot,
            answer.answer == trial.tuned_slot,
        )
        if found != wanted:
            return Mismatch(
                EVALUATION,
                row,
                f"trial {answer.trial} of {answer.parameter} (tuned {fmt(answer.tuned_value)}, "
                f"moved {fmt(answer.moved_value)}, tuned shown {answer.tuned_slot}, correct "
                f"{str(answer.correct).lower()}), but the tuned values and the seed give "
                f"{trial.parameter} (tuned {fmt(trial.tuned_value)}, moved "
                f"{fmt(trial.moved_value)}, tuned shown {trial.tuned_slot}, correct "
                f"{str(wanted[-1]).lower()})",
            )
    return None


def _evaluation_values(
    protocol: Protocol, records: Records, design: Design, block: str | None
) -> Mismatch | None:
    """`_evaluation` of what the choices give alone: each row's tuned value, and `correct`."""
    if not records.evaluation:
        return None
    values = tuned_values(protocol, records if block is None else records.of_object(block), design)
    for row, answer in enumerate(records.evaluation, start=1):
        if block is not None and answer.object != block:
            continue
        tuned = values.get(answer.parameter)
        correct = answer.answer == answer.tuned_slot
        if (answer.tuned_value, answer.correct) != (tuned, correct):
            given = "no tuned value" if tuned is None else f"tuned {fmt(tuned)}"
            return Mismatch(
                EVALUATION,
                row,
                f"trial {answer.trial} of {answer.parameter} (tuned {fmt(answer.tuned_value)}, "
                f"correct {str(answer.correct).lower()}), but its choices give {given}, correct "
                f"{str(correct).lower()} (answer {answer.answer}, tuned shown "
                f"{answer.tuned_slot})",
            )
    return None


def _pair_of(choice: Choice) -> tuple[int, Decimal, Decimal, int]:
    return (choice.comparison, choice.option_1, choice.option_2, choice.choice)


def _said(choice: Choice) -> str:
    return (
        f"choice {choice.choice} on comparison {choice.comparison} of {fmt(choice.option_1)} "
        f"and {fmt(choice.option_2)}"
    )


def _text(value: Decimal | None) -> str:
    return "nothing" if value is None else fmt(value)
