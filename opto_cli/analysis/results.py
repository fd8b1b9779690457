"""Everything `opto analyze` reports, computed once from a loaded study.

`analyse(study)` returns `Results`: the per-participant table (summary.csv), the frames the
figures draw, and `stats`, a typed `Stats` with every figure, its n and, for a test, its
statistic and p. The report reads `Stats` by attribute; `Stats.as_dict()` is stats.json.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from decimal import Decimal
from typing import Any

import numpy as np
import pandas as pd

from opto_cli import __version__
from opto_cli.analysis import descriptive as desc
from opto_cli.analysis import export, fluency, reliability
from opto_cli.analysis import inferential as inf
from opto_cli.analysis import scales as quest
from opto_cli.analysis.descriptive import ParameterInfo, Share, Summary
from opto_cli.analysis.inferential import Pearson, Wilcoxon
from opto_cli.analysis.load import Skipped, Study
from opto_cli.analysis.scales import ItemAgreement, ScaleSummary
from opto_cli.protocol import Parameter

FORMAT = 1
"""stats.json's layout version."""


# -- the parts of stats.json ----------------------------------------------------------------


@dataclass(frozen=True)
class ProtocolUsed:
    name: str
    sha256: str
    sessions: int

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "sha256": self.sha256, "sessions": self.sessions}


POOLED = ("comparisons", "tuned", "evaluation", "fluency")
"""stats.json's sections that a study with objects gives per object only (`objects`)."""


@dataclass(frozen=True)
class DataUsed:
    """Who and what the figures are computed from, and what was left out and why."""

    participants: int
    sessions: tuple[str, ...]
    left_out: tuple[str, ...]
    skipped: tuple[Skipped, ...]
    notes: tuple[str, ...]
    pilots: tuple[str, ...] = ()
    """Participants analysed from a pilot session (`--include-pilot`, or a simulated study)."""
    simulated: tuple[str, ...] = ()
    """Of those, the ones a simulated participant answered."""
    evaluates: Mapping[str, str] = field(default_factory=dict)
    """Each used evaluation session (`opto evaluate`) and the tuning it evaluated."""

    def as_dict(self) -> dict[str, Any]:
        return {
            "participants": self.participants,
            "sessions": list(self.sessions),
            "evaluates": dict(self.evaluates),
            "pilots": list(self.pilots),
            "simulated": list(self.simulated),
            "left_out": list(self.left_out),
            "skipped": [{"what": s.what, "problem": s.problem} for s in self.skipped],
            "notes": list(self.notes),
        }


@dataclass(frozen=True)
class HandoverCount:
    total: int
    per_participant: Summary

    def as_dict(self) -> dict[str, Any]:
        return {"total": self.total, "per_participant": self.per_participant.as_dict()}


@dataclass(frozen=True)
class FailureCount:
    failure: str
    phase: str
    count: int

    def as_dict(self) -> dict[str, Any]:
        return {"failure": self.failure, "phase": self.phase, "count": self.count}


@dataclass(frozen=True)
class SuccessRate:
    """The success rate per participant (1 − failed / all of their handovers), every phase."""

    rate: Summary
    handovers: int
    failed: int
    failures: tuple[FailureCount, ...]

    def as_dict(self) -> dict[str, Any]:
        return {
            **self.rate.as_dict(),
            "handovers": self.handovers,
            "failed": self.failed,
            "failures": [f.as_dict() for f in self.failures],
        }


@dataclass(frozen=True)
class Effort:
    """Comparisons and seconds per participant (of one parameter, or in total), and how many
    of the comparisons were answered 0 (no preference) and by how many participants."""

    comparisons: Summary
    seconds: Summary
    no_preference: int = 0
    no_preference_participants: int = 0

    def as_dict(self) -> dict[str, Any]:
        return {
            "comparisons": self.comparisons.as_dict(),
            "seconds": self.seconds.as_dict(),
            "no_preference": {
                "answers": self.no_preference,
                "participants": self.no_preference_participants,
            },
        }


@dataclass(frozen=True)
class Comparisons:
    per_parameter: Mapping[str, Effort]
    total: Effort
    """Over the participants who finished every parameter."""

    def as_dict(self) -> dict[str, Any]:
        return {
            "per_parameter": {k: v.as_dict() for k, v in self.per_parameter.items()},
            "total": self.total.as_dict(),
        }


@dataclass(frozen=True)
class TunedValues:
    """One parameter's tuned values against its range's midpoint (one-sample Wilcoxon)."""

    values: Summary
    midpoint: float
    at_midpoint: Share
    test: Wilcoxon

    def as_dict(self) -> dict[str, Any]:
        return {
            **self.values.as_dict(),
            "midpoint": self.midpoint,
            "at_midpoint": self.at_midpoint.as_dict(),
            "test": self.test.as_dict(),
        }


@dataclass(frozen=True)
class MovedParameter:
    """Evaluation trials that moved one parameter: how often the own handover was named."""

    trials: int
    participants: int
    correct: int
    share: float
    per_participant: tuple[tuple[int, int], ...] = ()
    """(trials, named own) of each participant: one person's trials are not independent, so
    the figure's interval is computed over people (`plotdata.clustered_wilson`)."""

    def as_dict(self) -> dict[str, Any]:
        return {
            "trials": self.trials,
            "participants": self.participants,
            "correct": self.correct,
            "share": self.share,
        }


@dataclass(frozen=True)
class EvaluationScore:
    """Per participant: trials named correctly, trials, and the share."""

    correct: Summary
    trials: Summary
    share: Summary
    by_trials: Mapping[int, Summary] = field(default_factory=dict)
    """The score (trials named correctly) of the participants with each number of trials:
    a score out of 5 and one out of 10 are never pooled."""

    def as_dict(self) -> dict[str, Any]:
        return {
            **self.correct.as_dict(),
            "trials": self.trials.as_dict(),
            "share": self.share.as_dict(),
            "by_trials": {str(k): v.as_dict() for k, v in self.by_trials.items()},
        }


@dataclass(frozen=True)
class Evaluation:
    per_parameter: Mapping[str, MovedParameter]
    score: EvaluationScore

    def as_dict(self) -> dict[str, Any]:
        return {
            "per_parameter": {k: v.as_dict() for k, v in self.per_parameter.items()},
            "score": self.score.as_dict(),
        }


@dataclass(frozen=True)
class FluencyChange:
    """One fluency metric before and after tuning (paired Wilcoxon)."""

    label: str
    before: Summary
    after: Summary
    change: Summary
    test: Wilcoxon

    def as_dict(self) -> dict[str, Any]:
        return {
            "label": self.label,
            "before": self.before.as_dict(),
            "after": self.after.as_dict(),
            "change": self.change.as_dict(),
            "test": self.test.as_dict(),
        }


@dataclass(frozen=True)
class Questionnaires:
    participants: int
    scales: tuple[ScaleSummary, ...]
    items: tuple[ItemAgreement, ...]

    def as_dict(self) -> dict[str, Any]:
        return {
            "participants": self.participants,
            "scales": [s.as_dict() for s in self.scales],
            "items": [i.as_dict() for i in self.items],
        }


@dataclass(frozen=True)
class Correlation:
    x: str
    y: str
    test: Pearson

    def as_dict(self) -> dict[str, Any]:
        return {"x": self.x, "y": self.y, **self.test.as_dict()}


@dataclass(frozen=True)
class ObjectStats:
    """The per-parameter results of one object's blocks alone (a study with objects)."""

    comparisons: Comparisons
    tuned: Mapping[str, TunedValues]
    evaluation: Evaluation
    fluency: Mapping[str, FluencyChange]

    def as_dict(self) -> dict[str, Any]:
        return {
            "comparisons": self.comparisons.as_dict(),
            "tuned": {k: v.as_dict() for k, v in self.tuned.items()},
            "evaluation": self.evaluation.as_dict(),
            "fluency": {k: v.as_dict() for k, v in self.fluency.items()},
        }


@dataclass(frozen=True)
class BetweenObjects:
    """One parameter's tuned values for two objects, paired by participant: a Wilcoxon
    signed-rank test of `second` − `first` (participants who tuned it for both)."""

    parameter: str
    first: str
    second: str
    test: Wilcoxon

    def as_dict(self) -> dict[str, Any]:
        return {
            "parameter": self.parameter,
            "objects": [self.first, self.second],
            "test": self.test.as_dict(),
        }


@dataclass(frozen=True)
class Stats:
    """Every reported figure; `as_dict()` is stats.json (JSON-ready: NaN becomes null)."""

    format: int
    opto_version: str
    protocols: tuple[ProtocolUsed, ...]
    parameters: Mapping[str, ParameterInfo]
    """In the protocol's tuning order."""
    data: DataUsed
    handovers: HandoverCount
    success_rate: SuccessRate
    comparisons: Comparisons
    tuned: Mapping[str, TunedValues]
    evaluation: Evaluation
    fluency: Mapping[str, FluencyChange]
    questionnaires: Questionnaires | None
    correlations: Mapping[str, Correlation] | None
    fluency_not_measured: tuple[str, ...] = ()
    """Sessions whose robot recorded no activity timeline (`--robot manual`)."""
    sample: desc.Sample | None = None
    """Who took part: n, age, gender and handedness (participant.json)."""
    session_minutes: Summary | None = None
    """Each participant's tuning session at the console, in minutes, over all its runs
    (session.json `elapsed`: pauses between runs left out)."""
    objects: Mapping[str, ObjectStats] = field(default_factory=dict)
    """A study with objects: each object's own results (the sections above pool the objects)."""
    between_objects: tuple[BetweenObjects, ...] = ()
    """A study with objects: each parameter's tuned values compared between each two objects."""

    def as_dict(self) -> dict[str, Any]:
        tree = {
            "format": self.format,
            "opto_version": self.opto_version,
            "protocols": [p.as_dict() for p in self.protocols],
            "parameters": {k: v.as_dict() for k, v in self.parameters.items()},
            "data": self.data.as_dict(),
            "handovers": self.handovers.as_dict(),
            "success_rate": self.success_rate.as_dict(),
            "comparisons": self.comparisons.as_dict(),
            "tuned": {k: v.as_dict() for k, v in self.tuned.items()},
            "evaluation": self.evaluation.as_dict(),
            "fluency": {k: v.as_dict() for k, v in self.fluency.items()},
            "fluency_not_measured": list(self.fluency_not_measured),
            "sample": self.sample.as_dict() if self.sample else None,
            "session_minutes": self.session_minutes.as_dict() if self.session_minutes else None,
            "questionnaires": self.questionnaires.as_dict() if self.questionnaires else None,
            "correlations": (
                {k: v.as_dict() for k, v in self.correlations.items()}
                if self.correlations is not None
                else None
            ),
        }
        if self.objects:  # absent without objects: the paper's stats.json unchanged
            tree["objects"] = {k: v.as_dict() for k, v in self.objects.items()}
            tree["between_objects"] = [b.as_dict() for b in self.between_objects]
            for pooled in POOLED:  # each person counted once per object: never one sample
                tree[pooled] = None
            tree["pooled"] = (
                f"{', '.join(POOLED)}: per object only (under objects): a participant's "
                "values for two objects are not independent, so no test pools them"
            )
        cleaned: dict[str, Any] = _clean(tree)
        return cleaned


@dataclass(frozen=True)
class Results:
    stats: Stats
    per_participant: pd.DataFrame
    tuned: pd.DataFrame
    comparisons: pd.DataFrame
    fluency: pd.DataFrame
    parameters: Mapping[str, Parameter]
    order: tuple[str, ...]
    notes: Sequence[str] = field(default_factory=tuple)
    make_trials: Callable[[], pd.DataFrame] = field(default=pd.DataFrame, repr=False, compare=False)
    """Makes `trials` (when first read)."""
    objects: Mapping[str, Results] = field(default_factory=dict)
    """A study with objects: each object's blocks analysed alone (`Study.for_object`)."""
    object: str | None = None
    """The object whose blocks alone these are (one of a study's `objects`), else None."""
    groups: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    """The groups tuned together and their parameters (`Study.groups`)."""

    @functools.cached_property
    def trials(self) -> pd.DataFrame:
        """trials.csv: one row per handover (`export.trials_table`), made when first read:
        only `--out` and the tuning-path figures read it, not the tables or the JSON."""
        return self.make_trials()


# -- computing them -------------------------------------------------------------------------


def analyse(study: Study) -> Results:
    """The paper's Results section for this study (see `Stats` for what each part holds).

    A study with objects is also analysed once per object (`Study.for_object`), and each
    parameter's tuned values compared between each two objects; summary.csv then has a row
    per participant and object.
    """
    whole = _analyse(study)
    if not study.objects:
        return whole
    per = {
        name: dataclasses.replace(_analyse(study.for_object(name)), object=name)
        for name in study.objects
    }
    stats = dataclasses.replace(
        whole.stats,
        objects={
            name: ObjectStats(
                r.stats.comparisons, r.stats.tuned, r.stats.evaluation, r.stats.fluency
            )
            for name, r in per.items()
        },
        between_objects=_between_objects(whole.tuned, study.objects, whole.order),
    )
    rows = [r.per_participant.assign(object=name) for name, r in per.items()]
    summary = pd.concat(rows, ignore_index=True)
    summary.insert(1, "object", summary.pop("object"))
    summary = summary.sort_values(["participant"], kind="stable").reset_index(drop=True)
    return dataclasses.replace(whole, stats=stats, per_participant=summary, objects=per)


def object_differences(tuned: pd.DataFrame, parameter: str, first: str, second: str) -> np.ndarray:
    """Each participant's tuned `parameter` for `second` − for `first` (exact differences),
    over the participants who tuned it for both, in participant order."""
    rows = tuned[tuned["parameter"] == parameter]
    wide = rows.pivot(index="participant", columns="object", values="value_text")
    pairs = wide.reindex(columns=[first, second]).dropna()
    return np.array(
        [float(Decimal(b) - Decimal(a)) for a, b in zip(pairs[first], pairs[second], strict=True)],
        dtype=float,
    )


def _between_objects(
    tuned: pd.DataFrame, objects: Sequence[str], order: Sequence[str]
) -> tuple[BetweenObjects, ...]:
    """Per parameter and pair of objects (in the protocol's order): the paired Wilcoxon
    signed-rank test of the tuned values, second − first."""
    out = []
    for name in order:
        for i, first in enumerate(objects):
            for second in objects[i + 1 :]:
                test = inf.wilcoxon(
                    object_differences(tuned, name, first, second),
                    f"wilcoxon signed-rank, paired ({second} − {first}), two-sided",
                    min_used=inf.MIN_USED,
                )
                out.append(BetweenObjects(name, first, second, test))
    return tuple(out)


def _analyse(study: Study) -> Results:
    """`analyse` of the rows as they are (in a study with objects, every object pooled)."""
    notes = list(study.notes)
    order = tuple(study.order)
    full_tuned = desc.full_sessions(study.tuned, study.sessions)
    full_choices = desc.full_sessions(study.choices, study.sessions)
    full_handovers = desc.full_sessions(study.handovers, study.sessions)
    full_activities = desc.full_sessions(study.activities, study.sessions)

    success = desc.success_by_participant(study.handovers)
    per_parameter, count_notes = desc.comparisons(full_choices, full_tuned, order)
    notes.extend(count_notes)
    totals = desc.comparison_totals(per_parameter, order, tuple(study.groups.values()))
    tuned = desc.tuned_values(full_tuned)
    scores = desc.evaluation_scores(study.evaluation)
    unmeasured = desc.unmeasured_sessions(full_handovers, full_activities)
    flu = desc.fluency_wide(desc.fluency_blocks(full_handovers, full_activities, unmeasured))
    if unmeasured:
        notes.append(
            f"fluency not measured for {len(unmeasured)} session(s) without an activity "
            f"timeline (a manual robot): {', '.join(unmeasured)}"
        )

    wide_scores = pd.DataFrame(columns=["participant"])
    questionnaires: Questionnaires | None = None
    correlations: dict[str, Correlation] | None = None
    if study.instruments is not None and not study.questionnaires.empty:
        scale_scores, scale_notes = quest.scale_scores(study.questionnaires, study.instruments)
        notes.extend(scale_notes)
        wide_scores = quest.scores_wide(scale_scores)
        questionnaires = Questionnaires(
            participants=int(scale_scores["participant"].nunique()),
            scales=tuple(
                quest.scale_summary(
                    scale_scores,
                    study.instruments,
                    reliability.scale_alphas(study.questionnaires, study.instruments),
                )
            ),
            items=tuple(quest.item_agreement(study.questionnaires, study.instruments)),
        )
        correlations = _correlations(success, flu, wide_scores, dict(study.instruments.analysis))

    info = desc.parameter_info(study.parameters)
    stats = Stats(
        format=FORMAT,
        opto_version=__version__,
        protocols=tuple(ProtocolUsed(p.name, p.sha256, p.sessions) for p in study.protocols),
        parameters={name: info[name] for name in order},
        data=_data_used(study, notes),
        handovers=HandoverCount(
            int(success["handovers"].sum()), desc.summary(success["handovers"])
        ),
        success_rate=_success_rate(success, desc.failures(study.handovers)),
        comparisons=_comparisons(per_parameter, totals, order),
        tuned={name: _tuned(tuned, study.parameters[name]) for name in order},
        evaluation=_evaluation(
            desc.evaluation_by_parameter(study.evaluation, order), scores, study.evaluation
        ),
        fluency={metric: _fluency(flu, metric) for metric in fluency.METRICS},
        questionnaires=questionnaires,
        correlations=correlations,
        fluency_not_measured=tuple(unmeasured),
        sample=desc.sample(study.participant_info, study.participants),
        session_minutes=desc.summary(_session_minutes(study.sessions)["session_minutes"]),
    )
    per_participant = _per_participant(
        study, success, per_parameter, totals, tuned, scores, flu, wide_scores, order
    )
    return Results(
        stats=stats,
        per_participant=per_participant,
        tuned=tuned,
        comparisons=per_parameter,
        fluency=flu,
        parameters=study.parameters,
        order=order,
        notes=tuple(notes),
        make_trials=functools.partial(
            _trials,
            study.handovers,
            study.choices,
            study.evaluation,
            study.sessions,
            tuple(study.parameters),
            study.groups,
        ),
        groups=study.groups,
    )


def _data_used(study: Study, notes: Sequence[str]) -> DataUsed:
    s = study.sessions
    keys = [f"{r.participant}/{r.session}" for r in s.itertuples()]
    pilots = sorted(set(s.loc[s["pilot"], "participant"]))
    simulated = sorted(set(s.loc[s["answers"].str.contains("simulated"), "participant"]))
    evaluates = {
        f"{p}/{session}": f"{p}/{source}"
        for p, session, kind, source in zip(
            s["participant"], s["session"], s["kind"], s["source_session"], strict=True
        )
        if kind == "evaluation" and source
    }
    return DataUsed(
        participants=len(study.participants),
        sessions=tuple(keys),
        left_out=tuple(study.left_out),
        skipped=tuple(study.skipped),
        notes=tuple(notes),
        pilots=tuple(pilots),
        simulated=tuple(simulated),
        evaluates=evaluates,
    )


def _session_minutes(sessions: pd.DataFrame) -> pd.DataFrame:
    """Per participant: the used tuning session's minutes at the console, all runs counted."""
    full = sessions[sessions["kind"] == "full"]
    return pd.DataFrame(
        {"participant": full["participant"], "session_minutes": full["elapsed"] / 60.0}
    )


def _trials(
    handovers: pd.DataFrame,
    choices: pd.DataFrame,
    evaluation: pd.DataFrame,
    sessions: pd.DataFrame,
    parameters: tuple[str, ...],
    groups: Mapping[str, tuple[str, ...]],
) -> pd.DataFrame:
    """`Results.trials` of these rows."""
    return export.trials_table(
        handovers, choices, evaluation, _labels(sessions), parameters, groups
    )


def _labels(sessions: pd.DataFrame) -> pd.DataFrame:
    """Per participant: whether a pilot, and who answered (every file carries both)."""
    grouped = sessions.groupby("participant", sort=True)
    return pd.DataFrame(
        {
            "pilot": grouped["pilot"].any(),
            "answers": _per_person(
                sessions, "answers", lambda a: "+".join(dict.fromkeys("+".join(a).split("+")))
            ),
        }
    ).reset_index()


def _per_person(sessions: pd.DataFrame, column: str, join: Callable[[list[str]], str]) -> pd.Series:
    """`sessions.groupby("participant", sort=True)[column].agg(join)` of a text column: each
    participant's texts in their sessions' order joined, without pandas' Python call per
    group (a thousand groups: 0.1 s)."""
    texts: dict[str, list[str]] = {}
    for who, text in zip(sessions["participant"].tolist(), sessions[column].tolist(), strict=True):
        texts.setdefault(who, []).append(text)
    people = sorted(texts)
    return pd.Series(
        [join(texts[p]) for p in people],
        index=pd.Index(people, dtype=str, name="participant"),
        dtype=str,
        name=column,
    )


def _success_rate(success: pd.DataFrame, failures: pd.DataFrame) -> SuccessRate:
    return SuccessRate(
        rate=desc.summary(success["success_rate"]),
        handovers=int(success["handovers"].sum()),
        failed=int(success["failed"].sum()),
        failures=tuple(
            FailureCount(str(r["failure"]), str(r["phase"]), int(r["count"]))
            for r in failures.to_dict("records")
        ),
    )


def _comparisons(
    per_parameter: pd.DataFrame, totals: pd.DataFrame, order: Sequence[str]
) -> Comparisons:
    def effort(rows: pd.DataFrame) -> Effort:
        zeros = rows["no_preference"]
        return Effort(
            desc.summary(rows["comparisons"]),
            desc.summary(rows["seconds"]),
            int(zeros.sum()),
            int(rows.loc[zeros > 0, "participant"].nunique()),
        )

    return Comparisons(
        per_parameter={
            name: effort(per_parameter[per_parameter["parameter"] == name]) for name in order
        },
        total=effort(totals),
    )


def _tuned(tuned: pd.DataFrame, p: Parameter) -> TunedValues:
    return TunedValues(
        values=desc.summary(tuned.loc[tuned["parameter"] == p.name, "value"]),
        midpoint=float(p.midpoint),
        at_midpoint=desc.share_at(tuned, p, p.midpoint),
        test=inf.wilcoxon(
            desc.offsets(tuned, p),
            "wilcoxon signed-rank, one-sample against the range's midpoint, two-sided",
            min_used=inf.MIN_USED,
        ),
    )


def _evaluation(
    by_parameter: pd.DataFrame, scores: pd.DataFrame, evaluation: pd.DataFrame
) -> Evaluation:
    per_person = evaluation.groupby(["parameter", "participant"], sort=True)["correct"]
    counts = pd.DataFrame({"trials": per_person.size(), "correct": per_person.sum()})
    return Evaluation(
        per_parameter={
            str(r["parameter"]): MovedParameter(
                trials=int(r["trials"]),
                participants=int(r["participants"]),
                correct=int(r["correct"]),
                share=float(r["share"]),
                per_participant=tuple(
                    (int(n), int(c)) for n, c in counts.loc[r["parameter"]].itertuples(index=False)
                ),
            )
            for r in by_parameter.to_dict("records")
        },
        score=EvaluationScore(
            correct=desc.summary(scores["correct"]),
            trials=desc.summary(scores["trials"]),
            share=desc.summary(scores["correct"] / scores["trials"]),
            by_trials={
                int(n): desc.summary(scores.loc[scores["trials"] == n, "correct"])
                for n in sorted(scores["trials"].unique())
            },
        ),
    )


def _fluency(flu: pd.DataFrame, metric: str) -> FluencyChange:
    before, after = flu[f"{metric}_before"], flu[f"{metric}_after"]
    return FluencyChange(
        label=fluency.LABELS[metric],
        before=desc.summary(before),
        after=desc.summary(after),
        change=desc.summary(flu[f"{metric}_change"]),
        test=inf.paired(before, after, min_used=inf.MIN_USED),
    )


def _correlations(
    success: pd.DataFrame, flu: pd.DataFrame, scores: pd.DataFrame, analysis: Mapping[str, str]
) -> dict[str, Correlation]:
    """The paper's correlations (V-D, V-E), where the questionnaires define the scales."""
    out: dict[str, Correlation] = {}
    table = success.merge(scores, on="participant", how="left").merge(
        flu, on="participant", how="left"
    )

    def column(name: str) -> Any:
        return table[name] if name in table.columns else np.full(len(table), np.nan)

    for key, label in (("trust", "success_trust"), ("safety", "success_safety")):
        scale = analysis.get(key)
        if scale:
            test = inf.pearson(table["success_rate"], column(scale))
            out[label] = Correlation("success_rate", scale, test)
    scale = analysis.get("perceived_fluency")
    if scale:
        for metric in fluency.METRICS:
            test = inf.pearson(column(f"{metric}_change"), column(scale))
            out[f"{metric}_change_perceived_fluency"] = Correlation(f"{metric}_change", scale, test)
    return out


def _per_participant(
    study: Study,
    success: pd.DataFrame,
    per_parameter: pd.DataFrame,
    totals: pd.DataFrame,
    tuned: pd.DataFrame,
    scores: pd.DataFrame,
    flu: pd.DataFrame,
    wide_scores: pd.DataFrame,
    order: tuple[str, ...],
) -> pd.DataFrame:
    """summary.csv: one row per participant with every per-participant figure."""
    sessions = _per_person(study.sessions, "session", ";".join)
    parts = [
        sessions.rename("sessions").reset_index(),
        _labels(study.sessions),
        _session_minutes(study.sessions),
        success,
        totals.rename(
            columns={
                "comparisons": "comparisons_total",
                "no_preference": "no_preference_total",
                "seconds": "seconds_total",
            }
        ),
    ]
    for name in order:
        part = per_parameter[per_parameter["parameter"] == name]
        part = part.loc[:, ["participant", "comparisons", "no_preference", "seconds"]].rename(
            columns={
                "comparisons": f"comparisons_{name}",
                "no_preference": f"no_preference_{name}",
                "seconds": f"seconds_{name}",
            }
        )
        parts.append(part)
    for name in order:
        part = tuned.loc[tuned["parameter"] == name, ["participant", "value_text"]]
        parts.append(part.rename(columns={"value_text": f"tuned_{name}"}))
    parts.append(
        scores.rename(columns={"trials": "evaluation_trials", "correct": "evaluation_correct"})
    )
    parts.append(flu)
    if len(wide_scores.columns) > 1:
        renamed = {c: f"q_{c}" for c in wide_scores.columns if c != "participant"}
        parts.append(wide_scores.rename(columns=renamed))
    out = _left_joined(pd.DataFrame({"participant": study.participants}), parts)
    for column in out.columns:
        if column.startswith(
            ("comparisons_", "no_preference_", "evaluation_", "handovers", "failed")
        ):
            out[column] = out[column].astype("Int64")
    return out


def _left_joined(out: pd.DataFrame, parts: list[pd.DataFrame]) -> pd.DataFrame:
    """`out.merge(part, on="participant", how="left")` of each part in turn, as one reindex of
    each part by `out`'s participants: the same frame where every part has one row per
    participant and no column of another (a summary's many merges were most of its time on a
    small study); merged in turn otherwise."""
    names = [c for part in parts for c in part.columns if c != "participant"]
    distinct = len(set(names)) == len(names) and not set(names) & set(out.columns)
    if distinct and all(part["participant"].is_unique for part in parts):
        keys = pd.Index(out["participant"])
        joined = [
            part.set_index("participant").reindex(keys).reset_index(drop=True) for part in parts
        ]
        return pd.concat([out, *joined], axis=1)
    for part in parts:
        out = out.merge(part, on="participant", how="left")
    return out


def _clean(value: Any) -> Any:
    """JSON-ready: numpy scalars to Python, NaN and infinities to None."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, np.bool_ | bool):
        return bool(value)
    if isinstance(value, np.integer | int):
        return int(value)
    if isinstance(value, np.floating | float):
        f = float(value)
        return f if np.isfinite(f) else None
    return value
