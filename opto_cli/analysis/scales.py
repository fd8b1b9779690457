"""Scoring the questionnaires: each scale's score per participant, and its summary.

A scale (an instrument's total, or one of its subscales) is the mean of its items after reverse
scoring (min + max − answer). A participant gets a scale score only when every one of its items
is answered; a partly answered scale is left out and listed, so n says who answered it all.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import pandas as pd

from opto_cli.analysis.descriptive import Summary, summary
from opto_cli.analysis.reliability import Alpha
from opto_cli.questionnaire import Instruments


def scale_scores(answers: pd.DataFrame, instruments: Instruments) -> tuple[pd.DataFrame, list[str]]:
    """Long table (participant, scale, score) and a note per partly answered scale."""
    columns = ["participant", "scale", "score"]
    if answers.empty:
        return pd.DataFrame(columns=columns), []
    key = pd.DataFrame(
        [
            {
                "instrument": inst.name,
                "item": item.id,
                "scale": scale,
                "reverse": item.reverse,
                "flip": inst.minimum + inst.maximum,
                "size": len(inst.scale_items(scale)),
            }
            for inst in instruments.instruments.values()
            for scale in inst.scales()
            for item in inst.scale_items(scale)
        ]
    )
    scored = answers.merge(key, on=["instrument", "item"], how="inner")
    value = scored["score"].where(~scored["reverse"], scored["flip"] - scored["score"])
    scored = scored.assign(value=value)
    grouped = scored.groupby(["participant", "scale"], sort=False).agg(
        score=("value", "mean"), answered=("value", "size"), size=("size", "first")
    )
    grouped = grouped.reset_index()
    full = grouped["answered"] == grouped["size"]
    notes = [
        f"{r['participant']} {r['scale']}: not scored, {int(r['size']) - int(r['answered'])} of "
        f"{int(r['size'])} items unanswered"
        for r in grouped[~full].to_dict("records")
    ]
    order = {s: i for i, s in enumerate(instruments.scales())}
    out = grouped.loc[full, columns].assign(_o=lambda f: f["scale"].map(order))
    out = out.sort_values(["participant", "_o"], kind="stable").drop(columns="_o")
    return out.reset_index(drop=True), sorted(notes)


@dataclass(frozen=True)
class ScaleSummary:
    """One scale's scores over the participants who answered every item of it."""

    scale: str
    instrument: str
    title: str
    when: str
    items: int
    range: tuple[int, int]
    agree_at: int
    scores: Summary
    agree: int | None
    """How many scored at or above `agree_at` (None when nobody was scored)."""
    alpha: Alpha | None = None
    """Cronbach's α (reliability.py)."""

    def as_dict(self) -> dict[str, Any]:
        return {
            "scale": self.scale,
            "instrument": self.instrument,
            "title": self.title,
            "when": self.when,
            "items": self.items,
            "range": list(self.range),
            "agree_at": self.agree_at,
            **self.scores.as_dict(),
            "agree": self.agree,
            **(self.alpha.as_dict() if self.alpha else {}),
        }


@dataclass(frozen=True)
class ItemAgreement:
    """One item: n, mean as answered (before reverse scoring), and how many agreed."""

    instrument: str
    item: str
    label: str
    reverse: bool
    n: int
    mean: float | None
    agree: int

    def as_dict(self) -> dict[str, Any]:
        return {
            "instrument": self.instrument,
            "item": self.item,
            "label": self.label,
            "reverse": self.reverse,
            "n": self.n,
            "mean": self.mean,
            "agree": self.agree,
        }


def scale_summary(
    scores: pd.DataFrame, instruments: Instruments, alphas: Mapping[str, Alpha] | None = None
) -> list[ScaleSummary]:
    """Per scale, in the file's order: its mean ± SD, n, how many agree (score ≥ `agree`) and
    its Cronbach's α where given."""
    out = []
    for inst in instruments.instruments.values():
        for scale in inst.scales():
            values = scores.loc[scores["scale"] == scale, "score"]
            s = summary(values)
            out.append(
                ScaleSummary(
                    scale=scale,
                    instrument=inst.name,
                    title=inst.title,
                    when=inst.when,
                    items=len(inst.scale_items(scale)),
                    range=(inst.minimum, inst.maximum),
                    agree_at=inst.agree,
                    scores=s,
                    agree=int((values >= inst.agree).sum()) if s.n else None,
                    alpha=(alphas or {}).get(scale),
                )
            )
    return out


def item_agreement(answers: pd.DataFrame, instruments: Instruments) -> list[ItemAgreement]:
    """Per item: n, mean (as answered, before reverse scoring) and how many answered ≥ `agree`."""
    out = []
    empty = answers["score"].iloc[:0]
    # one grouping, not two comparisons of every answer per item (seconds on a study)
    by_item = dict(iter(answers.groupby(["instrument", "item"], sort=False)["score"]))
    for inst in instruments.instruments.values():
        for item in inst.items:
            values = by_item.get((inst.name, item.id), empty)
            out.append(
                ItemAgreement(
                    instrument=inst.name,
                    item=item.id,
                    label=item.label,
                    reverse=item.reverse,
                    n=len(values),
                    mean=float(values.mean()) if len(values) else None,
                    agree=int((values >= inst.agree).sum()),
                )
            )
    return out


def scores_wide(scores: pd.DataFrame) -> pd.DataFrame:
    """One row per participant, one column per scale."""
    if scores.empty:
        return pd.DataFrame(columns=["participant"])
    wide = scores.pivot(index="participant", columns="scale", values="score")
    wide.columns = [str(c) for c in wide.columns]
    return wide.reset_index()
