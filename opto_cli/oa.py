"""The Optometrist's Algorithm (OA): a pure, exact, replayable state machine for one parameter.

A tuner shows a pair of values, takes a choice (1 = the option shown first, 2 = the second, 0 =
no preference: the participant feels no difference) and says when it is done. Its whole state
is a fold over the choices made so far, so `replay(spec, choices)` rebuilds any state exactly:
resume, undo (drop the last choice) and a repeated pair after a failed handover are all built
on it. Values are `Decimal`s from the
protocol's strings; nothing here touches a clock or a file, and floats appear only in the `bayes`
planner and in the decisions of `study-code-float` (below).

Four readings of the paper (Gupte, Suissa & Edan, Section III-B and Algorithm 1):

- ``printed``: Algorithm 1 as printed (loop while |o1 - o2| > s), plus the text's second rule:
  stop when the same value has won `same_choice_limit` comparisons in a row (the first L-vs-H
  comparison counts). One rule is added to both Algorithm 1 readings: the walk also stops when
  its bounds cross (L > H). A participant who answers consistently never gets there; one who
  contradicts themselves would otherwise be walked forever and shown values outside [min, max].
- ``inclusive``: the same, but the loop runs while |o1 - o2| >= s, so the last neighbouring
  pair is shown, as the paper's text says ("finished when the difference ... became smaller
  than the step size"). It reproduces the paper's 18-21 comparisons.
- ``study-code``: the study's published implementation: after (min, max) the midpoint plays
  against boundaries that close in by k steps after the midpoint's k-th win, alternating sides;
  otherwise it steps as Algorithm 1; it stops when |o1 - o2| < s or when the midpoint has won
  `same_choice_limit` times as option 1 without losing as option 2 in between.
- ``study-code-float``: the same code as it executed: in Python floats. Its decisions (did the
  midpoint win, which way the challenger steps, the stop test `abs(option_1 - option_2) <
  step`) are taken on doubles accumulated as the code accumulates them (`mid = (min + max)/2`,
  a boundary `max - k*step`, a challenger `option_2 - d*step`), so a walk can stop one pair
  early where rounding leaves a gap a hair below the step: x answered 1, 1, 1, 1 stops on 0.8
  after 4 pairs, |0.8 - 0.825| being 0.02499999999999991 in doubles, where `study-code` shows a
  fifth. The pairs shown and recorded stay the protocol's exact decimals: the doubles only
  decide. It is the reading whose simulated cohorts vary in their comparison counts as the
  paper's did (README, "The readings against the paper").

No preference (`0`). The paper's participants always chose; opto also takes `0` when the
participant has none, records it as its own answer and replays it like any other. The four
readings of the study keep the incumbent, the previous winner, as a participant who cannot
tell two handovers apart does under the paper's forced choice (opto's simulated participant
keeps it when a pair is inside their discrimination threshold):

- the walk moves exactly as after a `1`: the option shown first (the last winner; on the first
  pair (min, max), which has no winner yet, the minimum, as ties go everywhere in opto) stays
  option 1 and the challenger is rejected: under Algorithm 1 the bound on the challenger's side
  closes in by one step (L up or H down) and the next value inside it is shown; under the study's
  code the challenger steps one step toward option 1, and a kept midpoint counts as a midpoint
  win, so its boundary closes in by one more step and the sides alternate;
- but a `0` is not a choice of that value: it ends the run of wins that the same-choice stop
  counts (`printed`, `inclusive`: the same value winning in a row; the study's code: the
  midpoint winning as option 1), so the next win starts a new run at 1. The stop on the gap
  and on crossed bounds is the same as after a `1`.

So a `0` can never end a walk sooner than a `1` would, and every walk still ends, in range, on
a value shown (the tests run every sequence of 0, 1 and 2 on the paper's parameters).

A fifth reading is this project's own, beyond the paper:

- ``bayes``: a small Bayesian design for participants who answer inconsistently. The values it
  shows are the grid (min, min + s, ..., max) and the midpoint; it keeps a belief over which of
  them is the ideal (uniform prior) under the answer model P(the option nearer the ideal is
  chosen) = 1/2 + Δ/(2|Δ| + 1), Δ the difference of the two options' distances from the ideal in
  steps. It shows (min, max) first, then each time the pair whose answer is expected to leave
  the least distance from the ideal, and stops ("converged") after ⌈log2 n⌉ comparisons (n
  values: the information bound) on the option chosen last. Each pair is a function of the
  choices so far, so replay holds; the planner weighs pairs with floats (see `_TIE`), the
  values shown are Decimals. A `0` is evidence that the ideal lies between the two options:
  its likelihood is L(0 | ideal) = 1/(2|Δ| + 1) = 1 − |P(1) − P(2)|, the answer model's own
  measure of how alike the two options are from there: 1 where the ideal is as far from both
  (halfway between them), falling as it nears either, and lowest, 1/(2d + 1) for options d
  steps apart, everywhere outside them. It enters the same posterior update as a 1 or a 2 and
  uses a comparison of the budget; the planner still plans on answers 1 and 2. When the last
  answer is a `0`, the walk stops on whichever of the last two options the belief puts nearer
  the ideal (the lower expected distance; a tie keeps the first shown). The algorithm study
  (`opto simulate algorithm`) shows it nearer the ideal than `inclusive` under the calibrated
  noise, with fewer comparisons.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from decimal import Decimal
from typing import Literal

Reading = Literal["printed", "inclusive", "study-code", "study-code-float", "bayes"]
READINGS: tuple[Reading, ...] = ("printed", "inclusive", "study-code", "study-code-float", "bayes")
STUDY_CODE_READINGS: tuple[Reading, ...] = ("study-code", "study-code-float")
BAYES_MAX_VALUES = 33
"""The `bayes` reading plans over every pair of values; it refuses ranges of more values."""
StopReason = Literal["converged", "same_choice"]
Choice = Literal[0, 1, 2]
NO_PREFERENCE: Choice = 0
"""The answer `0`: the participant has no preference between the two options."""
CHOICES: tuple[Choice, ...] = (0, 1, 2)


@dataclass(frozen=True)
class Spec:
    """What a tuner is built from: the range, the step and the stop rules."""

    minimum: Decimal
    step: Decimal
    maximum: Decimal
    reading: Reading = "inclusive"
    same_choice_limit: int = 4

    def __post_init__(self) -> None:
        if self.reading not in READINGS:
            raise ValueError(f"unknown OA reading {self.reading!r}; expected one of {READINGS}")
        if not self.minimum < self.maximum:
            raise ValueError("the OA needs minimum < maximum")
        if self.step <= 0:
            raise ValueError("the OA needs a positive step")
        if self.same_choice_limit < 2:
            raise ValueError("same_choice_limit must be at least 2")
        if self.reading == "bayes" and len(bayes_values(self)) > BAYES_MAX_VALUES:
            raise ValueError(
                f"the bayes reading takes at most {BAYES_MAX_VALUES} values in a range "
                f"(grid and midpoint), got {len(bayes_values(self))}: use a larger step"
            )

    @property
    def midpoint(self) -> Decimal:
        """avg(L, H) of Algorithm 1: off the step grid when the range has an odd number of steps."""
        return (self.minimum + self.maximum) / 2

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
class State:
    """Where a tuner stands. Build with `start`, advance with `choose`; never mutate."""

    spec: Spec
    option_1: Decimal
    option_2: Decimal
    history: tuple[Comparison, ...] = ()
    stop_reason: StopReason | None = None
    # Algorithm 1's moving bounds.
    low: Decimal = field(default=Decimal(0))
    high: Decimal = field(default=Decimal(0))
    # `printed`/`inclusive`: the value that won the last comparisons, and how many in a row.
    streak_value: Decimal | None = None
    streak: int = 0
    # `study-code`: midpoint wins so far, its run of wins as option 1, and the side it came from.
    midpoint_wins: int = 0
    midpoint_run: int = 0
    side: Literal["low", "high"] = "low"
    # `study-code-float`: the two options as the study's code held them (IEEE-754 doubles).
    double_1: float = 0.0
    double_2: float = 0.0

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


def start(spec: Spec) -> State:
    """The first pair is (min, max), as in Algorithm 1."""
    return State(
        spec=spec,
        option_1=spec.minimum,
        option_2=spec.maximum,
        low=spec.minimum,
        high=spec.maximum,
        double_1=float(spec.minimum),
        double_2=float(spec.maximum),
    )


def choose(state: State, choice: int) -> State:
    """The state after `choice` (1, 2, or 0 for no preference) on the current pair."""
    if state.done:
        raise ValueError("the tuner is done: no further choice is taken")
    if choice not in CHOICES or isinstance(choice, bool):
        raise ValueError(f"a choice is 1, 2 or 0 (no preference), not {choice!r}")
    c: Choice = 0 if choice == 0 else 1 if choice == 1 else 2
    record = Comparison(state.option_1, state.option_2, c)
    history = (*state.history, record)
    if state.spec.reading in STUDY_CODE_READINGS:
        return _study_code_step(state, c, history)
    if state.spec.reading == "bayes":
        return _bayes_step(state, history)
    return _algorithm_1_step(state, c, history)


def replay(spec: Spec, choices: Iterable[int]) -> State:
    """Rebuild the state after `choices`, exactly as the live run reached it."""
    state = start(spec)
    for i, choice in enumerate(choices):
        if state.done:
            raise ValueError(
                f"choice {i + 1} comes after the tuner stopped ({state.comparisons} comparisons)"
            )
        state = choose(state, choice)
    return state


def undo(state: State) -> State:
    """The state before the last choice (the start state when there is none)."""
    return replay(state.spec, state.choices[:-1])


def walk_ideal(spec: Spec, ideal: Decimal) -> State:
    """Run a tuner against a participant who prefers the value nearer `ideal`.

    Ties go to the option shown first. Used by `opto protocol trace --ideal` and the studies.
    """
    state = start(spec)
    while not state.done:
        o1, o2 = state.pair
        state = choose(state, 1 if abs(o1 - ideal) <= abs(o2 - ideal) else 2)
    return state


def _algorithm_1_step(state: State, choice: Choice, history: tuple[Comparison, ...]) -> State:
    spec = state.spec
    s = spec.step
    o1, o2, low, high = state.option_1, state.option_2, state.low, state.high
    winner = o2 if choice == 2 else o1  # no preference keeps the incumbent, option 1
    if choice == NO_PREFERENCE:  # kept, not chosen: the run of the same choice ends
        streak = 0
    else:
        streak = state.streak + 1 if winner == state.streak_value else 1

    if not state.history:  # the L-vs-H comparison: the winner plays the midpoint
        o1, o2 = winner, spec.midpoint
    elif choice != 2:
        if o1 > o2:
            high = high - s
            o2 = high
        else:
            low = low + s
            o2 = low
    else:
        o2, o1 = (o1 - s if o1 > o2 else o1 + s), o2

    stop: StopReason | None = None
    gap = abs(o1 - o2)
    if streak >= spec.same_choice_limit:
        stop = "same_choice"
    elif (gap <= s if spec.reading == "printed" else gap < s) or low > high:
        # Crossed bounds are beyond Algorithm 1's text: only answers that contradict each other
        # get there, and without this rule the walk could run forever and leave [min, max].
        stop = "converged"
    return replace(
        state,
        option_1=o1,
        option_2=o2,
        low=low,
        high=high,
        history=history,
        streak_value=winner,
        streak=streak,
        stop_reason=stop,
    )


def _study_code_step(state: State, choice: Choice, history: tuple[Comparison, ...]) -> State:
    """`study-code` on exact decimals; `study-code-float` takes every decision on the doubles
    the study's code held, and moves the decimals (what is shown) the same way. No preference
    moves the walk as a 1 does and ends the midpoint's run (module docstring)."""
    kept = choice == NO_PREFERENCE
    choice = 1 if kept else choice
    spec = state.spec
    s, mid = spec.step, spec.midpoint
    o1, o2 = state.option_1, state.option_2
    wins, run, side = state.midpoint_wins, state.midpoint_run, state.side
    floats = spec.reading == "study-code-float"
    fs = float(spec.step)
    fmid = (float(spec.minimum) + float(spec.maximum)) / 2
    f1, f2 = state.double_1, state.double_2

    if not state.history:  # (min, max): the winner plays the midpoint; remember its side
        side = "low" if choice == 1 else "high"
        o1, o2 = (o1 if choice == 1 else o2), mid
        f1, f2 = (f1 if choice == 1 else f2), fmid
    else:
        if floats:
            midpoint_won = (f1 if choice == 1 else f2) == fmid
            dirc = 1 if f1 < f2 else -1
        else:
            midpoint_won = (o1 if choice == 1 else o2) == mid
            dirc = 1 if o1 < o2 else -1
        if midpoint_won:
            wins += 1
            run = run + 1 if choice == 1 else 0
            if side == "low":
                o1, o2, side = mid, spec.maximum - wins * s, "high"
                f1, f2 = fmid, float(spec.maximum) - wins * fs
            else:
                o1, o2, side = mid, spec.minimum + wins * s, "low"
                f1, f2 = fmid, float(spec.minimum) + wins * fs
        elif choice == 1:
            o2 = o2 - dirc * s
            f2 = f2 - dirc * fs
        else:
            o1, o2 = o2, o1 + dirc * s
            f1, f2 = f2, f1 + dirc * fs
    if kept:
        run = 0

    stop: StopReason | None = None
    if run >= spec.same_choice_limit:
        stop = "same_choice"
    elif (abs(f1 - f2) < fs) if floats else (abs(o1 - o2) < s):
        stop = "converged"
    return replace(
        state,
        option_1=o1,
        option_2=o2,
        history=history,
        midpoint_wins=wins,
        midpoint_run=run,
        side=side,
        stop_reason=stop,
        double_1=f1,
        double_2=f2,
    )


def fewest_to_finish(state: State) -> int:
    """The fewest further choices that can end the walk from `state` (0 when done)."""
    frontier, depth = [state], 0
    while frontier:
        if any(s.done for s in frontier):
            return depth
        frontier = [choose(s, c) for s in frontier for c in (1, 2)]
        depth += 1
    raise AssertionError("unreachable: every walk ends")


def bayes_values(spec: Spec) -> tuple[Decimal, ...]:
    """The values the `bayes` reading can show: the grid and the midpoint, sorted."""
    values = set()
    v = spec.minimum
    while v <= spec.maximum:
        values.add(v)
        v += spec.step
    values |= {spec.maximum, spec.midpoint}
    return tuple(sorted(values))


def bayes_budget(spec: Spec) -> int:
    """Comparisons the `bayes` reading asks: ⌈log2 n⌉ for its n values."""
    return (len(bayes_values(spec)) - 1).bit_length()


def bayes_posterior(spec: Spec, history: Iterable[Comparison]) -> tuple[float, ...]:
    """The `bayes` reading's belief over `bayes_values(spec)` (where the ideal is) after
    these comparisons: a uniform prior times the answer model's chance of each choice."""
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
    return [_position(spec, v) for v in bayes_values(spec)]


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
def _bayes_plan(spec: Spec, history: tuple[Comparison, ...]) -> tuple[Decimal, Decimal] | None:
    """The next pair after `history` (lower value first), or None once the budget is spent.

    Each pair is the one whose answer leaves the least expected distance from the ideal: for the
    last comparison, the distance of the option then chosen (the result); before it, of the best
    guess the belief would then allow.
    """
    remaining = bayes_budget(spec) - len(history)
    if remaining <= 0:
        return None
    decimals = bayes_values(spec)
    positions = _positions(spec)
    weights = list(bayes_posterior(spec, history))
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


def _bayes_step(state: State, history: tuple[Comparison, ...]) -> State:
    """Show the planned pair; once the budget is spent, stop on the option chosen last."""
    plan = _bayes_plan(state.spec, history)
    if plan is None:
        chosen = history[-1].chosen
        if chosen is None:  # no preference last: the option the belief puts nearer the ideal
            chosen = _nearer_of(state.spec, history, history[-1])
        return replace(
            state, option_1=chosen, option_2=chosen, history=history, stop_reason="converged"
        )
    return replace(state, option_1=plan[0], option_2=plan[1], history=history)


def _nearer_of(spec: Spec, history: tuple[Comparison, ...], last: Comparison) -> Decimal:
    """Of the last pair, the option of the lower expected distance from the ideal under the
    belief after `history` (a tie: the option shown first)."""
    weights = list(bayes_posterior(spec, history))
    positions = _positions(spec)
    d1 = _expected_distance(weights, positions, _position(spec, last.option_1))
    d2 = _expected_distance(weights, positions, _position(spec, last.option_2))
    return last.option_2 if _less(d2, d1) else last.option_1
