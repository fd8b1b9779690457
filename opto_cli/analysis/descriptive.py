"""Per-participant tables and their summaries: success, comparisons, tuned values, evaluation
and fluency. Functions take the loaded tables (`load.Study`) and return DataFrames; a column
of values is summarised as a `Summary`.

SDs are sample SDs (n − 1); a summary of fewer than two values has no SD.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from decimal import Decimal
from typing import Any

import numpy as np
import pandas as pd

from opto_cli.analysis import fluency
from opto_cli.protocol import Parameter
from opto_cli.vocab import Phase

BLOCKS: dict[Phase, str] = {"practice_before": "before", "practice_after": "after"}
"""Fluency before tuning is the first practice block, after tuning the second."""


@dataclass(frozen=True)
class Summary:
    """n, mean, SD (n − 1), min and max of the non-missing values (None where undefined)."""

    n: int
    mean: float | None
    sd: float | None
    min: float | None
    max: float | None

    def as_dict(self) -> dict[str, Any]:
        return {"n": self.n, "mean": self.mean, "sd": self.sd, "min": self.min, "max": self.max}


def summary(values: Any) -> Summary:
    """The `Summary` of the non-missing values."""
    v = pd.Series(values, dtype=float).dropna().to_numpy()
    n = len(v)
    return Summary(
        n=n,
        mean=float(v.mean()) if n else None,
        sd=float(v.std(ddof=1)) if n > 1 else None,
        min=float(v.min()) if n else None,
        max=float(v.max()) if n else None,
    )


def success_by_participant(handovers: pd.DataFrame) -> pd.DataFrame:
    """Handovers, failures and success rate (1 − failed / total) per participant, all phases."""
    grouped = handovers.groupby("participant", sort=True)["success"]
    failed = (~handovers["success"]).groupby(handovers["participant"], sort=True).sum()
    out = pd.DataFrame({"handovers": grouped.size(), "failed": failed})
    out["success_rate"] = 1.0 - out["failed"] / out["handovers"]
    return out.reset_index()


def failures(handovers: pd.DataFrame) -> pd.DataFrame:
    """Failed handovers by reason and phase."""
    failed = handovers[~handovers["success"]]
    counts = failed.groupby(["failure", "phase"], sort=True).size()
    return counts.rename("count").reset_index()


def session_codes(*frames: pd.DataFrame) -> tuple[list[np.ndarray], list[tuple[Any, Any]]]:
    """Each row's (participant, session) as an integer, the same in all `frames`, and the
    (participant, session) of each integer: matching sessions by integers, not by hashing
    their texts on every row (648,000 activity rows in a study of 1,000). A table's rows come
    session by session (read file by file), so only the first row of each run is looked up."""
    known: dict[tuple[Any, Any], int] = {}
    out = []
    for frame in frames:
        who = frame["participant"].to_numpy(dtype=object)
        which = frame["session"].to_numpy(dtype=object)
        n = len(who)
        new = np.ones(n, dtype=bool)
        new[1:] = (who[1:] != who[:-1]) | (which[1:] != which[:-1])
        starts = np.flatnonzero(new)
        ids = [known.setdefault((who[i], which[i]), len(known)) for i in starts.tolist()]
        out.append(np.repeat(np.asarray(ids, dtype=np.int64), np.diff(np.r_[starts, n])))
    return out, list(known)


def full_sessions(frame: pd.DataFrame, sessions: pd.DataFrame) -> pd.DataFrame:
    """The rows of a table that come from full sessions (not `opto evaluate` ones), in order:
    what an inner merge with the full sessions' keys gives when each is listed once."""
    full = sessions.loc[sessions["kind"] == "full", ["participant", "session"]]
    if full.duplicated().any():  # a key listed twice: the merge repeats its rows
        return frame.merge(full, on=["participant", "session"], how="inner")
    (rows, kept), _ = session_codes(frame, full)
    return frame[np.isin(rows, kept)].reset_index(drop=True)


def comparisons(
    choices: pd.DataFrame, tuned: pd.DataFrame, order: Sequence[str]
) -> tuple[pd.DataFrame, list[str]]:
    """Comparisons (effective choices) and seconds per participant and finished parameter.

    A parameter counts once its tuned.csv row exists. Returns the long table (participant,
    parameter, comparisons, no_preference: how many of them were answered 0, seconds,
    recorded, the comparisons tuned.csv states) and a note for every participant and parameter
    where the two counts differ.
    """
    # an objects study tunes each parameter once per object: its blocks are counted apart
    keys = [
        "participant",
        "session",
        *(["object"] if "object" in tuned.columns else []),
        "parameter",
    ]
    grouped = choices.assign(_zero=choices["choice"] == 0).groupby(keys)
    counts = pd.concat(
        [grouped.size().rename("counted"), grouped["_zero"].sum().rename("zeros")], axis=1
    )
    t = tuned.loc[:, [*keys, "comparisons", "seconds"]]
    t = t.merge(counts.reset_index(), on=keys, how="left")
    t["counted"] = t["counted"].fillna(0).astype(int)
    t["zeros"] = t["zeros"].fillna(0).astype(int)
    differ = t[t["comparisons"].to_numpy() != t["counted"].to_numpy()]
    notes = [
        f"{r.participant} {r.parameter}: tuned.csv says {r.comparisons} comparisons, "
        f"choices.csv holds {r.counted} standing choices (the latter is used)"
        for r in differ.itertuples()
    ]
    rank = {name: i for i, name in enumerate(order)}
    out = pd.DataFrame(
        {
            "participant": t["participant"],
            "parameter": t["parameter"],
            "comparisons": t["counted"],
            "no_preference": t["zeros"],
            "seconds": t["seconds"],
            "recorded": t["comparisons"],
            "_rank": t["parameter"].map(rank),
        }
    )
    out = out.sort_values(["participant", "_rank"], kind="stable").drop(columns="_rank")
    return out.reset_index(drop=True), notes


def comparison_totals(
    per_parameter: pd.DataFrame,
    order: Sequence[str],
    together: Sequence[Sequence[str]] = (),
) -> pd.DataFrame:
    """Total comparisons and seconds per participant who finished every parameter; a group
    tuned together (`together`) counts once, by its first parameter's row."""
    grouped = per_parameter.groupby("participant", sort=True)
    finished = grouped["parameter"].nunique()
    again = [name for group in together for name in group[1:]]
    counted = per_parameter[~per_parameter["parameter"].isin(again)] if again else per_parameter
    out = counted.groupby("participant", sort=True).agg(
        comparisons=("comparisons", "sum"),
        no_preference=("no_preference", "sum"),
        seconds=("seconds", "sum"),
    )
    return out[finished.reindex(out.index) == len(order)].reset_index()


def tuned_values(tuned: pd.DataFrame) -> pd.DataFrame:
    """participant, parameter, value (float) and value_text (exact) of every tuned parameter
    (and its object, in a study with objects)."""
    block = ["object"] if "object" in tuned.columns else []
    cols = ["participant", *block, "parameter", "value", "value_text"]
    return tuned.loc[:, cols].sort_values(["parameter", "participant"]).reset_index(drop=True)


def offsets(values: pd.DataFrame, parameter: Parameter) -> np.ndarray:
    """Exact value − midpoint of one parameter's tuned values (Decimal arithmetic, then float)."""
    texts = values.loc[values["parameter"] == parameter.name, "value_text"].tolist()
    return np.array([float(Decimal(t) - parameter.midpoint) for t in texts], dtype=float)


def evaluation_by_parameter(evaluation: pd.DataFrame, order: Sequence[str]) -> pd.DataFrame:
    """Per moved parameter: trials, participants, correct answers and their share."""
    grouped = evaluation.groupby("parameter")
    out = grouped.agg(
        trials=("correct", "size"),
        participants=("participant", "nunique"),
        correct=("correct", "sum"),
    )
    out["share"] = out["correct"] / out["trials"]
    out = out.reindex([p for p in order if p in out.index])
    return out.rename_axis("parameter").reset_index()


def evaluation_scores(evaluation: pd.DataFrame) -> pd.DataFrame:
    """Per participant: trials and how many of them they named their own handover in."""
    grouped = evaluation.groupby("participant", sort=True)["correct"]
    return pd.DataFrame({"trials": grouped.size(), "correct": grouped.sum()}).reset_index()


def unmeasured_sessions(handovers: pd.DataFrame, activities: pd.DataFrame) -> list[str]:
    """Sessions ("P07/S1") with practice handovers but no activity timeline at all.

    A `--robot manual` session (or a robot server without the timeline capability) measures
    no activity: its fluency is not measured, never computed as if nobody moved.
    """
    practice = handovers[handovers["phase"].isin(list(BLOCKS))]
    (with_practice, timed), keys = session_codes(practice, activities)
    missing = np.setdiff1d(with_practice, timed)
    return sorted(f"{keys[i][0]}/{keys[i][1]}" for i in missing.tolist())


def fluency_blocks(
    handovers: pd.DataFrame, activities: pd.DataFrame, unmeasured: Sequence[str] = ()
) -> pd.DataFrame:
    """Fluency of each participant's practice blocks: participant, block (before|after), ...

    The `unmeasured` sessions ("P07/S1": `unmeasured_sessions`, no timeline) are left out.
    """
    practice = handovers[handovers["phase"].isin(list(BLOCKS))]
    if unmeasured:
        key = practice["participant"] + "/" + practice["session"]
        practice = practice[~key.isin(list(unmeasured))]
    keys = ["participant", "session", "phase"]
    # merged on (session as an integer, handover): the same rows as on the texts, in order
    (mine, theirs), _ = session_codes(activities, practice)
    act = (
        activities.assign(_session=mine)
        .merge(
            practice.loc[:, ["phase", "handover"]].assign(_session=theirs),
            on=["_session", "handover"],
            how="inner",
        )
        .drop(columns=["_session"])
    )
    blocks = fluency.block_fluency(practice, act, keys)
    blocks.insert(2, "block", blocks["phase"].map(BLOCKS))
    return blocks.drop(columns=["phase"]).sort_values(
        ["participant", "block"], ascending=[True, False]
    )


def fluency_wide(blocks: pd.DataFrame) -> pd.DataFrame:
    """One row per participant: each metric before, after and the change (after − before)."""
    wide = blocks.pivot_table(index="participant", columns="block", values=list(fluency.METRICS))
    out = pd.DataFrame(index=wide.index)
    for metric in fluency.METRICS:
        for block in ("before", "after"):
            column = (metric, block)
            out[f"{metric}_{block}"] = wide[column] if column in wide.columns else np.nan
        out[f"{metric}_change"] = out[f"{metric}_after"] - out[f"{metric}_before"]
    return out.reset_index()


@dataclass(frozen=True)
class Share:
    """How many of n participants tuned a parameter to one value, and their share."""

    n: int
    count: int
    share: float | None

    def as_dict(self) -> dict[str, Any]:
        return {"n": self.n, "count": self.count, "share": self.share}


def share_at(values: pd.DataFrame, parameter: Parameter, target: Decimal) -> Share:
    """How many participants tuned `parameter` to exactly `target` (e.g. the side's centre)."""
    texts = values.loc[values["parameter"] == parameter.name, "value_text"].tolist()
    n = len(texts)
    count = sum(Decimal(t) == target for t in texts)
    return Share(n, count, count / n if n else None)


@dataclass(frozen=True)
class ParameterInfo:
    """A parameter's row of the protocol's table, as the report and stats.json show it."""

    label: str
    unit: str
    min: float
    step: float
    max: float
    midpoint: float

    def as_dict(self) -> dict[str, Any]:
        return {
            "label": self.label,
            "unit": self.unit,
            "min": self.min,
            "step": self.step,
            "max": self.max,
            "midpoint": self.midpoint,
        }


def parameter_info(parameters: Mapping[str, Parameter]) -> dict[str, ParameterInfo]:
    return {
        name: ParameterInfo(
            label=p.label,
            unit=p.unit,
            min=float(p.minimum),
            step=float(p.step),
            max=float(p.maximum),
            midpoint=float(p.midpoint),
        )
        for name, p in parameters.items()
    }


@dataclass(frozen=True)
class Sample:
    """Who took part, as a paper's Participants paragraph reports it."""

    n: int
    ages: int
    """How many gave their age."""
    age_mean: float | None
    age_sd: float | None
    age_min: int | None
    age_max: int | None
    gender: Mapping[str, int]
    handedness: Mapping[str, int]

    def as_dict(self) -> dict[str, Any]:
        return {
            "n": self.n,
            "age": {
                "n": self.ages,
                "mean": self.age_mean,
                "sd": self.age_sd,
                "min": self.age_min,
                "max": self.age_max,
            },
            "gender": dict(self.gender),
            "handedness": dict(self.handedness),
        }


def sample(info: pd.DataFrame, participants: Sequence[str]) -> Sample:
    """The sample of `participants` from their participant.json rows (participant, key, value);
    a field nobody gave is counted as `not given`."""

    def counts(key: str) -> dict[str, int]:
        given = info[info["key"] == key].set_index("participant")["value"]
        if given.index.is_unique:  # a dict's lookups, not a Series.get per participant
            told = dict(zip(given.index.tolist(), given.tolist(), strict=True))
            values = [str(told.get(p, "not given")) for p in participants]
        else:
            values = [str(given.get(p, "not given")) for p in participants]
        return {v: values.count(v) for v in sorted(set(values))}

    ages = pd.to_numeric(
        info.loc[(info["key"] == "age") & info["participant"].isin(list(participants)), "value"],
        errors="coerce",
    ).dropna()
    return Sample(
        n=len(participants),
        ages=len(ages),
        age_mean=float(ages.mean()) if len(ages) else None,
        age_sd=float(ages.std(ddof=1)) if len(ages) > 1 else None,
        age_min=int(ages.min()) if len(ages) else None,
        age_max=int(ages.max()) if len(ages) else None,
        gender=counts("gender"),
        handedness=counts("handedness"),
    )
