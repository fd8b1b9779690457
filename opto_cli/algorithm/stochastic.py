"""The stochastic reading: several parameters tuned at once by random perturbations.

The paper tunes one parameter after another but notes (footnote, Section II) that the algorithm
also allows parallel tuning; the fusion experiment that introduced it (Baltz et al., Scientific
Reports 7:6425, 2017) moved all parameters of a group together by random steps and kept the
better of the reference and the new setting. This module is that reading, for one group of
parameters (for instance x, y and z):

1. The reference starts at each parameter's `start` value (the protocol's practice values, its
   near-average handover).
2. A new option moves every parameter of the group by a whole number of steps drawn from a
   discretised Cauchy distribution (heavy-tailed: mostly small moves, now and then a jump across
   the range), clipped to [min, max]. A draw that would leave every value where it is is drawn
   again.
3. The participant compares the reference (option 1) with the new option (option 2); the one
   chosen becomes the reference. No preference (`0`) keeps the reference, as the study's
   readings keep their incumbent (`opto_cli.algorithm`), but it is not a rejection: it ends the
   run of rejections the stop below counts (the next rejection starts a new run at 1). A walk of
   `0`s therefore runs to `max_comparisons`.
4. It stops after `max_comparisons` comparisons ("limit") or after the reference has won
   `max_rejections` comparisons in a row ("rejections"); the result is the reference.

Like every reading (`opto_cli.algorithm.tuner`), a tuner is a pure fold over the choices: each
proposal is drawn from a `random.Random` seeded with the tuner's seed and the comparison number,
so `replay(spec, choices)` rebuilds any state exactly. Values are `Decimal`s; there are no floats
in the state.
"""

from __future__ import annotations

import math
import random
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from decimal import Decimal
from typing import Literal

from opto_cli.algorithm.stochastic_settings import (
    DEFAULT_MAX_COMPARISONS,
    DEFAULT_MAX_REJECTIONS,
    DEFAULT_SCALE,
)
from opto_cli.algorithm.tuner import Choice, Reading, as_choice, fold

StopReason = Literal["limit", "rejections"]

_REDRAWS = 64


@dataclass(frozen=True)
class Dimension:
    """One parameter of the group: its range, step and starting value."""

    name: str
    minimum: Decimal
    step: Decimal
    maximum: Decimal
    start: Decimal

    def clip(self, value: Decimal) -> Decimal:
        return min(max(value, self.minimum), self.maximum)

    @property
    def steps_in_range(self) -> int:
        return int((self.maximum - self.minimum) // self.step) + 1


@dataclass(frozen=True)
class Spec:
    """What a stochastic tuner is built from. `seed` fixes its proposals (part of the spec)."""

    dimensions: tuple[Dimension, ...]
    max_comparisons: int = DEFAULT_MAX_COMPARISONS
    max_rejections: int = DEFAULT_MAX_REJECTIONS
    scale: float = DEFAULT_SCALE
    seed: str = "0"

    def __post_init__(self) -> None:
        if not self.dimensions:
            raise ValueError("the stochastic reading needs at least one parameter")
        for d in self.dimensions:
            if not d.minimum < d.maximum or d.step <= 0:
                raise ValueError(f"{d.name}: needs minimum < maximum and a positive step")
            if not d.minimum <= d.start <= d.maximum:
                raise ValueError(f"{d.name}: the start value is outside [min, max]")
        if self.max_comparisons < 1:
            raise ValueError("max_comparisons must be at least 1")
        if self.max_rejections < 1:
            raise ValueError("max_rejections must be at least 1")
        if not self.scale > 0:
            raise ValueError("scale must be positive")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(d.name for d in self.dimensions)


@dataclass(frozen=True)
class Comparison:
    option_1: tuple[Decimal, ...]
    option_2: tuple[Decimal, ...]
    choice: Choice


@dataclass(frozen=True)
class State:
    """Where a stochastic tuner stands. Build with `start`, advance with `choose`; never mutate."""

    spec: Spec
    reference: tuple[Decimal, ...]
    candidate: tuple[Decimal, ...]
    history: tuple[Comparison, ...] = ()
    rejections: int = 0
    stop_reason: StopReason | None = None

    @property
    def done(self) -> bool:
        return self.stop_reason is not None

    @property
    def pair(self) -> tuple[dict[str, Decimal], dict[str, Decimal]]:
        """(reference, new option) as parameter → value. Only meaningful while not done."""
        if self.done:
            raise ValueError("the tuner is done: there is no next pair")
        names = self.spec.names
        return dict(zip(names, self.reference, strict=True)), dict(
            zip(names, self.candidate, strict=True)
        )

    @property
    def result(self) -> dict[str, Decimal]:
        if not self.done:
            raise ValueError("the tuner is not done yet")
        return dict(zip(self.spec.names, self.reference, strict=True))

    @property
    def comparisons(self) -> int:
        return len(self.history)

    @property
    def choices(self) -> tuple[Choice, ...]:
        return tuple(c.choice for c in self.history)

    def choose(self, choice: int) -> State:
        """The state after `choice`: 1 keeps the reference, 2 takes the new option, 0 (no
        preference) keeps the reference and ends the run of rejections."""
        if self.stop_reason is not None:
            raise ValueError("the tuner is done: no further choice is taken")
        c = as_choice(choice)
        spec = self.spec
        history = (*self.history, Comparison(self.reference, self.candidate, c))
        reference = self.candidate if c == 2 else self.reference
        rejections = self.rejections + 1 if c == 1 else 0
        stop: StopReason | None = None
        if rejections >= spec.max_rejections:
            stop = "rejections"
        elif len(history) >= spec.max_comparisons:
            stop = "limit"
        candidate = reference if stop else propose(spec, reference, len(history))
        return State(spec, reference, candidate, history, rejections, stop)


GroupReading = Reading[Spec, State]
"""A reading that tunes a group of parameters at once: this module (`registry.GROUP`)."""


def start(spec: Spec) -> State:
    """The reference at the start values against the first random move."""
    reference = tuple(d.start for d in spec.dimensions)
    return State(spec=spec, reference=reference, candidate=propose(spec, reference, 0))


def replay(spec: Spec, choices: Iterable[int]) -> State:
    """Rebuild the state after `choices`, exactly as the live run reached it."""
    return fold(start(spec), choices)


def propose(spec: Spec, reference: Sequence[Decimal], comparison: int) -> tuple[Decimal, ...]:
    """The new option of comparison `comparison` (0-based) around `reference`.

    Each parameter moves by round(scale · tan(π(u − ½))) steps (a discretised Cauchy draw),
    clipped to its range. A proposal equal to the reference is drawn again; if that keeps
    happening, the first parameter that can move one step does.
    """
    rng = random.Random(f"{spec.seed}/stochastic/{comparison}")
    for _ in range(_REDRAWS):
        candidate = tuple(
            d.clip(value + _cauchy_steps(rng, spec.scale, d.steps_in_range) * d.step)
            for d, value in zip(spec.dimensions, reference, strict=True)
        )
        if candidate != tuple(reference):
            return candidate
    values = list(reference)  # pragma: no cover - needs 64 all-zero draws in a row
    for i, d in enumerate(spec.dimensions):
        for move in (d.step, -d.step):
            moved = d.clip(values[i] + move)
            if moved != values[i]:
                values[i] = moved
                return tuple(values)
    raise ValueError("no parameter of the group can move")  # pragma: no cover


def _cauchy_steps(rng: random.Random, scale: float, limit: int) -> int:
    u = rng.random()
    x = scale * math.tan(math.pi * (u - 0.5))
    return round(max(-limit, min(limit, x)))


def walk_ideal(spec: Spec, ideal: Mapping[str, Decimal]) -> State:
    """Run a tuner against a participant who prefers the option nearer `ideal` (in steps).

    Distance is Euclidean in steps over the group; ties go to the reference.
    """
    state = start(spec)
    while not state.done:
        ref, new = state.pair
        d_ref = _distance(spec, ref, ideal)
        d_new = _distance(spec, new, ideal)
        state = state.choose(1 if d_ref <= d_new else 2)
    return state


def _distance(spec: Spec, values: Mapping[str, Decimal], ideal: Mapping[str, Decimal]) -> Decimal:
    return sum(
        (((values[d.name] - ideal[d.name]) / d.step) ** 2 for d in spec.dimensions), Decimal(0)
    )
