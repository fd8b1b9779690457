"""Algorithm 1 of the paper (Gupte, Suissa & Edan, Section III-B): `printed` and `inclusive`.

- ``printed``: Algorithm 1 as printed (loop while |o1 - o2| > s), plus the text's second rule:
  stop when the same value has won `same_choice_limit` comparisons in a row (the first L-vs-H
  comparison counts). One rule is added to both readings: the walk also stops when its bounds
  cross (L > H). A participant who answers consistently never gets there; one who contradicts
  themselves would otherwise be walked forever and shown values outside [min, max].
- ``inclusive``: the same, but the loop runs while |o1 - o2| >= s, so the last neighbouring
  pair is shown, as the paper's text says ("finished when the difference ... became smaller
  than the step size"). It reproduces the paper's 18-21 comparisons.

No preference (`0`) keeps the incumbent, option 1, and rejects the challenger: the bound on the
challenger's side closes in by one step (L up or H down) and the next value inside it is shown,
exactly as after a `1`. But a `0` is not a choice of that value: it ends the run of the same
value winning that the same-choice stop counts, so the next win starts a new run at 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from decimal import Decimal

from opto_cli.algorithm.spec import Comparison, Spec, StopReason, Walk
from opto_cli.algorithm.tuner import NO_PREFERENCE, as_choice


@dataclass(frozen=True, kw_only=True)
class State(Walk):
    """Algorithm 1's walk: its moving bounds L and H, and the run of the same value winning."""

    low: Decimal
    high: Decimal
    streak_value: Decimal | None = None
    streak: int = 0

    def choose(self, choice: int) -> State:
        """The state after `choice` (1, 2, or 0 for no preference) on the current pair."""
        if self.stop_reason is not None:
            raise ValueError("the tuner is done: no further choice is taken")
        c = as_choice(choice)
        spec = self.spec
        s = spec.step
        o1, o2, low, high = self.option_1, self.option_2, self.low, self.high
        history = (*self.history, Comparison(o1, o2, c))
        winner = o2 if c == 2 else o1  # no preference keeps the incumbent, option 1
        # but a kept value is not chosen: the run of the same choice ends
        streak = 0 if c == NO_PREFERENCE else self.streak + 1 if winner == self.streak_value else 1

        if not self.history:  # the L-vs-H comparison: the winner plays the midpoint
            o1, o2 = winner, spec.midpoint
        elif c != 2:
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
            # Crossed bounds are beyond Algorithm 1's text: only answers that contradict each
            # other get there, and without this rule the walk could run forever and leave
            # [min, max].
            stop = "converged"
        return State(
            spec=spec,
            option_1=o1,
            option_2=o2,
            history=history,
            stop_reason=stop,
            low=low,
            high=high,
            streak_value=winner,
            streak=streak,
        )


def start(spec: Spec) -> State:
    """The first pair is (min, max), as in Algorithm 1."""
    return State(
        spec=spec, option_1=spec.minimum, option_2=spec.maximum, low=spec.minimum, high=spec.maximum
    )


def check(spec: Spec) -> None:
    """Algorithm 1 walks any range that `Spec` accepts: nothing more to refuse."""
