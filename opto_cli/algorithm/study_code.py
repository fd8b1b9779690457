"""The study's published implementation: `study-code` and `study-code-float`.

- ``study-code``: after (min, max) the midpoint plays against boundaries that close in by k
  steps after the midpoint's k-th win, alternating sides; otherwise it steps as Algorithm 1; it
  stops when |o1 - o2| < s or when the midpoint has won `same_choice_limit` times as option 1
  without losing as option 2 in between.
- ``study-code-float``: the same code as it executed: in Python floats. Its decisions (did the
  midpoint win, which way the challenger steps, the stop test `abs(option_1 - option_2) <
  step`) are taken on doubles accumulated as the code accumulates them (`mid = (min + max)/2`,
  a boundary `max - k*step`, a challenger `option_2 - d*step`), so a walk can stop one pair
  early where rounding leaves a gap a hair below the step: x answered 1, 1, 1, 1 stops on 0.8
  after 4 pairs, |0.8 - 0.825| being 0.02499999999999991 in doubles, where `study-code` shows a
  fifth. The pairs shown and recorded stay the protocol's exact decimals: the doubles only
  decide. It is the reading whose simulated cohorts vary in their comparison counts as the
  paper's did (README, "The readings against the paper").

No preference (`0`) moves the walk exactly as a `1` does: the option shown first (the last
winner; on the first pair (min, max), the minimum) stays option 1 and the challenger steps one
step toward it, and a kept midpoint counts as a midpoint win, so its boundary closes in by one
more step and the sides alternate. But a `0` is not a choice of the midpoint: it ends the
midpoint's run of wins as option 1 that the same-choice stop counts, so the next win starts a
new run at 1. The stop on the gap is the same as after a `1`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from opto_cli.algorithm.spec import Comparison, Spec, StopReason, Walk
from opto_cli.algorithm.tuner import NO_PREFERENCE, as_choice

READINGS = ("study-code", "study-code-float")
"""The readings this module holds (`registry.PARAMETER`)."""
FLOATS = READINGS[1]
"""The reading that takes this module's decisions on doubles."""


@dataclass(frozen=True, kw_only=True)
class State(Walk):
    """The study code's walk: the midpoint's wins so far, its run of wins as option 1 and the
    side it came from, and (for `study-code-float`) the two options as the code held them
    (IEEE-754 doubles)."""

    midpoint_wins: int = 0
    midpoint_run: int = 0
    side: Literal["low", "high"] = "low"
    double_1: float
    double_2: float

    def choose(self, choice: int) -> State:
        """The state after `choice` (1, 2, or 0 for no preference) on the current pair.

        `study-code` decides on exact decimals; `study-code-float` takes every decision on the
        doubles the study's code held, and moves the decimals (what is shown) the same way.
        """
        if self.stop_reason is not None:
            raise ValueError("the tuner is done: no further choice is taken")
        c = as_choice(choice)
        history = (*self.history, Comparison(self.option_1, self.option_2, c))
        kept = c == NO_PREFERENCE
        c = 1 if kept else c
        spec = self.spec
        s, mid = spec.step, spec.midpoint
        o1, o2 = self.option_1, self.option_2
        wins, run, side = self.midpoint_wins, self.midpoint_run, self.side
        floats = spec.reading == FLOATS
        fmin, fs, fmax = spec.doubles
        fmid = (fmin + fmax) / 2
        f1, f2 = self.double_1, self.double_2

        if not self.history:  # (min, max): the winner plays the midpoint; remember its side
            side = "low" if c == 1 else "high"
            o1, o2 = (o1 if c == 1 else o2), mid
            f1, f2 = (f1 if c == 1 else f2), fmid
        else:
            if floats:
                midpoint_won = (f1 if c == 1 else f2) == fmid
                dirc = 1 if f1 < f2 else -1
            else:
                midpoint_won = (o1 if c == 1 else o2) == mid
                dirc = 1 if o1 < o2 else -1
            if midpoint_won:
                wins += 1
                run = run + 1 if c == 1 else 0
                if side == "low":
                    o1, o2, side = mid, spec.maximum - wins * s, "high"
                    f1, f2 = fmid, fmax - wins * fs
                else:
                    o1, o2, side = mid, spec.minimum + wins * s, "low"
                    f1, f2 = fmid, fmin + wins * fs
            elif c == 1:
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
        return State(
            spec=spec,
            option_1=o1,
            option_2=o2,
            history=history,
            stop_reason=stop,
            midpoint_wins=wins,
            midpoint_run=run,
            side=side,
            double_1=f1,
            double_2=f2,
        )


def start(spec: Spec) -> State:
    """The first pair is (min, max), as in Algorithm 1."""
    return State(
        spec=spec,
        option_1=spec.minimum,
        option_2=spec.maximum,
        double_1=float(spec.minimum),
        double_2=float(spec.maximum),
    )


def check(spec: Spec) -> None:
    """The study's code walks any range that `Spec` accepts: nothing more to refuse."""
