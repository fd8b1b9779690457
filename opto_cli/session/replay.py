"""Whether a session's answers are what its plan would have recorded: pure, no I/O.

choices.csv holds each pair as it was shown, and the OA is a pure function of the choices, so
replaying a parameter's standing choices gives, at every row, the comparison and the pair that
row must name; tuned.csv's value is where the replay ends, and evaluation.csv's trials follow
from the tuned values and the session's seed. A row deleted or a value edited by hand breaks
that chain at a row this module names (issue 31: a resume refuses such a session, and the
analysis would read a tuned value the choices do not give).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path

from opto_cli import algorithm
from opto_cli.algorithm import stochastic
from opto_cli.decimals import fmt
from opto_cli.protocol import Protocol
from opto_cli.rows import Choice, Evaluation, Tuned
from opto_cli.session.plan import (
    Design,
    Records,
    evaluation_trials,
    group_spec,
    tuned_values,
    tuning_state,
    unit_state,
)
from opto_cli.vocab import CHOICES, EVALUATION, HANDOVERS, TUNED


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
    protocol: Protocol,
    records: Records,
    design: Design,
    handovers: bool = True,
    seeded: bool = True,
) -> Mismatch | None:
    """The first row of choices.csv, tuned.csv, evaluation.csv or handovers.csv the session
    could not have written, or None when every row replays (each object's block on its own,
    for a protocol with objects: a row of an object no block names is one the plan could not
    have written).

    An evaluation row is the trial its number draws from the tuned values and the session's
    seed (`plan.evaluation_trials`: the trials' order, the side shown, a move's direction),
    the trials in order, none left out before the last. `handovers` False (the analysis,
    which reads no handovers here): handovers.csv is not replayed. `seeded` False (a session
    whose session.json says why its trials are not the seed's, `vocab.UNSEEDED`): of an
    evaluation row only what the choices give."""
    if not design.objects:
        return _block(protocol, records, design, None, handovers, seeded)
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
        found = _block(protocol, records, design, name, handovers, seeded)
        if found is not None:
            return found
    return None


class _Units:
    """Where each parameter's and group's standing choices (a block's rows) lead, each
    replayed once however many rows of tuned.csv, evaluation.csv and handovers.csv ask."""

    def __init__(self, protocol: Protocol, held: Records, seed: int, block: str) -> None:
        self.protocol, self.held, self.seed, self.block = protocol, held, seed, block
        self._parameters: dict[str, algorithm.State] = {}
        self._groups: dict[str, stochastic.State] = {}

    def parameter(self, name: str) -> algorithm.State:
        """`plan.tuning_state` of the parameter `name`."""
        if name not in self._parameters:
            self._parameters[name] = tuning_state(self.protocol, self.held, name)
        return self._parameters[name]

    def group(self, name: str) -> stochastic.State:
        """`plan.unit_state` of the group `name`."""
        if name not in self._groups:
            state = unit_state(self.protocol, self.held, name, self.seed, self.block)
            assert isinstance(state, stochastic.State)  # a group's (`unit_state`)
            self._groups[name] = state
        return self._groups[name]

    def unit(self, name: str) -> algorithm.State | stochastic.State:
        """`plan.unit_state` of `name` (a parameter, or a group of `protocol.steps`)."""
        return self.group(name) if name in self.protocol.groups else self.parameter(name)

    def tuned_values(self, design: Design) -> dict[str, Decimal]:
        """`plan.tuned_values` of the block, from these states."""
        return tuned_values(self.protocol, self.held, design, self.block, self.unit)


def _block(
    protocol: Protocol,
    records: Records,
    design: Design,
    block: str | None,
    handovers: bool,
    seeded: bool,
) -> Mismatch | None:
    """`check` of one object's block (`block`; None: the session without objects)."""
    held = records if block is None else records.of_object(block)
    units = _Units(protocol, held, design.seed, block or "")
    if design.kind == "full":
        for name in protocol.steps:
            if name in protocol.groups:
                found = _group_choices(protocol, records.choices, name, design.seed, block)
            else:
                found = _choices(protocol, records.choices, name, block)
            if found is not None:
                return found
        found = _tuned(protocol, records, units, block)
        if found is not None:
            return found
    found = _evaluation(protocol, records, design, units, block, seeded)
    if found is not None or not handovers:
        return found
    return _handovers(protocol, records, design, units, block)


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


def _group_choices(
    protocol: Protocol, choices: Sequence[Choice], name: str, seed: int, block: str | None
) -> Mismatch | None:
    """A group's choices: one row per parameter of the group for each answer, the same
    comparison, action and choice, each naming its parameter's values of the pair the group's
    standing choices lead the stochastic reading to."""
    members = protocol.groups[name].group
    spec = group_spec(protocol, name, seed, block or "")
    rows = {
        member: [
            (row, choice)
            for row, choice in enumerate(choices, start=1)
            if choice.parameter == member and (block is None or choice.object == block)
        ]
        for member in members
    }
    last = members[-1]
    standing: list[Choice] = []
    for i, (row, choice) in enumerate(rows[last]):
        answer = (choice.comparison, choice.action, choice.choice)
        for member in members[:-1]:
            if i >= len(rows[member]) or _answer(rows[member][i][1]) != answer:
                return Mismatch(
                    CHOICES,
                    row,
                    f"{_said(choice)} of group {name}, but {member} has no such row before it "
                    "(a group's answer is a row per parameter)",
                )
        if choice.action == "undo":
            if not standing or _pair_of(standing[-1]) != _pair_of(choice):
                said = _said(standing[-1]) if standing else "no standing choice"
                return Mismatch(
                    CHOICES, row, f"an undo of {_said(choice)}, but group {name} stands at {said}"
                )
            standing.pop()
            continue
        state = stochastic.replay(spec, [c.choice for c in standing])
        if state.done or choice.comparison != state.comparisons + 1:
            return Mismatch(
                CHOICES,
                row,
                f"a choice on comparison {choice.comparison} of group {name}, but its choices "
                f"replay to {'a tuned value' if state.done else state.comparisons + 1}",
            )
        o1, o2 = state.pair
        for member in members:
            at, c = rows[member][i]
            if (c.option_1, c.option_2) != (o1[member], o2[member]):
                return Mismatch(
                    CHOICES,
                    at,
                    f"{member} {fmt(c.option_1)} and {fmt(c.option_2)} on comparison "
                    f"{c.comparison} of group {name}, but its choices replay to "
                    f"{fmt(o1[member])} and {fmt(o2[member])}",
                )
        standing.append(choice)
    extra = [rows[m][len(rows[last])] for m in members[:-1] if len(rows[m]) > len(rows[last])]
    if extra:
        row, choice = min(extra)
        return Mismatch(
            CHOICES, row, f"{_said(choice)} of group {name}, but {last} has no row for it"
        )
    return None


def _answer(choice: Choice) -> tuple[int, str, int]:
    return (choice.comparison, choice.action, choice.choice)


def _tuned(
    protocol: Protocol, records: Records, units: _Units, block: str | None
) -> Mismatch | None:
    for row, tuned in enumerate(records.tuned, start=1):
        if block is not None and tuned.object != block:
            continue
        if tuned.parameter not in protocol.parameters:
            return Mismatch(TUNED, row, f"{tuned.parameter!r} is not a parameter of the protocol")
        group = protocol.group_of(tuned.parameter)
        if group is not None:
            found = _group_tuned(units.group(group), group, row, tuned)
            if found is not None:
                return found
            continue
        state = units.parameter(tuned.parameter)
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


def _group_tuned(state: stochastic.State, group: str, row: int, tuned: Tuned) -> Mismatch | None:
    """A tuned.csv row of a group's parameter: where the group's standing choices end
    (`state`)."""
    if not state.done:
        return Mismatch(
            TUNED,
            row,
            f"{tuned.parameter} tuned to {fmt(tuned.value)}, but group {group}'s choices have "
            f"not settled ({state.comparisons} comparisons)",
        )
    value = state.result[tuned.parameter]
    if (tuned.value, tuned.comparisons) != (value, state.comparisons):
        return Mismatch(
            TUNED,
            row,
            f"{tuned.parameter} tuned to {fmt(tuned.value)} after {tuned.comparisons} "
            f"comparisons, but group {group}'s choices replay to {fmt(value)} after "
            f"{state.comparisons}",
        )
    return None


def _evaluation(
    protocol: Protocol,
    records: Records,
    design: Design,
    units: _Units,
    block: str | None,
    seeded: bool = True,
) -> Mismatch | None:
    """Each evaluation row is the next trial (none left out, none twice), the one the seed
    draws (`seeded` False: only its tuned value and `correct`, what the choices give). That a
    complete session holds them all the analysis checks (`rules.check_complete`)."""
    if not records.evaluation:
        return None
    values = units.tuned_values(design)
    trials = {t.number: t for t in evaluation_trials(protocol, values, design.seed, block or "")}
    at = 0  # the last trial so far
    for row, answer in enumerate(records.evaluation, start=1):
        if block is not None and answer.object != block:
            continue
        trial = trials.get(answer.trial)
        if trial is None:
            return Mismatch(
                EVALUATION, row, f"trial {answer.trial}: the protocol has no such trial"
            )
        if answer.trial != at + 1:
            return Mismatch(
                EVALUATION,
                row,
                f"trial {answer.trial} after "
                + (f"trial {at}" if at else "the evaluation's start")
                + f": the session runs trial {at + 1} next",
            )
        at = answer.trial
        if not seeded:
            found_values = _evaluation_values(values, answer, row)
            if found_values is not None:
                return found_values
            continue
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
    values: Mapping[str, Decimal], answer: Evaluation, row: int
) -> Mismatch | None:
    """An evaluation row's tuned value and `correct` against what the choices give."""
    tuned = values.get(answer.parameter)
    correct = answer.answer == answer.tuned_slot
    if (answer.tuned_value, answer.correct) == (tuned, correct):
        return None
    given = "no tuned value" if tuned is None else f"tuned {fmt(tuned)}"
    return Mismatch(
        EVALUATION,
        row,
        f"trial {answer.trial} of {answer.parameter} (tuned {fmt(answer.tuned_value)}, "
        f"correct {str(answer.correct).lower()}), but its choices give {given}, correct "
        f"{str(correct).lower()} (answer {answer.answer}, tuned shown {answer.tuned_slot})",
    )


PHASES = ("practice_before", "tuning", "practice_after", "evaluation")
"""A session's phases in the order it runs them."""


def _handovers(
    protocol: Protocol, records: Records, design: Design, units: _Units, block: str | None
) -> Mismatch | None:
    """Each handover ran at the values its phase gives: practice before tuning at the practice
    values, a tuning handover at the parameters tuned before it and one option of a pair its
    comparison showed (after an undo, any pair the OA gave there), practice after at the tuned
    values, an evaluation handover at its trial's (a value edited by hand was run over)."""
    held = units.held
    tuned = units.tuned_values(design)
    practice = protocol.practice_values()
    trials = {t.number: t for t in evaluation_trials(protocol, tuned, design.seed, block or "")}
    shown = {
        name: (
            _group_pairs(protocol, held.choices, name, design.seed, block)
            if name in protocol.groups
            else _shown_pairs(protocol, held.choices, name)
        )
        for name in protocol.steps
    }
    settled = len({t.parameter for t in held.tuned}) == len(protocol.order)
    reached = (0, 0)  # the furthest phase (and tuned parameter) a handover was at so far
    for row, handover in enumerate(records.handovers, start=1):
        if block is not None and handover.object != block:
            continue
        tuning = handover.phase == "tuning" and handover.parameter in protocol.steps
        at = (
            PHASES.index(handover.phase) if handover.phase in PHASES else reached[0],
            protocol.steps.index(handover.parameter) if tuning else 0,
        )
        what = f"a {handover.phase} handover" + (f" of {handover.parameter}" if tuning else "")
        if at < reached:
            then = PHASES[reached[0]]
            if then == "tuning":
                then += f" of {protocol.steps[reached[1]]}"
            return Mismatch(HANDOVERS, row, f"{what} after the session's {then}")
        if handover.phase == "practice_after" and not settled:
            return Mismatch(HANDOVERS, row, f"{what} before every parameter was tuned")
        reached = at
        free: tuple[str, ...] = ()  # the parameters the handover's pair varies
        options: set[tuple[Decimal, ...]] = set()
        if handover.phase == "practice_before":
            wanted = dict(practice)
        elif handover.phase == "practice_after":
            wanted = dict(tuned)
        elif handover.phase == "tuning" and handover.parameter in shown:
            before = protocol.steps[: protocol.steps.index(handover.parameter)]
            wanted = {**practice, **{q: tuned[q] for q in _members(protocol, before)}}
            free = _members(protocol, (handover.parameter,))
            pairs = shown[handover.parameter].get(handover.comparison or 0, set())
            options = {pair[(handover.slot or 1) - 1] for pair in pairs}
        elif handover.phase == "evaluation" and handover.trial in trials:
            trial = trials[handover.trial]
            wanted = {**tuned, trial.parameter: trial.values_by_slot[(handover.slot or 1) - 1]}
        else:
            where = handover.parameter or handover.trial
            return Mismatch(
                HANDOVERS, row, f"a {handover.phase} handover of {where}: the plan has none"
            )
        if free:
            values = tuple(handover.value(name) for name in free)
            if values not in options:
                said = " or ".join(sorted(_values(o) for o in options)) or "no pair"
                return Mismatch(
                    HANDOVERS,
                    row,
                    f"{'+'.join(free)} {_values(values)} at {handover.parameter}'s comparison "
                    f"{handover.comparison}, slot {handover.slot}: its choices showed {said} "
                    "there",
                )
        for name in protocol.parameters:
            value = handover.value(name)
            if name in free:
                continue
            if value != wanted[name]:
                return Mismatch(
                    HANDOVERS,
                    row,
                    f"{name} {fmt(value)} in a {handover.phase} handover, but the plan runs it "
                    f"at {fmt(wanted[name])}",
                )
    return None


def _members(protocol: Protocol, steps: Sequence[str]) -> tuple[str, ...]:
    """The parameters tuning `steps` sets: a parameter itself, a group its members."""
    out: list[str] = []
    for step in steps:
        out.extend(protocol.groups[step].group if step in protocol.groups else (step,))
    return tuple(out)


def _values(values: tuple[Decimal, ...]) -> str:
    return "/".join(fmt(v) for v in values)


Pair = tuple[tuple[Decimal, ...], tuple[Decimal, ...]]
"""A pair's two options, each the values of the parameters it varies (one, or a group's)."""


def _group_pairs(
    protocol: Protocol, choices: Sequence[Choice], name: str, seed: int, block: str | None
) -> dict[int, set[Pair]]:
    """Every pair group `name`'s stochastic reading put up at each comparison as its answers
    came and were undone (an answer is a row per member: the last member's rows stand for it)."""
    members = protocol.groups[name].group
    spec = group_spec(protocol, name, seed, block or "")

    def put_up(standing: list[int]) -> tuple[int, Pair] | None:
        state = stochastic.replay(spec, standing)
        if state.done:
            return None
        o1, o2 = state.pair
        return state.comparisons + 1, (tuple(o1[m] for m in members), tuple(o2[m] for m in members))

    return _put_up_as_answered(choices, members[-1], put_up)


def _shown_pairs(protocol: Protocol, choices: Sequence[Choice], name: str) -> dict[int, set[Pair]]:
    """Every pair the OA put up at each comparison of `name` as its choices came and were
    undone: the pair the standing choices lead to, after each row."""
    spec = protocol.spec(name)

    def put_up(standing: list[int]) -> tuple[int, Pair] | None:
        state = algorithm.replay(spec, standing)
        if state.done:
            return None
        o1, o2 = state.pair
        return state.comparisons + 1, ((o1,), (o2,))

    return _put_up_as_answered(choices, name, put_up)


def _put_up_as_answered(
    choices: Sequence[Choice],
    parameter: str,
    put_up: Callable[[list[int]], tuple[int, Pair] | None],
) -> dict[int, set[Pair]]:
    """The pair `put_up` gives (at its comparison) for the standing choices, before the first
    of `parameter`'s rows and after each, an undo taking the last standing choice back."""
    standing: list[int] = []
    out: dict[int, set[Pair]] = {}
    for k in range(len(choices) + 1):
        if k:
            choice = choices[k - 1]
            if choice.parameter != parameter:
                continue
            if choice.action == "undo":
                if standing:
                    standing.pop()
            else:
                standing.append(choice.choice)
        shown = put_up(standing)
        if shown is not None:
            out.setdefault(shown[0], set()).add(shown[1])
    return out


def _pair_of(choice: Choice) -> tuple[int, Decimal, Decimal, int]:
    return (choice.comparison, choice.option_1, choice.option_2, choice.choice)


def _said(choice: Choice) -> str:
    return (
        f"choice {choice.choice} on comparison {choice.comparison} of {fmt(choice.option_1)} "
        f"and {fmt(choice.option_2)}"
    )


def _text(value: Decimal | None) -> str:
    return "nothing" if value is None else fmt(value)
