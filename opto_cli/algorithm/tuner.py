"""The surface every reading shares: a frozen tuner state, and the reading that starts one.

A tuner shows a pair, takes a choice (1 = the option shown first, 2 = the second, 0 = no
preference) and says when it is done and what it found. `choose` returns the next state and
never changes the one it is called on, so a state is a fold over the choices made so far and
`fold(start, choices)` rebuilds any of them exactly: resume, undo and a repeated pair after a
failed handover are all built on it. PsychoPy's staircases share one surface in the same way
(`StairHandler`, `QuestHandler`), but mutate themselves; these states are frozen and hashable.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Literal, Protocol, Self, TypeVar

Choice = Literal[0, 1, 2]
NO_PREFERENCE: Choice = 0
"""The answer `0`: the participant has no preference between the two options."""
CHOICES: tuple[Choice, ...] = (0, 1, 2)

Value_co = TypeVar("Value_co", covariant=True)
Spec_contra = TypeVar("Spec_contra", contravariant=True)
State_co = TypeVar("State_co", covariant=True)


class Tuner(Protocol[Value_co]):
    """A reading's state: the pair on show, the choices so far, and the result once done."""

    @property
    def done(self) -> bool: ...

    @property
    def pair(self) -> tuple[Value_co, Value_co]:
        """The pair to show next, in shown order; ValueError once done."""
        ...

    @property
    def result(self) -> Value_co:
        """The tuned value; ValueError while not done."""
        ...

    @property
    def comparisons(self) -> int: ...

    @property
    def choices(self) -> tuple[Choice, ...]: ...

    @property
    def stop_reason(self) -> str | None: ...

    def choose(self, choice: int) -> Self:
        """The state after `choice` on the current pair; ValueError once done or for a choice
        other than 0, 1 and 2."""
        ...


class Reading(Protocol[Spec_contra, State_co]):
    """A member of the family: starts its tuner from a spec."""

    def start(self, spec: Spec_contra) -> State_co: ...


def as_choice(choice: int) -> Choice:
    """`choice` as a Choice; ValueError for anything but 0, 1 and 2 (a bool included)."""
    if choice not in CHOICES or isinstance(choice, bool):
        raise ValueError(f"a choice is 1, 2 or 0 (no preference), not {choice!r}")
    return 0 if choice == 0 else 1 if choice == 1 else 2


T = TypeVar("T", bound=Tuner[object])


def fold(state: T, choices: Iterable[int]) -> T:
    """The state after `choices` from `state`, exactly as the live run reached it."""
    for i, choice in enumerate(choices):
        if state.done:
            raise ValueError(
                f"choice {i + 1} comes after the tuner stopped ({state.comparisons} comparisons)"
            )
        state = state.choose(choice)
    return state


def fewest_to_finish(state: Tuner[object]) -> int:
    """The fewest further choices of 1 or 2 that can end the walk from `state` (0 when done)."""
    frontier, depth = [state], 0
    while frontier:
        if any(s.done for s in frontier):
            return depth
        frontier = [s.choose(c) for s in frontier for c in (1, 2)]
        depth += 1
    raise AssertionError("unreachable: every walk ends")
