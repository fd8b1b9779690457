"""The Optometrist's Algorithm (OA): a family of readings, each a pure, exact, replayable state
machine.

Every reading shows a pair of values, takes a choice (1 = the option shown first, 2 = the
second, 0 = no preference: the participant feels no difference) and says when it is done
(`tuner.Tuner`, the surface they share). Its whole state is a fold over the choices made so
far, so `replay(spec, choices)` rebuilds any state exactly: resume, undo (drop the last choice)
and a repeated pair after a failed handover are all built on it. Values are `Decimal`s from the
protocol's strings; nothing here touches a clock or a file, and floats appear only in the
`bayes` planner and in the decisions of `study-code-float`.

One module per family, each with its own frozen state (`registry` says which module holds which
reading, and imports it the first time a spec names it):

- `algorithm_1`: Algorithm 1 of the paper (Gupte, Suissa & Edan, Section III-B), ``printed``
  and ``inclusive``;
- `study_code`: the study's published implementation, ``study-code`` on exact decimals and
  ``study-code-float`` as it executed, in doubles;
- `bayes`: ``bayes``, this project's own, a small Bayesian design for participants who answer
  inconsistently;
- `stochastic`: ``stochastic``, a group of parameters tuned at once by random moves (the fusion
  experiment's reading; the algorithm study runs it, `stochastic_settings` is its protocol
  table).

The first four tune one parameter from a `Spec` (`spec`) and record `Comparison`s.

No preference (`0`). The paper's participants always chose; opto also takes `0` when the
participant has none, records it as its own answer and replays it like any other. The four
readings of the study keep the incumbent, the previous winner, as a participant who cannot tell
two handovers apart does under the paper's forced choice (opto's simulated participant keeps it
when a pair is inside their discrimination threshold): the walk moves exactly as after a `1`,
but a `0` is not a choice of that value, so it ends the run of wins that the same-choice stop
counts (each family's module says how). So a `0` can never end a walk sooner than a `1` would,
and every walk still ends, in range, on a value shown (the tests run every sequence of 0, 1 and
2 on the paper's parameters). `bayes` takes a `0` as evidence that the ideal lies between the
two options, and `stochastic` keeps its reference.
"""

from opto_cli.algorithm.registry import GROUP_READINGS, READINGS
from opto_cli.algorithm.spec import (
    Comparison,
    ParameterReading,
    Spec,
    State,
    StopReason,
    nearer,
    replay,
    start,
    undo,
    walk_ideal,
)
from opto_cli.algorithm.tuner import (
    CHOICES,
    NO_PREFERENCE,
    Choice,
    Reading,
    Tuner,
    fewest_to_finish,
    fold,
)

__all__ = [
    "CHOICES",
    "GROUP_READINGS",
    "NO_PREFERENCE",
    "READINGS",
    "Choice",
    "Comparison",
    "ParameterReading",
    "Reading",
    "Spec",
    "State",
    "StopReason",
    "Tuner",
    "fewest_to_finish",
    "fold",
    "nearer",
    "replay",
    "start",
    "undo",
    "walk_ideal",
]
