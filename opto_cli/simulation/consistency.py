"""What a reported mean ± SD (and range) of N whole numbers requires: pure arithmetic.

The paper reports per-person comparison counts as mean ± SD over 30 people (19.2 ± 1.5 in
18–21, the height 4.1 ± 0.9, the side 3.2 ± 0.5). Counts are whole numbers, so the figures
constrain each other: `compositions` lists every way N integers drawn from a set of values
reach the reported mean and SD (each as rounded to the reported decimals), and the questions a
reader asks (`needs`) follow from it: how many people must sit at the range's ends, and whether
the counts an OA reading can give at all (`oa_counts`) could produce the figures. The SD is the
sample SD (n − 1), as a paper's mean ± SD usually is; `population=True` takes n instead.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from decimal import ROUND_HALF_UP, Decimal

from opto_cli import algorithm


def _rounds_to(value: float, reported: str) -> bool:
    places = Decimal(reported)
    exponent = places.as_tuple().exponent
    assert isinstance(exponent, int)
    got = Decimal(repr(value)).quantize(Decimal(1).scaleb(exponent), rounding=ROUND_HALF_UP)
    return got == places


def _spread(counts: Sequence[int], values: Sequence[int], population: bool) -> tuple[float, float]:
    n = sum(counts)
    total = sum(c * v for c, v in zip(counts, values, strict=True))
    mean = total / n
    squares = sum(c * (v - mean) ** 2 for c, v in zip(counts, values, strict=True))
    return mean, math.sqrt(squares / (n if population else n - 1))


def compositions(
    n: int, values: Sequence[int], mean: str, sd: str, *, population: bool = False
) -> Iterator[dict[int, int]]:
    """Every {value: people} over `values` (a count may be 0) of `n` people whose mean and SD
    round to the reported `mean` and `sd` (decimal strings, e.g. "19.2", "1.5")."""
    values = sorted(set(values))
    k = len(values)
    for cuts in itertools.combinations(range(n + k - 1), k - 1):
        bounds = (-1, *cuts, n + k - 1)
        counts = [bounds[i + 1] - bounds[i] - 1 for i in range(k)]
        m, s = _spread(counts, values, population)
        if _rounds_to(m, mean) and _rounds_to(s, sd):
            yield dict(zip(values, counts, strict=True))


def largest_sd(n: int, values: Sequence[int], mean: str, *, population: bool = False) -> float:
    """The largest SD that `n` integers from `values` with the reported mean can have (NaN: the
    mean itself is out of reach)."""
    values = sorted(set(values))
    best = math.nan
    k = len(values)
    for cuts in itertools.combinations(range(n + k - 1), k - 1):
        bounds = (-1, *cuts, n + k - 1)
        counts = [bounds[i + 1] - bounds[i] - 1 for i in range(k)]
        m, s = _spread(counts, values, population)
        if _rounds_to(m, mean) and not s <= best:
            best = s
    return best


@dataclass(frozen=True)
class Requirement:
    """What the paper's figure requires of `n` whole numbers, in one sentence, and whether the
    counts the protocol's reading can give (`reachable`) could produce it."""

    target: str
    sentence: str
    reachable: tuple[int, ...]
    possible: bool


def needs(
    target: str,
    n: int,
    mean: str,
    sd: str,
    reachable: Sequence[int] | None,
    span: tuple[int, int] | None = None,
) -> Requirement:
    """The figure's requirement: with a reported range `span`, how many of the n people must
    sit at its two ends; without one, the narrowest run of whole numbers that can give it;
    and whether `n` people drawn from the reading's `reachable` counts could report it."""
    if not _whole_total(n, mean):
        low = math.floor(float(mean) * n)
        sentence = (
            f"no {n} whole numbers have mean {mean}: {n} × {mean} = {float(mean) * n:g} is no "
            f"whole total ({low} gives {low / n:.3f}, {low + 1} gives {(low + 1) / n:.3f})"
        )
        return Requirement(target, sentence, tuple(reachable or ()), False)
    if span is not None:
        lo, hi = span
        found = list(compositions(n, range(lo, hi + 1), mean, sd))
        # a reported range has both ends taken
        found = [c for c in found if c[lo] > 0 and c[hi] > 0]
        if found:
            ends = sorted({c[lo] + c[hi] for c in found})
            sentence = (
                f"{n} whole numbers in {lo}–{hi} with mean {mean} and SD {sd} put "
                f"{_span(ends)} of the {n} at exactly {lo} or {hi}"
            )
        else:
            sentence = f"no {n} whole numbers in {lo}–{hi} have mean {mean} and SD {sd}"
    else:
        centre = round(float(mean))
        sentence = f"no run of whole numbers near {mean} gives SD {sd}"
        for width in range(1, 8):
            starts = range(centre - width, centre + 1)
            fits = [a for a in starts if any(compositions(n, range(a, a + width + 1), mean, sd))]
            if fits:
                a = fits[0]
                sentence = (
                    f"mean {mean} and SD {sd} need at least {width + 1} different counts "
                    f"among {n} people (e.g. {a}–{a + width})"
                )
                break
    if reachable is None:
        return Requirement(target, sentence, (), True)
    values = sorted(set(reachable))
    possible = any(compositions(n, values, mean, sd))
    if not possible:
        top = largest_sd(n, values, mean)
        where = "{" + ", ".join(map(str, values)) + "}"
        why = (
            f"whose mean cannot be {mean}"
            if math.isnan(top)
            else f"whose SD is at most {top:.2f} with that mean"
        )
        sentence += f"; the reading's counts {where} cannot give it ({n} people {why})"
    return Requirement(target, sentence, tuple(values), possible)


def _whole_total(n: int, mean: str) -> bool:
    """Whether some whole total of n numbers has a mean that rounds to `mean`."""
    low = math.floor(float(mean) * n)
    return any(_rounds_to(t / n, mean) for t in (low - 1, low, low + 1, low + 2))


def _span(values: Sequence[int]) -> str:
    return str(values[0]) if values[0] == values[-1] else f"{values[0]} to {values[-1]}"


def oa_counts(spec: algorithm.Spec) -> tuple[int, ...]:
    """Every number of comparisons some answer path of `spec` takes (bayes excepted: its
    count is fixed)."""
    counts: set[int] = set()
    frontier = [algorithm.start(spec)]
    while frontier:
        state = frontier.pop()
        if state.done:
            counts.add(state.comparisons)
            continue
        if state.comparisons > 40:  # Algorithm 1 readings can walk long: the counts so far do
            counts.add(state.comparisons)
            continue
        frontier += [state.choose(c) for c in (1, 2)]
    return tuple(sorted(counts))
