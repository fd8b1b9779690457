"""What a session does next, derived from what it has recorded: pure, no I/O.

The runner asks `next_step(protocol, records, design)` before every action and does what it
says: run a handover, ask for a choice, write a tuned value, or finish. Because the answer is a
function of the recorded rows alone, a resumed session continues exactly where the killed one
stopped: the OA is rebuilt by replaying the effective choices, a handover without its row is
run again, and nothing is asked twice.
"""

from __future__ import annotations

import dataclasses
import functools
import random
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from decimal import Decimal
from typing import Any

from opto_cli import algorithm
from opto_cli.algorithm import stochastic
from opto_cli.decimals import fmt, parse
from opto_cli.protocol import Protocol
from opto_cli.rows import Choice, Evaluation, Event, Handover, Tuned
from opto_cli.session.undo import resolve_undo

MAX_FAILED_ATTEMPTS = 3
"""A pair whose handovers failed this many times in a row is asked about anyway."""


@dataclass(frozen=True)
class Records:
    """A session's rows so far, as typed records, per table (`opto_cli.rows`)."""

    handovers: Sequence[Handover] = ()
    choices: Sequence[Choice] = ()
    tuned: Sequence[Tuned] = ()
    evaluation: Sequence[Evaluation] = ()
    events: Sequence[Event] = ()

    def of_object(self, name: str) -> Records:
        """The rows of the block that hands over `name` (a protocol with objects)."""
        return Records(
            handovers=[row for row in self.handovers if row.object == name],
            choices=[row for row in self.choices if row.object == name],
            tuned=[row for row in self.tuned if row.object == name],
            evaluation=[row for row in self.evaluation if row.object == name],
            events=[row for row in self.events if row.object == name],
        )


@dataclass(frozen=True)
class HandoverKey:
    """Which handover this is; its text is what seeds the simulation and the person."""

    phase: str
    parameter: str = ""
    comparison: int | None = None
    trial: int | None = None
    slot: int | None = None
    attempt: int = 1
    object: str = ""
    """The block's object (a protocol with objects): its name begins the text."""

    def text(self) -> str:
        parts = [self.phase, self.parameter, self.comparison, self.trial, self.slot, self.attempt]
        text = "/".join("" if p is None else str(p) for p in parts)
        return f"{self.object}/{text}" if self.object else text


@dataclass(frozen=True)
class RunHandover:
    key: HandoverKey
    values: Mapping[str, Decimal]
    again: bool = False  # the pair was shown (or tried) before: `r`, or after a failure
    blind: bool = False
    """A blind evaluation's handover: nothing shown may tell it from the other of its pair."""

    @property
    def object(self) -> str:
        return self.key.object


@dataclass(frozen=True)
class AskPair:
    """Ask which of the pair the participant preferred (tuning)."""

    parameter: str
    comparison: int
    option_1: Decimal
    option_2: Decimal
    shown: int
    state: algorithm.State
    object: str = ""


@dataclass(frozen=True)
class AskGroup:
    """Ask which of the pair the participant preferred, a group's parameters moved together
    (`[oa.groups.NAME]`: the stochastic reading's reference against its new option)."""

    group: str
    comparison: int
    option_1: Mapping[str, Decimal]
    option_2: Mapping[str, Decimal]
    shown: int
    state: stochastic.State
    object: str = ""

    @property
    def parameter(self) -> str:
        """The group's name: where handovers.csv and events.csv name the tuned parameter."""
        return self.group


@dataclass(frozen=True)
class AskOwn:
    """Ask which handover of the pair was the participant's own (evaluation)."""

    trial: Trial
    shown: int
    object: str = ""


@dataclass(frozen=True)
class WriteTuned:
    """A parameter's tuning (or a group's: `parameter` its name) ended: its tuned.csv rows."""

    parameter: str
    state: algorithm.State | stochastic.State
    object: str = ""


@dataclass(frozen=True)
class Finished:
    object: str = ""


Step = RunHandover | AskPair | AskGroup | AskOwn | WriteTuned | Finished


@dataclass(frozen=True)
class Trial:
    """One evaluation trial, fixed by the protocol and the session's seed."""

    number: int
    parameter: str
    steps: Decimal
    tuned_value: Decimal
    moved_value: Decimal
    tuned_slot: int

    @property
    def values_by_slot(self) -> tuple[Decimal, Decimal]:
        if self.tuned_slot == 1:
            return (self.tuned_value, self.moved_value)
        return (self.moved_value, self.tuned_value)


@dataclass(frozen=True)
class Design:
    """What this session runs: the whole protocol, or only the evaluation of given values."""

    seed: int
    kind: str = "full"  # "full" | "evaluation"
    tuned: Mapping[str, Decimal] = field(default_factory=dict)  # for kind "evaluation"
    objects: tuple[str, ...] = ()
    """Each block's object, in this participant's order (session.json `objects`; empty: the
    protocol declares none, and the session is one block)."""
    tuned_by_object: Mapping[str, Mapping[str, Decimal]] = field(default_factory=dict)
    """For kind "evaluation" of a protocol with objects: each object's tuned values."""


def design_of(meta: Mapping[str, Any]) -> Design:
    """A session's design from its session.json (`meta`): seed, kind, its blocks' objects and
    the tuned values an evaluation session evaluates (by parameter, or by object and parameter
    for a protocol with objects)."""
    objects = tuple(str(name) for name in meta.get("objects") or ())
    seed, kind = int(meta["seed"]), str(meta.get("kind", "full"))
    tuned = meta.get("tuned") or {}
    if objects:
        by_object = {o: {n: parse(v) for n, v in values.items()} for o, values in tuned.items()}
        return Design(seed=seed, kind=kind, objects=objects, tuned_by_object=by_object)
    return Design(seed=seed, kind=kind, tuned={n: parse(v) for n, v in tuned.items()})


def standing_rows(choices: Sequence[Choice], parameter: str) -> list[Choice]:
    """The `choose` rows of `parameter` still in effect (`undo.resolve_undo`), in order."""
    rows = [row for row in choices if row.parameter == parameter]
    standing = resolve_undo(
        [parameter] * len(rows),
        [row.action for row in rows],
        [row.comparison for row in rows],
    )
    return [rows[pos] for pos in standing.positions]


def effective_choices(choices: Sequence[Choice], parameter: str) -> list[int]:
    """The choices that stand for `parameter`, which the OA replays."""
    return [row.choice for row in standing_rows(choices, parameter)]


def tuning_state(protocol: Protocol, records: Records, parameter: str) -> algorithm.State:
    return _replay(protocol.spec(parameter), tuple(effective_choices(records.choices, parameter)))


def recorded_by(protocol: Protocol, name: str) -> str:
    """The parameter whose choices.csv rows stand for `name`'s choices: a group's last (its
    rows are written in one write, one per parameter, the last one last), else `name`."""
    return protocol.groups[name].group[-1] if name in protocol.groups else name


def group_spec(protocol: Protocol, name: str, seed: int, block: str = "") -> stochastic.Spec:
    """The stochastic tuner of group `name` in a session: its proposals drawn from the
    session's seed, the group's name and the block's object."""
    where = f"{seed}/{block}/{name}" if block else f"{seed}/{name}"
    return protocol.stochastic_spec(where, protocol.groups[name])


def unit_state(
    protocol: Protocol, records: Records, name: str, seed: int, block: str = ""
) -> algorithm.State | stochastic.State:
    """Where the tuning of `name` (a parameter, or a group of `protocol.steps`) stands."""
    if name not in protocol.groups:
        return tuning_state(protocol, records, name)
    chosen = tuple(effective_choices(records.choices, recorded_by(protocol, name)))
    return _replay_group(group_spec(protocol, name, seed, block), chosen)


@functools.lru_cache(maxsize=256)
def _replay_group(spec: stochastic.Spec, choices: tuple[int, ...]) -> stochastic.State:
    return stochastic.replay(spec, choices)


@functools.lru_cache(maxsize=1024)
def _replay(spec: algorithm.Spec, choices: tuple[int, ...]) -> algorithm.State:
    """`algorithm.replay`, remembered: a session asks for each parameter's state at every step,
    and the OA is a pure function of the spec and the choices (its states are frozen)."""
    return algorithm.replay(spec, choices)


def tuned_values(
    protocol: Protocol,
    records: Records,
    design: Design,
    block: str = "",
    state_of: Callable[[str], algorithm.State | stochastic.State] | None = None,
) -> dict[str, Decimal]:
    """Practice values, overridden by every parameter tuned so far (or given, for evaluation).

    `state_of`: where a tuning unit (`unit_state`'s name) stands, when the caller has it
    already (the replay check replays each unit once); else `unit_state` of `records`."""
    values = protocol.practice_values()
    if design.kind == "evaluation":
        values.update(design.tuned_by_object[block] if block else design.tuned)
        return values
    for name in protocol.steps:
        if state_of is None:
            state = unit_state(protocol, records, name, design.seed, block)
        else:
            state = state_of(name)
        if not state.done:
            break
        if isinstance(state, stochastic.State):
            values.update(state.result)
        else:
            values[name] = state.result
    return values


def evaluation_trials(
    protocol: Protocol, tuned: Mapping[str, Decimal], seed: int, block: str = ""
) -> list[Trial]:
    """The evaluation's trials: each moves one parameter toward its range's centre.

    The order (when the protocol shuffles), where the tuned handover is shown (when random),
    and the direction of a move from the exact centre come from the session's seed (and the
    block's object, so that each object's evaluation draws its own).
    """
    rng = random.Random(f"{seed}/{block}/evaluation" if block else f"{seed}/evaluation")
    specs = list(protocol.evaluation.trials)
    if protocol.evaluation.shuffle:
        rng.shuffle(specs)
    trials = []
    for number, spec in enumerate(specs, start=1):
        p = protocol.parameters[spec.parameter]
        tuned_value = tuned[spec.parameter]
        centre = p.midpoint
        if tuned_value < centre:
            direction = 1
        elif tuned_value > centre:
            direction = -1
        else:
            direction = 1 if rng.random() < 0.5 else -1
        moved = tuned_value + direction * spec.steps * p.step
        assert p.minimum <= moved <= p.maximum  # the protocol's steps fit half the range
        position = protocol.evaluation.position
        slot = rng.choice((1, 2)) if position == "random" else (1 if position == "first" else 2)
        trials.append(Trial(number, spec.parameter, spec.steps, tuned_value, moved, slot))
    return trials


def next_step(protocol: Protocol, records: Records, design: Design) -> Step:
    """The one thing the session does next: in a protocol with objects, the next step of the
    first block (in the participant's order) that is not finished, told its object."""
    if not design.objects:
        return _block_step(protocol, records, design)
    for name in design.objects:
        step = _block_step(protocol, records.of_object(name), design, name)
        if not isinstance(step, Finished):
            return _of_object(step, name)
    return Finished(design.objects[-1])


def _of_object(step: Step, name: str) -> Step:
    if isinstance(step, RunHandover):
        return dataclasses.replace(step, key=dataclasses.replace(step.key, object=name))
    return dataclasses.replace(step, object=name)


def _block_step(protocol: Protocol, records: Records, design: Design, block: str = "") -> Step:
    """The next step of one block (the whole session, for a protocol without objects)."""
    if design.kind == "full":
        step = _practice(protocol, records, "practice_before", protocol.practice_values())
        if step:
            return step
        # each unit replayed once a step: the values tuned so far are read from these
        states: dict[str, algorithm.State | stochastic.State] = {}
        for name in protocol.steps:
            state = states[name] = unit_state(protocol, records, name, design.seed, block)
            if state.done:
                written = recorded_by(protocol, name)
                if not any(row.parameter == written for row in records.tuned):
                    return WriteTuned(name, state)
                continue
            base = tuned_values(protocol, records, design, block, states.__getitem__)
            if isinstance(state, stochastic.State):
                return _group_tuning(protocol, records, design, name, state, block, base)
            return _tuning(protocol, records, name, state, base)
        values = tuned_values(protocol, records, design, block, states.__getitem__)
        step = _practice(protocol, records, "practice_after", values)
        if step:
            return step
    else:
        values = tuned_values(protocol, records, design, block)
    answered = {row.trial for row in records.evaluation}
    for trial in evaluation_trials(protocol, values, design.seed, block):
        if trial.number in answered:
            continue
        return _evaluation(records, values, trial, protocol.evaluation.blind)
    return Finished()


def phase_of(step: Step) -> str:
    if isinstance(step, RunHandover):
        return step.key.phase
    if isinstance(step, AskPair | AskGroup | WriteTuned):
        return "tuning"
    if isinstance(step, AskOwn):
        return "evaluation"
    return "done"


def _practice(
    protocol: Protocol, records: Records, phase: str, values: Mapping[str, Decimal]
) -> RunHandover | None:
    wanted = protocol.practice_before if phase == "practice_before" else protocol.practice_after
    done, failed = practice_done(records, phase)
    if done >= wanted:
        return None
    key = HandoverKey(phase, trial=done + 1, attempt=failed + 1)
    return RunHandover(key, dict(values), again=failed > 0)


def practice_done(records: Records, phase: str) -> tuple[int, int]:
    """A practice block's trials done, and the failed attempts in a row at the next: a failed
    practice handover is run again (issue 31.8: it counted as one of the five), and after
    MAX_FAILED_ATTEMPTS in a row its trial counts as done (as a pair's: never a trap)."""
    done = failed = 0
    for row in records.handovers:
        if row.phase != phase:
            continue
        failed = 0 if row.success else failed + 1
        if row.success or failed >= MAX_FAILED_ATTEMPTS:
            done, failed = done + 1, 0
    return done, failed


def _tuning(
    protocol: Protocol,
    records: Records,
    name: str,
    state: algorithm.State,
    base: Mapping[str, Decimal],
) -> Step:
    """The next step of a parameter's comparison; `base`: the values tuned before it (this
    block's), which every handover of the pair shows but for the parameter's own."""
    comparison = state.comparisons + 1
    o1, o2 = state.pair
    rows = _compared(records, name, comparison)
    spec = protocol.spec(name)
    repeats = _repeats(records, name, name, comparison, (o1, o2), lambda c: _pair(spec, c))
    slot_values = (o1, o2)
    # after an undo, this comparison may have been shown with another pair: those don't count
    showing = _showing(
        rows,
        needed=1 + repeats,
        belongs=lambda row: row.value(name) == slot_values[_slot(row) - 1],
    )
    if isinstance(showing, tuple):
        slot, attempt, again = showing
        values = {**base, name: slot_values[slot - 1]}
        key = HandoverKey("tuning", name, comparison, None, slot, attempt)
        return RunHandover(key, values, again)
    return AskPair(name, comparison, o1, o2, showing, state)


def _compared(records: Records, name: str, comparison: int) -> list[Handover]:
    """The tuning handovers run for `comparison` of `name` (a parameter or a group)."""
    return [
        row
        for row in records.handovers
        if row.phase == "tuning" and row.parameter == name and row.comparison == comparison
    ]


def _pair(spec: algorithm.Spec, choices: tuple[int, ...]) -> object:
    state = _replay(spec, choices)
    return None if state.done else state.pair


def _group_tuning(
    protocol: Protocol,
    records: Records,
    design: Design,
    name: str,
    state: stochastic.State,
    block: str,
    base: Mapping[str, Decimal],
) -> Step:
    """The next step of a group's comparison: its reference and new option, each a handover
    with every parameter of the group at that option's value (and the others at `base`)."""
    comparison = state.comparisons + 1
    o1, o2 = state.pair
    rows = _compared(records, name, comparison)
    spec = group_spec(protocol, name, design.seed, block)

    def pair_after(chosen: tuple[int, ...]) -> object:
        replayed = _replay_group(spec, chosen)
        return None if replayed.done else replayed.pair

    member = recorded_by(protocol, name)
    repeats = _repeats(records, name, member, comparison, (o1, o2), pair_after)
    slot_values = (o1, o2)
    showing = _showing(
        rows,
        needed=1 + repeats,
        belongs=lambda row: all(row.value(n) == v for n, v in slot_values[_slot(row) - 1].items()),
    )
    if isinstance(showing, tuple):
        slot, attempt, again = showing
        values = {**base, **slot_values[slot - 1]}
        key = HandoverKey("tuning", name, comparison, None, slot, attempt)
        return RunHandover(key, values, again)
    return AskGroup(name, comparison, o1, o2, showing, state)


def _repeats(
    records: Records,
    name: str,
    member: str,
    comparison: int,
    pair: object,
    pair_after: Callable[[tuple[int, ...]], object],
) -> int:
    """How many `r`s were asked for `pair` at `comparison` of `name` (a parameter or a group;
    `member` the parameter whose choices stand for its choices, `pair_after` its pair after
    given choices, None once they end its tuning).

    An `r` asks for the pair on show when it was typed. After an undo the same comparison can
    come back with another pair (the undone choice answered the other way), and an `r` typed for
    the old pair is not one for the new. The undo events in events.csv cut the parameter's log
    into stretches with no undo inside; in each, the pair at a comparison is the OA's after the
    first comparison − 1 choices standing at the stretch's end (choices are only added within
    it), so each `r` is matched to the pair it was for. A session from before tuning undos were
    logged there is one stretch: the pair its choices stand at."""
    rows = [row for row in records.choices if row.parameter == member]
    undos = [i for i, row in enumerate(rows) if row.action == "undo"]
    pairs: dict[int, object] = {}
    stretch = 0
    count = 0
    for row in records.events:
        if row.parameter != name or row.phase not in ("tuning", ""):
            continue
        if row.event == "undo":
            stretch += 1
        elif row.event == "repeat" and row.comparison == comparison:
            if stretch not in pairs:
                end = undos[stretch] if stretch < len(undos) else len(rows)
                chosen = effective_choices(rows[:end], member)[: comparison - 1]
                pairs[stretch] = pair_after(tuple(chosen))
            count += pairs[stretch] == pair
    return count


def _evaluation(records: Records, values: Mapping[str, Decimal], trial: Trial, blind: bool) -> Step:
    rows = [
        row for row in records.handovers if row.phase == "evaluation" and row.trial == trial.number
    ]
    repeats = sum(
        1
        for row in records.events
        if row.event == "repeat" and row.phase == "evaluation" and row.trial == trial.number
    )
    showing = _showing(rows, needed=1 + repeats)
    if isinstance(showing, tuple):
        slot, attempt, again = showing
        shown_values = {**values, trial.parameter: trial.values_by_slot[slot - 1]}
        key = HandoverKey("evaluation", trial.parameter, None, trial.number, slot, attempt)
        return RunHandover(key, shown_values, again, blind)
    return AskOwn(trial, showing)


def _showing(
    rows: Sequence[Handover], needed: int, belongs: Callable[[Handover], bool] = lambda row: True
) -> tuple[int, int, bool] | int:
    """(slot, attempt, again) of the next handover of a pair, or how often it has been shown.

    A showing is an attempt whose two handovers both succeeded; an attempt stops at its first
    failure and the pair is shown again from slot 1. After MAX_FAILED_ATTEMPTS failed
    attempts in a row the pair counts as shown, so a target the robot cannot reach never
    traps the session. Attempts with a row that does not `belong` to this pair are passed over
    (attempt numbers still go up, so every handover of the session keeps its own key).
    """
    attempts: dict[int, dict[int, bool]] = {}
    foreign: set[int] = set()
    for row in rows:
        attempt = row.attempt
        attempts.setdefault(attempt, {})[_slot(row)] = row.success
        if not belongs(row):
            foreign.add(attempt)
    shown = 0
    failed_in_row = 0
    last = max(attempts, default=0)
    for attempt in sorted(attempts):
        if attempt in foreign:
            continue
        slots = attempts[attempt]
        if slots.get(1) and slots.get(2):
            shown += 1
            failed_in_row = 0
        elif False in slots.values():
            failed_in_row += 1
            if failed_in_row >= MAX_FAILED_ATTEMPTS:
                shown += 1
                failed_in_row = 0
    if shown >= needed:
        return shown
    tried = any(a not in foreign for a in attempts)
    if last and last not in foreign and attempts[last].get(1) and 2 not in attempts[last]:
        return (2, last, any(a not in foreign for a in attempts if a != last))
    return (1, last + 1, tried)


def _slot(row: Handover) -> int:
    """A pair's handover's slot (1 or 2: every tuning and evaluation row has one)."""
    if row.slot is None:
        raise ValueError(f"handover {row.handover} of a pair has no slot")
    return row.slot


def describe(values: Mapping[str, Decimal]) -> str:
    return ", ".join(f"{name}={fmt(value)}" for name, value in values.items())
