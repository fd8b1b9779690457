"""What each figure draws, as DataFrames (figures.py only draws them; tests check these).

`tuned_counts`: one bar per grid value of a parameter (plus one per off-grid tuned value);
`tuning_paths`: per participant and comparison, the two values shown and the one chosen (the
effective choice); `evaluation_shares`: per moved parameter, the share of trials in which
participants named their own handover, with a Wilson interval over people (`clustered_wilson`:
one participant's trials are not independent).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from decimal import Decimal

import pandas as pd
from scipy.special import ndtri

from opto_cli.analysis.results import MovedParameter
from opto_cli.decimals import fmt
from opto_cli.protocol import Parameter

PATH_COLUMNS = ["participant", "session", "parameter", "comparison", "option_1", "option_2"]


def tuned_counts(tuned: pd.DataFrame, parameter: Parameter) -> pd.DataFrame:
    """How many participants tuned `parameter` to each value: one row per grid value
    (`Parameter.grid()`, count 0 included), then one per off-grid value someone tuned (the
    midpoint, say), in value order. Columns: value (float), value_text, participants (int),
    on_grid (bool). `tuned` is `Results.tuned` (participant, parameter, value_text)."""
    texts = tuned.loc[tuned["parameter"] == parameter.name, "value_text"]
    counts: dict[Decimal, int] = dict.fromkeys(parameter.grid(), 0)
    for text in texts:
        value = Decimal(str(text))
        counts[value] = counts.get(value, 0) + 1
    grid = set(parameter.grid())
    values = sorted(counts)
    return pd.DataFrame(
        {
            "value": pd.Series([float(v) for v in values], dtype=float),
            "value_text": pd.Series([fmt(v) for v in values], dtype=str),
            "participants": pd.Series([counts[v] for v in values], dtype="int64"),
            "on_grid": pd.Series([v in grid for v in values], dtype=bool),
        }
    )


def tuning_paths(
    trials: pd.DataFrame,
    order: Sequence[str],
    groups: Mapping[str, Sequence[str]] | None = None,
) -> pd.DataFrame:
    """Every effective tuning choice: participant, session, parameter, comparison, option_1
    and option_2 (the values shown in slots 1 and 2), choice (1, 2, or 0: no preference) and
    chosen (its value; NaN for no preference, which chose neither), floats, ordered by
    participant, parameter (tuning order) and comparison.

    `trials` is trials.csv (`Results.trials`): its tuning rows carry the effective choice of
    their comparison (undone choices are not there) and the values as exact text. A group's
    rows (`groups`: its name and parameters) give each of its parameters' path."""
    columns = [*PATH_COLUMNS, "choice", "chosen"]
    rows = trials[(trials["phase"] == "tuning") & trials["choice"].notna()]
    for name, members in (groups or {}).items():
        mine = rows["parameter"] == name
        if mine.any():
            each = [rows[mine].assign(parameter=m) for m in members]
            rows = pd.concat([rows[~mine], *each], ignore_index=True)
    if rows.empty:
        return pd.DataFrame(
            {c: pd.Series([], dtype=str if c in columns[:3] else float) for c in columns}
        )
    keys = ["participant", "session", "parameter", "comparison"]
    rows = rows.sort_values("handover", kind="stable").drop_duplicates([*keys, "slot"], keep="last")
    value = pd.Series(float("nan"), index=rows.index)
    for name in rows["parameter"].unique():
        mine = rows["parameter"] == name
        value[mine] = rows.loc[mine, name].astype(float)
    rows = rows.assign(value=value, comparison=rows["comparison"].astype("int64"))
    wide = rows.pivot_table(index=keys, columns="slot", values="value", aggfunc="last")
    wide = wide.dropna(subset=[c for c in (1, 2) if c in wide.columns])
    if not {1, 2} <= set(wide.columns):
        return tuning_paths(rows.iloc[:0], order)
    choice = rows.groupby(keys)["choice"].first().astype("int64")
    out = pd.DataFrame(
        {"option_1": wide[1], "option_2": wide[2], "choice": choice.reindex(wide.index)}
    ).reset_index()
    out["chosen"] = out["option_1"].where(out["choice"] == 1, out["option_2"])
    out["chosen"] = out["chosen"].mask(out["choice"] == 0)
    out = out.loc[:, columns]
    rank = {name: i for i, name in enumerate(order)}
    out = out.assign(_rank=out["parameter"].map(rank))
    out = out.sort_values(["participant", "session", "_rank", "comparison"], kind="stable")
    return out.drop(columns=["_rank"]).astype({"comparison": "int64", "choice": "int64"})


def wilson(successes: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (NaNs for n = 0)."""
    if n <= 0:
        return math.nan, math.nan
    return _wilson(successes / n, n, level)


def clustered_wilson(
    per_participant: Sequence[tuple[int, int]], level: float = 0.95
) -> tuple[float, float]:
    """The Wilson interval of the pooled share named own, at the effective sample size of
    trials clustered in participants (`(trials, named own)` each).

    n_eff = N / deff, deff = the cluster-robust variance of the pooled share (the ratio
    estimator's, with the k / (k − 1) correction) over the binomial one, at least 1. When
    everyone named all or none of theirs, deff cannot be estimated and each participant counts
    once (n_eff = k). Fewer than 2 participants: no interval across people (NaNs).
    """
    k = len(per_participant)
    total = sum(n for n, _ in per_participant)
    if k < 2 or total <= 0:
        return math.nan, math.nan
    named = sum(c for _, c in per_participant)
    p = named / total
    if 0 < p < 1:
        robust = k / (k - 1) * sum((c - p * n) ** 2 for n, c in per_participant) / total**2
        deff = max(1.0, robust / (p * (1 - p) / total))
        n_eff = total / deff
    else:
        n_eff = float(k)
    return _wilson(p, n_eff, level)


def _wilson(p: float, n: float, level: float) -> tuple[float, float]:
    z = float(ndtri(0.5 + level / 2))  # scipy.stats.norm.ppf, without importing scipy.stats
    denominator = 1 + z**2 / n
    centre = (p + z**2 / (2 * n)) / denominator
    half = z * math.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / denominator
    # The interval holds p; rounding left 5.6e-17 as the low end of p = 0 (three people who
    # all missed: a negative error bar, and matplotlib refused the figure).
    return max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half))


def evaluation_shares(
    per_parameter: Mapping[str, MovedParameter], level: float = 0.95
) -> pd.DataFrame:
    """Per moved parameter (in the order given): trials, participants, correct, share, and
    the interval's low and high ends: over people (`clustered_wilson`) when the trials are
    known per participant, else the plain Wilson interval of the trials."""
    records = []
    for name, moved in per_parameter.items():
        if moved.per_participant:
            low, high = clustered_wilson(moved.per_participant, level)
        else:
            low, high = wilson(moved.correct, moved.trials, level)
        share = moved.correct / moved.trials if moved.trials else math.nan
        records.append((name, moved.trials, moved.participants, moved.correct, share, low, high))
    columns = ["parameter", "trials", "participants", "correct", "share", "low", "high"]
    return pd.DataFrame.from_records(records, columns=columns).astype(
        {"trials": "int64", "participants": "int64", "correct": "int64", "share": float}
    )
