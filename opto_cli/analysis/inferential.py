"""The tests the paper reports: Wilcoxon signed-rank (one-sample and paired) and Pearson's r.

Wilcoxon signed-rank, two-sided (`scipy.stats.wilcoxon`), on differences d (value − midpoint,
or after − before):

- zeros (d = 0) are dropped before ranking (`zero_method="wilcox"`, Wilcoxon's own rule);
  `n` counts every pair, `n_used` the non-zero ones the test ranks;
- tied |d| get their average rank;
- the p value is exact when there are no ties or zeros and n ≤ 50, an exact sign-flip
  permutation test when there are ties or zeros and n ≤ 13 (all 2^n flips), else the normal
  approximation with the tie-corrected variance and no continuity correction — what
  `scipy.stats.wilcoxon`'s `method="auto"` does, chosen here explicitly so it can be reported;
- `statistic` is scipy's two-sided T = min(W+, W−);
- z always comes from the normal approximation (`method="approx"`, tie-corrected, no continuity
  correction) and is signed: z = (W+ − n'(n'+1)/4) / σ, positive when the differences lean
  positive (after > before; value > midpoint); r = z / √n' with n' = `n_used`.

Too few: with n' < `MIN_USED` (6) non-zero differences the smallest two-sided exact p is
2 / 2^n' ≥ 0.0625, so the test cannot find anything at the 5 % level; called with
`min_used=MIN_USED` (as the analysis does) it then reports no statistic, only n, n' and a
note. Pearson's r needs 3 pairs and two non-constant variables.

Every p, z and r is worked out here with numpy and scipy.special, by the same operations
scipy.stats does (bit for bit the same numbers: tests/analysis compares them): `scipy.stats`
takes about 1.5 s to import (scipy 1.17 parses its functions' docstrings), so it is imported
only for a nearly constant variable (its warning) and by `--pratt`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy import special

EXACT_MAX_N = 50
PERMUTATION_MAX_N = 13
MIN_USED = 6
"""Non-zero differences a Wilcoxon signed-rank test needs before p can fall below 0.05."""
PEARSON_MIN_N = 3

METHOD_TEXT = {"exact": "exact", "permutation": "exact (sign-flip)", "approx": "normal approx."}
"""How each p method reads in the report."""


@dataclass(frozen=True)
class Wilcoxon:
    """One Wilcoxon signed-rank test; None where it cannot be computed (see `note`)."""

    test: str
    n: int
    n_used: int
    statistic: float | None
    p: float | None
    z: float | None
    r: float | None
    p_method: str | None
    zero_method: str = "wilcox"
    note: str | None = None
    too_few: bool = False
    """True when n' is below the test's minimum (then statistic, p, z and r are None)."""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Pearson:
    """Pearson's product-moment correlation, two-sided."""

    test: str
    n: int
    r: float | None
    p: float | None
    note: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def p_method(d: np.ndarray) -> str:
    """Which p value `scipy.stats.wilcoxon(method="auto")` computes for these differences."""
    n = len(d)
    nonzero = np.abs(d[d != 0])
    ties = len(np.unique(nonzero)) < len(nonzero)
    if n <= EXACT_MAX_N and not ties and len(nonzero) == n:
        return "exact"
    if n <= PERMUTATION_MAX_N and (ties or len(nonzero) < n):
        return "permutation"
    return "approx"


def _nonzero_ranks(d: np.ndarray) -> np.ndarray:
    """The average ranks of the non-zero |d| among themselves, 0 where d is 0."""
    x = np.where(d == 0, np.nan, np.abs(d))
    ranks, _ = _average_ranks(x)
    return np.where(np.isnan(x), 0.0, ranks)


def sign_flip_p(d: np.ndarray) -> float:
    """The two-sided exact sign-flip p of W+ that `scipy.stats.wilcoxon(method=
    PermutationMethod())` gives: its `permutation_test` over all 2^n flips (n ≤ 13), each
    flip's W+ exact, counted within scipy's relative tolerance (100 epsilons) of the observed
    W+ on either side, each count over 2^n, the smaller doubled and capped at 1."""
    x = np.asarray(d, dtype=float)
    ranks = _nonzero_ranks(x)
    flips = (np.arange(2 ** len(x))[:, None] >> np.arange(len(x))[::-1]) & 1
    signs = np.where(flips == 1, -1.0, 1.0)
    null = np.sum(np.where(signs * x > 0, ranks, 0.0), axis=-1)
    observed = np.sum(np.where(x > 0, ranks, 0.0))
    gamma = abs(np.finfo(float).eps * 100 * observed)
    total = float(len(null))
    less = float(np.count_nonzero(null <= observed + gamma)) / total
    greater = float(np.count_nonzero(null >= observed - gamma)) / total
    return float(np.clip(min(less, greater) * 2, 0.0, 1.0))


def exact_p(w: float, n: int) -> float:
    """The two-sided exact p of W+ = `w` among `n` non-zero differences without ties, as
    `scipy.stats.wilcoxon(method="exact")` gives it: W+'s null distribution built as scipy
    builds it, each tail summed as scipy sums it (from the nearer end), twice the smaller tail,
    capped at 1."""
    pmf = _wilcoxon_null(n)
    mean = n * (n + 1) / 4

    def cdf(k: int) -> float:
        return float(pmf[: k + 1].sum()) if k <= mean else float(1 - pmf[k + 1 :].sum())

    def sf(k: int) -> float:
        return float(pmf[k:].sum()) if k <= mean else float(1 - pmf[:k].sum())

    p = 2 * np.minimum(sf(math.floor(w)), cdf(math.ceil(w)))
    return float(np.clip(p, 0, 1))


def _wilcoxon_null(n: int) -> np.ndarray:
    """P(W+ = r), r = 0 … n(n+1)/2, with no ties or zeros: scipy's `_get_wilcoxon_distr`,
    step for step (each rank k halves the distribution and adds it shifted by k)."""
    c = np.ones(1, dtype=np.float64)
    for k in range(1, n + 1):
        previous = c
        c = np.zeros(k * (k + 1) // 2 + 1, dtype=np.float64)
        m = len(previous)
        c[:m] = previous * 0.5
        c[-m:] += previous * 0.5
    return c


def wilcoxon(
    differences: Any, test: str = "wilcoxon signed-rank, two-sided", min_used: int = 1
) -> Wilcoxon:
    """A two-sided Wilcoxon signed-rank test on differences (NaNs dropped); see the module doc.

    Below `min_used` non-zero differences it reports no statistic (`too_few`).
    """
    d = np.asarray(differences, dtype=float)
    d = d[~np.isnan(d)]
    n = len(d)
    used = int(np.count_nonzero(d))
    if used == 0:
        return Wilcoxon(test, n, 0, None, None, None, None, None, note="no non-zero difference")
    if used < min_used:
        note = f"too few: n′ = {used} non-zero differences, the test needs {min_used}"
        return Wilcoxon(test, n, used, None, None, None, None, None, note=note, too_few=True)
    method = p_method(d)
    w_up, w_down, z = _signed_ranks(d)
    statistic = min(w_up, w_down)  # scipy's two-sided T, whatever the method
    if method == "approx":
        p = float(2 * special.ndtr(-abs(z)))
    elif method == "permutation":
        p = sign_flip_p(d)
    else:
        p = exact_p(w_up, used)
    return Wilcoxon(
        test=test,
        n=n,
        n_used=used,
        statistic=statistic,
        p=p,
        z=z,
        r=z / math.sqrt(used),
        p_method=method,
    )


def _signed_ranks(d: np.ndarray) -> tuple[float, float, float]:
    """W+, W− and z of `scipy.stats.wilcoxon(d, zero_method="wilcox", correction=False,
    method="approx")`, by its own steps: zeros dropped, |d| ranked with ties averaged, the
    variance tie-corrected. Every rank is a multiple of 0.5 and every sum exact, so W± are
    exact; z is the same division of the same float64 values."""
    x = np.where(d == 0, np.nan, d)
    count = float(len(x) - np.count_nonzero(np.isnan(x)))
    ranks, ties = _average_ranks(np.abs(x))
    up = float(np.sum((x > 0).astype(float) * ranks))
    down = float(np.sum((x < 0).astype(float) * ranks))
    mean = count * (count + 1.0) * 0.25
    variance = count * (count + 1.0) * (2.0 * count + 1.0)
    se = np.sqrt((variance - np.sum(ties**3 - ties) / 2) / 24)
    return up, down, float((up - mean) / se)


def _average_ranks(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """scipy's `_rankdata(x, "average", return_ties=True)` of a 1-d array: the ranks (ties
    averaged; each NaN ranked alone, last) and the size of each run of equal values at the
    run's first sorted position (0 elsewhere)."""
    n = len(x)
    order = np.argsort(x, kind="stable")
    y = x[order]
    first = np.concatenate([[True], y[:-1] != y[1:]])
    starts = np.arange(n)[first]
    counts = np.diff(starts, append=n)
    ranks = np.empty(n)
    ranks[order] = np.repeat(np.arange(1, n + 1, dtype=float)[first] + (counts - 1.0) / 2, counts)
    ties = np.zeros(n)
    ties[first] = counts
    return ranks, ties


def one_sample(values: Any, centre: float, test: str | None = None, min_used: int = 1) -> Wilcoxon:
    """Values against a fixed centre (the paper: tuned values against the range's midpoint)."""
    d = np.asarray(values, dtype=float) - centre
    name = test or "wilcoxon signed-rank, one-sample against the midpoint, two-sided"
    return wilcoxon(d, name, min_used)


def paired(before: Any, after: Any, min_used: int = 1) -> Wilcoxon:
    """Paired before/after values (after − before), pairs with a missing side dropped."""
    b = np.asarray(before, dtype=float)
    a = np.asarray(after, dtype=float)
    return wilcoxon(a - b, "wilcoxon signed-rank, paired (after − before), two-sided", min_used)


def pearson(x: Any, y: Any) -> Pearson:
    """Pearson's r and its two-sided p over the pairs where both are present."""
    xs = np.asarray(x, dtype=float)
    ys = np.asarray(y, dtype=float)
    keep = ~(np.isnan(xs) | np.isnan(ys))
    xs, ys = xs[keep], ys[keep]
    n = len(xs)
    name = "pearson correlation, two-sided"
    if n < PEARSON_MIN_N:
        return Pearson(name, n, None, None, note=f"fewer than {PEARSON_MIN_N} pairs")
    if np.all(xs == xs[0]) or np.all(ys == ys[0]):
        return Pearson(name, n, None, None, note="one of the two is constant")
    r = _pearson_r(xs, ys)
    if r is None:  # nearly constant: scipy's warning says r may be inaccurate
        from scipy import stats

        res = stats.pearsonr(xs, ys)
        return Pearson(name, n, float(res.statistic), float(res.pvalue))
    # under no correlation r is beta-distributed on (−1, 1) with a = b = n/2 − 1
    ab = np.float64(n / 2 - 1)
    p = 2 * special.betaincc(ab, ab, (abs(r) + 1) / 2)
    return Pearson(name, n, float(r), float(p))


def _pearson_r(x: np.ndarray, y: np.ndarray) -> np.float64 | None:
    """`scipy.stats.pearsonr`'s r of two non-constant float arrays, by its own steps (each
    centred, scaled by its largest deviation, normalised); None where scipy would warn that
    a variable is nearly constant."""
    threshold = np.finfo(float).eps ** 0.75
    units = []
    for v in (x, y):
        mean = np.mean(v, axis=-1, keepdims=True)
        centred = v - mean
        largest = np.max(np.abs(centred), axis=-1, keepdims=True)
        norm = largest * np.linalg.norm(centred / largest, ord=2, axis=-1, keepdims=True)
        if np.any(norm < threshold * np.abs(mean)):
            return None
        units.append(centred / norm)
    r: np.float64 = np.clip(np.vecdot(units[0], units[1]), -1.0, 1.0)
    return r


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p values, in the order given: the i-th smallest p (of m) is
    multiplied by m − i + 1, kept at least the one before it, and at most 1. It keeps the
    family-wise error rate at α for any dependence between the tests."""
    m = len(p_values)
    order = sorted(range(m), key=lambda i: p_values[i])
    adjusted = [0.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p_values[i]))
        adjusted[i] = running
    return adjusted
