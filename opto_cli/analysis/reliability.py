"""Internal consistency of each multi-item questionnaire scale: Cronbach's α.

α = k / (k − 1) · (1 − Σ var(item) / var(sum of items)), sample variances (n − 1), over the
participants who answered every item of the scale (listwise), after reverse scoring (an
unreversed item would pull α down). A single-item scale has no α; neither has a scale with
fewer than 2 complete answers or no variance in its sums.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import pandas as pd

from opto_cli.questionnaire import Instrument, Instruments


@dataclass(frozen=True)
class Alpha:
    """Cronbach's α of one scale, over `n` complete answers (None, with a note, if undefined)."""

    scale: str
    items: int
    n: int
    alpha: float | None
    note: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return {"alpha": self.alpha, "alpha_n": self.n, "alpha_note": self.note}


def item_matrix(
    answers: pd.DataFrame, instrument: Instrument, scale: str, wide: pd.DataFrame | None = None
) -> pd.DataFrame:
    """Participants × the scale's items, reverse scored, only participants who answered all.

    `wide`: the instrument's `answers_wide`, when the caller has it (one pivot per instrument,
    not one per scale)."""
    items = instrument.scale_items(scale)
    ids = [i.id for i in items]
    if wide is None:
        wide = answers_wide(answers, instrument)
    wide = wide.reindex(columns=ids).dropna()
    for item in items:
        if item.reverse:
            wide[item.id] = instrument.minimum + instrument.maximum - wide[item.id]
    return wide


def answers_wide(answers: pd.DataFrame, instrument: Instrument) -> pd.DataFrame:
    """Participants × the instrument's items: each participant's last score per item."""
    return _wide(_last_scores(answers), instrument.name)


def _last_scores(answers: pd.DataFrame) -> pd.Series:
    """Each (instrument, participant, item)'s last score, in one grouping of every answer (a
    pivot table per instrument cost most of the α's time)."""
    return answers.groupby(["instrument", "participant", "item"])["score"].last()


def _wide(last: pd.Series, instrument: str) -> pd.DataFrame:
    """One instrument's participants × items of `_last_scores`."""
    if instrument not in last.index.unique("instrument"):
        return pd.DataFrame()
    return last.xs(instrument, level="instrument").unstack("item")


def cronbach_alpha(matrix: pd.DataFrame, scale: str = "") -> Alpha:
    """Cronbach's α of a complete participants × items matrix (already reverse scored)."""
    values = matrix.to_numpy(dtype=float)
    n, k = values.shape
    if k < 2:
        return Alpha(scale, k, n, None, "a single item")
    if n < 2:
        return Alpha(scale, k, n, None, f"{n} complete answer(s), α needs 2")
    total = values.sum(axis=1).var(ddof=1)
    if total == 0:
        return Alpha(scale, k, n, None, "no variance in the scale's sums")
    items = values.var(axis=0, ddof=1).sum()
    return Alpha(scale, k, n, float(k / (k - 1) * (1 - items / total)))


def scale_alphas(answers: pd.DataFrame, instruments: Instruments) -> dict[str, Alpha]:
    """Cronbach's α of every scale the instruments define, by scale name."""
    out = {}
    last = None if answers.empty else _last_scores(answers)
    for inst in instruments.instruments.values():
        wide = None if last is None else _wide(last, inst.name)
        for scale in inst.scales():
            if wide is None:
                size = len(inst.scale_items(scale))
                out[scale] = Alpha(scale, size, 0, None, "no answers")
                continue
            out[scale] = cronbach_alpha(item_matrix(answers, inst, scale, wide), scale)
    return out
