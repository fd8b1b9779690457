"""The readings that tune one parameter: the spec they start from, the comparison they record,
the state they share, and the walks over any of them.

`start(spec)` hands the spec to the module its reading names (`registry.PARAMETER`), imported
on first use; that module's `check(spec)` refuses a range the reading cannot take, so a `Spec`
that exists can be started.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable
from dataclasses import dataclass
from decimal import Decimal
from typing import Literal, Protocol

from opto_cli.algorithm import registry
from opto_cli.algorithm.tuner import NO_PREFERENCE, Choice, Reading, Tuner, fold

StopReason = Literal["converged", "same_choice"]


@dataclass(frozen=True)
class Spec:
    """What a tuner is built from: the range, the step, the reading and its stop rules."""

    minimum: Decimal
    step: Decimal
    maximum: Decimal
    reading: str = "inclusive"
    same_choice_limit: int = 4

    def __post_init__(self) -> None:
        if self.reading not in registry.PARAMETER:
            raise ValueError(
                f"unknown OA reading {self.reading!r}; expected one of {registry.READINGS}"
            )
        if not self.minimum < self.maximum:
            raise ValueError("the OA needs minimum < maximum")
        if self.step <= 0:
            raise ValueError("the OA needs a positive step")
        if self.same_choice_limit < 2:
            raise ValueError("same_choice_limit must be at least 2")
        registry.parameter_reading(self.reading).check(self)

    @functools.cached_property
    def midpoint(self) -> Decimal:
        """avg(L, H) of Algorithm 1: off the step grid when the range has an odd number of steps.
        Worked out once per spec (frozen): a walk asks for it at every choice."""
        return (self.minimum + self.maximum) / 2

    @functools.cached_property
    def doubles(self) -> tuple[float, float, float]:
        """Minimum, step and maximum as IEEE-754 doubles (`study-code-float`'s decisions),
        converted once per spec, not at every choice."""
        return float(self.minimum), float(self.step), float(self.maximum)

    @property
    def max_comparisons(self) -> int:
        """A bound no walk exceeds, whatever the choices: (r + 1)(r + 2), r = whole steps in range.

        Algorithm 1: a win for option 1 moves L up or H down by a step, and the walk stops once
        they cross, so there are at most r + 1 of those; between them, each win for option 2
        shrinks the gap by a step, at most r in a row. The study-code walk is far shorter.
        The tests check the bound over every choice sequence of the paper's parameters.
        """
        r = int((self.maximum - self.minimum) // self.step)
        return (r + 1) * (r + 2)


@dataclass(frozen=True)
class Comparison:
    """One shown pair and the choice made on it."""

    option_1: Decimal
    option_2: Decimal
    choice: Choice

    @property
    def chosen(self) -> Decimal | None:
        """The value chosen; None for no preference (`0`), which chose neither."""
        if self.choice == NO_PREFERENCE:
            return None
        return self.option_1 if self.choice == 1 else self.option_2


@dataclass(frozen=True)
class Walk:
    """The fields every one-parameter state has; each family's state adds its own (frozen:
    advance with `choose`, which each family defines)."""

    spec: Spec
    option_1: Decimal
    option_2: Decimal
    history: tuple[Comparison, ...] = ()
    stop_reason: StopReason | None = None

    @property
    def done(self) -> bool:
        return self.stop_reason is not None

    @property
    def pair(self) -> tuple[Decimal, Decimal]:
        """The pair to show next, in shown order. Only meaningful while not done."""
        if self.done:
            raise ValueError("the tuner is done: there is no next pair")
        return (self.option_1, self.option_2)

    @property
    def result(self) -> Decimal:
        """The tuned value: the option that won last (option 1 after every update)."""
        if not self.done:
            raise ValueError("the tuner is not done yet")
        return self.option_1

    @property
    def comparisons(self) -> int:
        return len(self.history)

    @property
    def choices(self) -> tuple[Choice, ...]:
        return tuple(c.choice for c in self.history)


class State(Tuner[Decimal], Protocol):
    """Any one-parameter reading's state (what the session, the planner and trace read)."""

    @property
    def spec(self) -> Spec: ...

    @property
    def history(self) -> tuple[Comparison, ...]: ...

    @property
    def stop_reason(self) -> StopReason | None: ...


class ParameterReading(Reading[Spec, State], Protocol):
    """A one-parameter reading's module: `start(spec)`, and `check(spec)`, which raises
    ValueError for a range the reading cannot take."""

    def check(self, spec: Spec) -> None: ...


def start(spec: Spec) -> State:
    """The first state of `spec`'s reading (every reading first shows (min, max))."""
    return registry.parameter_reading(spec.reading).start(spec)


def replay(spec: Spec, choices: Iterable[int]) -> State:
    """Rebuild the state after `choices`, exactly as the live run reached it."""
    exact = (str(spec.minimum), str(spec.step), str(spec.maximum))
    return _replay(exact, spec, tuple(choices))


@functools.lru_cache(maxsize=1 << 14)
def _replay(exact: object, spec: Spec, choices: tuple[int, ...]) -> State:
    """`replay`, each (spec, choices) once: the states are frozen, and checking a study's
    sessions (`session.replay`) replays the same short histories thousands of times. `exact`
    (the bounds' text) keeps apart specs that are equal but written otherwise (0.1, 0.10),
    whose states' values print differently."""
    return fold(start(spec), choices)


def undo(state: State) -> State:
    """The state before the last choice (the start state when there is none)."""
    return replay(state.spec, state.choices[:-1])


def walk_ideal(spec: Spec, ideal: Decimal) -> State:
    """Run a tuner against a participant who prefers the value nearer `ideal`.

    Ties go to the option shown first. Used by `opto protocol trace --ideal` and the studies.
    """
    state = start(spec)
    while not state.done:
        state = state.choose(nearer(state.pair, ideal))
    return state


def nearer(pair: tuple[Decimal, Decimal], ideal: Decimal) -> int:
    """The option (1 or 2) of `pair` nearer `ideal`, ties to the first: `walk_ideal`'s choice."""
    o1, o2 = pair
    return 1 if abs(o1 - ideal) <= abs(o2 - ideal) else 2
