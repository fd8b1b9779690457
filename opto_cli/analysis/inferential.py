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
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy import stats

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


def w_plus(d: np.ndarray, axis: int = -1) -> np.ndarray:
    """W+ of each sample along `axis`: the ranks of the non-zero |d| (ties averaged, zeros
    dropped) summed over the positive d. Every rank is a multiple of 0.5 and every sum at most
    91 (n ≤ 13), so each W+ is exact, whatever order the ranks are added in."""
    x = np.moveaxis(d, axis, -1)
    ranks = stats.rankdata(np.where(x == 0, np.nan, np.abs(x)), axis=-1, nan_policy="omit")
    total: np.ndarray = np.sum(np.where(x > 0, ranks, 0.0), axis=-1)
    return total


def sign_flip_p(d: np.ndarray) -> float:
    """The two-sided exact sign-flip p of W+ that `scipy.stats.wilcoxon(method=
    PermutationMethod())` gives (the same `permutation_test` over all 2^n flips), with W+
    worked out for every flip at once: scipy's own statistic is called once per flip (~8,000
    calls for n = 13, most of `opto simulate power`'s time)."""
    res = stats.permutation_test(
        (d,),
        w_plus,
        permutation_type="samples",
        vectorized=True,
        n_resamples=stats.PermutationMethod().n_resamples,
        alternative="two-sided",
        axis=-1,
    )
    return float(res.pvalue)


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
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # scipy's small-sample advice
        # T = min(W+, W−) whatever the method; the permutation p is worked out below instead
        res = stats.wilcoxon(
            d,
            zero_method="wilcox",
            alternative="two-sided",
            method="approx" if method == "permutation" else method,
        )
        approx = stats.wilcoxon(
            d, zero_method="wilcox", correction=False, alternative="greater", method="approx"
        )
    z = float(approx.zstatistic)
    p = sign_flip_p(d) if method == "permutation" else float(res.pvalue)
    return Wilcoxon(
        test=test,
        n=n,
        n_used=used,
        statistic=float(res.statistic),
        p=p,
        z=z,
        r=z / math.sqrt(used),
        p_method=method,
    )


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
    res = stats.pearsonr(xs, ys)
    return Pearson(name, n, float(res.statistic), float(res.pvalue))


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
