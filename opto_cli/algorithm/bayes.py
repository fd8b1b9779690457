"""The `bayes` reading: this project's own, beyond the paper, for participants who answer
inconsistently.

The values it shows are the grid (min, min + s, ..., max) and the midpoint; it keeps a belief
over which of them is the ideal (uniform prior) under the answer model P(the option nearer the
ideal is chosen) = 1/2 + Δ/(2|Δ| + 1), Δ the difference of the two options' distances from the
ideal in steps. It shows (min, max) first, then each time the pair whose answer is expected to
leave the least distance from the ideal, and stops ("converged") after ⌈log2 n⌉ comparisons (n
values: the information bound) on the option chosen last. Each pair is a function of the
choices so far, so replay holds; the planner weighs pairs with floats (see `_TIE`), the values
shown are Decimals.

No preference (`0`) is evidence that the ideal lies between the two options: its likelihood is
L(0 | ideal) = 1/(2|Δ| + 1) = 1 − |P(1) − P(2)|, the answer model's own measure of how alike the
two options are from there: 1 where the ideal is as far from both (halfway between them),
falling as it nears either, and lowest, 1/(2d + 1) for options d steps apart, everywhere outside
them. It enters the same posterior update as a 1 or a 2 and uses a comparison of the budget;
the planner still plans on answers 1 and 2. When the last answer is a `0`, the walk stops on
whichever of the last two options the belief puts nearer the ideal (the lower expected
distance; a tie keeps the first shown). The algorithm study (`opto simulate algorithm`) shows it
nearer the ideal than `inclusive` under the calibrated noise, with fewer comparisons.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable
from dataclasses import dataclass
from decimal import Decimal

from opto_cli.algorithm.spec import Comparison, Spec, Walk
from opto_cli.algorithm.tuner import NO_PREFERENCE, Choice, as_choice

MAX_VALUES = 33
"""The planner weighs every pair of values; the reading refuses ranges of more values."""


@dataclass(frozen=True)
class State(Walk):
    """The bayes walk holds nothing but its history: each pair is planned from it."""

    def choose(self, choice: int) -> State:
        """Show the planned pair; once the budget is spent, stop on the option chosen last."""
        if self.stop_reason is not None:
            raise ValueError("the tuner is done: no further choice is taken")
        history = (*self.history, Comparison(self.option_1, self.option_2, as_choice(choice)))
        spec = self.spec
        plan = _plan(spec, history)
        if plan is None:
            chosen = history[-1].chosen
            if chosen is None:  # no preference last: the option the belief puts nearer the ideal
                chosen = _nearer_of(spec, history, history[-1])
            return State(spec, chosen, chosen, history, "converged")
        return State(spec, plan[0], plan[1], history)


def start(spec: Spec) -> State:
    """The first pair is (min, max), as in Algorithm 1."""
    return State(spec, spec.minimum, spec.maximum)


def check(spec: Spec) -> None:
    """Refuse a range of more than `MAX_VALUES` values (grid and midpoint)."""
    if len(values(spec)) > MAX_VALUES:
        raise ValueError(
            f"the bayes reading takes at most {MAX_VALUES} values in a range "
            f"(grid and midpoint), got {len(values(spec))}: use a larger step"
        )


def values(spec: Spec) -> tuple[Decimal, ...]:
    """The values the `bayes` reading can show: the grid and the midpoint, sorted."""
    out = set()
    v = spec.minimum
    while v <= spec.maximum:
        out.add(v)
        v += spec.step
    out |= {spec.maximum, spec.midpoint}
    return tuple(sorted(out))


def budget(spec: Spec) -> int:
    """Comparisons the `bayes` reading asks: ⌈log2 n⌉ for its n values."""
    return (len(values(spec)) - 1).bit_length()


def posterior(spec: Spec, history: Iterable[Comparison]) -> tuple[float, ...]:
    """The belief over `values(spec)` (where the ideal is) after these comparisons: a uniform
    prior times the answer model's chance of each choice."""
    positions = _positions(spec)
    weights = [1.0 / len(positions)] * len(positions)
    for c in history:
        p = _p_first(positions, _position(spec, c.option_1), _position(spec, c.option_2))
        weights = [w * _likelihood(c.choice, q) for w, q in zip(weights, p, strict=True)]
        total = sum(weights)
        weights = [w / total for w in weights]
    return tuple(weights)


def _likelihood(choice: Choice, p_first: float) -> float:
    """The chance of `choice` where the option shown first is chosen with `p_first`; for no
    preference, 1 − |P(1) − P(2)| = 1/(2|Δ| + 1): the two look alike from there."""
    if choice == NO_PREFERENCE:
        return 1.0 - abs(2.0 * p_first - 1.0)
    return p_first if choice == 1 else 1.0 - p_first


def _position(spec: Spec, value: Decimal) -> float:
    """Where `value` sits, in steps from the minimum (the planner's only use of floats)."""
    return float((value - spec.minimum) / spec.step)


def _positions(spec: Spec) -> list[float]:
    return [_position(spec, v) for v in values(spec)]


def _p_first(positions: list[float], a: float, b: float) -> list[float]:
    """P(the option at `a` is chosen over `b` | the ideal at each position): 1/2 + Δ/(2|Δ| + 1)."""
    out = []
    for t in positions:
        delta = abs(t - b) - abs(t - a)
        out.append(0.5 + delta / (2.0 * abs(delta) + 1.0))
    return out


def _expected_distance(weights: list[float], positions: list[float], at: float) -> float:
    return sum(w * abs(t - at) for w, t in zip(weights, positions, strict=True))


def _least_risk(weights: list[float], positions: list[float]) -> float:
    """min over the values e of Σ w·|position − e|: the expected distance of the best guess."""
    return min(_expected_distance(weights, positions, e) for e in positions)


_TIE = 1e-9
"""Plans whose risks differ by less than this (relative) tie, and the first one found wins: the
planner uses only +, −, ×, ÷ and abs on floats, exact to the last bit on every IEEE machine,
and this margin keeps a rounding difference from ever choosing the pair."""


def _less(a: float, b: float) -> bool:
    return a < b - _TIE * max(abs(a), abs(b))


@functools.lru_cache(maxsize=4096)
def _plan(spec: Spec, history: tuple[Comparison, ...]) -> tuple[Decimal, Decimal] | None:
    """The next pair after `history` (lower value first), or None once the budget is spent.

    Each pair is the one whose answer leaves the least expected distance from the ideal: for the
    last comparison, the distance of the option then chosen (the result); before it, of the best
    guess the belief would then allow.
    """
    remaining = budget(spec) - len(history)
    if remaining <= 0:
        return None
    decimals = values(spec)
    positions = _positions(spec)
    weights = list(posterior(spec, history))
    best: tuple[float, int, int] | None = None
    for i in range(len(positions)):
        for j in range(i + 1, len(positions)):
            p = _p_first(positions, positions[i], positions[j])
            w1 = [w * q for w, q in zip(weights, p, strict=True)]
            w2 = [w * (1.0 - q) for w, q in zip(weights, p, strict=True)]
            if remaining == 1:
                risk = _expected_distance(w1, positions, positions[i]) + _expected_distance(
                    w2, positions, positions[j]
                )
            else:
                risk = _least_risk(w1, positions) + _least_risk(w2, positions)
            if best is None or _less(risk, best[0]):
                best = (risk, i, j)
    assert best is not None
    return decimals[best[1]], decimals[best[2]]


def _nearer_of(spec: Spec, history: tuple[Comparison, ...], last: Comparison) -> Decimal:
    """Of the last pair, the option of the lower expected distance from the ideal under the
    belief after `history` (a tie: the option shown first)."""
    weights = list(posterior(spec, history))
    positions = _positions(spec)
    d1 = _expected_distance(weights, positions, _position(spec, last.option_1))
    d2 = _expected_distance(weights, positions, _position(spec, last.option_2))
    return last.option_2 if _less(d2, d1) else last.option_1
