"""Everything `opto analyze` reports, computed once from a loaded study.

`analyse(study)` returns the per-participant table (summary.csv), the frames the figures draw
and `stats`, a JSON-ready tree with every figure, its n and, for a test, its statistic and p.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from opto_cli import __version__, fluency
from opto_cli.analysis import descriptive as desc
from opto_cli.analysis import inferential as inf
from opto_cli.analysis import questionnaires as quest
from opto_cli.analysis.load import Study
from opto_cli.protocol import Parameter

FORMAT = 1


@dataclass
class Results:
    stats: dict[str, Any]
    per_participant: pd.DataFrame
    tuned: pd.DataFrame
    comparisons: pd.DataFrame
    fluency: pd.DataFrame
    parameters: Mapping[str, Parameter]
    order: tuple[str, ...]
    notes: list[str] = field(default_factory=list)


def analyse(study: Study) -> Results:
    """The paper's Results section for this study (see `stats` keys for what each part holds)."""
    notes = list(study.notes)
    order = tuple(study.order)
    full_tuned = desc.full_sessions(study.tuned, study.sessions)
    full_choices = desc.full_sessions(study.choices, study.sessions)
    full_handovers = desc.full_sessions(study.handovers, study.sessions)
    full_activities = desc.full_sessions(study.activities, study.sessions)

    success = desc.success_by_participant(study.handovers)
    failures = desc.failures(study.handovers)
    per_parameter, count_notes = desc.comparisons(full_choices, full_tuned, order)
    notes.extend(count_notes)
    totals = desc.comparison_totals(per_parameter, order)
    tuned = desc.tuned_values(full_tuned)
    eval_parameters = desc.evaluation_by_parameter(study.evaluation, order)
    scores = desc.evaluation_scores(study.evaluation)
    blocks = desc.fluency_blocks(full_handovers, full_activities)
    flu = desc.fluency_wide(blocks)

    stats: dict[str, Any] = {
        "format": FORMAT,
        "opto_version": __version__,
        "protocols": [
            {"name": p.name, "sha256": p.sha256, "sessions": p.sessions} for p in study.protocols
        ],
        "parameters": {name: desc.parameter_info(study.parameters)[name] for name in order},
        "data": {
            "participants": len(study.participants),
            "sessions": [f"{r.participant}/{r.session}" for r in study.sessions.itertuples()],
            "left_out": list(study.left_out),
            "skipped": [{"what": s.what, "problem": s.problem} for s in study.skipped],
        },
    }
    per_handovers = success["handovers"]
    stats["handovers"] = {
        "total": int(per_handovers.sum()),
        "per_participant": desc.summary(per_handovers),
    }
    stats["success_rate"] = {
        **desc.summary(success["success_rate"]),
        "handovers": int(per_handovers.sum()),
        "failed": int(success["failed"].sum()),
        "failures": [
            {"failure": str(r["failure"]), "phase": str(r["phase"]), "count": int(r["count"])}
            for r in failures.to_dict("records")
        ],
    }
    stats["comparisons"] = {
        "per_parameter": {
            name: {
                "comparisons": desc.summary(
                    per_parameter.loc[per_parameter["parameter"] == name, "comparisons"]
                ),
                "seconds": desc.summary(
                    per_parameter.loc[per_parameter["parameter"] == name, "seconds"]
                ),
            }
            for name in order
        },
        "total": {
            "comparisons": desc.summary(totals["comparisons"]),
            "seconds": desc.summary(totals["seconds"]),
        },
    }
    tuned_stats: dict[str, Any] = {}
    for name in order:
        p = study.parameters[name]
        values = tuned.loc[tuned["parameter"] == name, "value"]
        test = inf.wilcoxon(
            desc.offsets(tuned, p),
            "wilcoxon signed-rank, one-sample against the range's midpoint, two-sided",
        )
        tuned_stats[name] = {
            **desc.summary(values),
            "midpoint": float(p.midpoint),
            "at_midpoint": desc.share_at(tuned, p, p.midpoint),
            "test": test.as_dict(),
        }
    stats["tuned"] = tuned_stats
    score_summary = desc.summary(scores["correct"])
    stats["evaluation"] = {
        "per_parameter": {
            str(r["parameter"]): {
                "trials": int(r["trials"]),
                "participants": int(r["participants"]),
                "correct": int(r["correct"]),
                "share": float(r["share"]),
            }
            for r in eval_parameters.to_dict("records")
        },
        "score": {
            **score_summary,
            "trials": desc.summary(scores["trials"]),
            "share": desc.summary(scores["correct"] / scores["trials"]),
        },
    }
    flu_stats: dict[str, Any] = {}
    for metric in fluency.METRICS:
        before, after = flu[f"{metric}_before"], flu[f"{metric}_after"]
        flu_stats[metric] = {
            "label": fluency.LABELS[metric],
            "before": desc.summary(before),
            "after": desc.summary(after),
            "change": desc.summary(flu[f"{metric}_change"]),
            "test": inf.paired(before, after).as_dict(),
        }
    stats["fluency"] = flu_stats

    wide_scores = pd.DataFrame(columns=["participant"])
    stats["questionnaires"] = None
    stats["correlations"] = None
    if study.instruments is not None and not study.questionnaires.empty:
        scale_scores, scale_notes = quest.scale_scores(study.questionnaires, study.instruments)
        notes.extend(scale_notes)
        wide_scores = quest.scores_wide(scale_scores)
        stats["questionnaires"] = {
            "participants": int(scale_scores["participant"].nunique()),
            "scales": quest.scale_summary(scale_scores, study.instruments),
            "items": quest.item_agreement(study.questionnaires, study.instruments),
        }
        stats["correlations"] = _correlations(
            success, flu, wide_scores, dict(study.instruments.analysis)
        )
    stats["data"]["notes"] = notes

    per_participant = _per_participant(
        study, success, per_parameter, totals, tuned, scores, flu, wide_scores, order
    )
    return Results(
        stats=_clean(stats),
        per_participant=per_participant,
        tuned=tuned,
        comparisons=per_parameter,
        fluency=flu,
        parameters=study.parameters,
        order=order,
        notes=notes,
    )


def _correlations(
    success: pd.DataFrame, flu: pd.DataFrame, scores: pd.DataFrame, analysis: Mapping[str, str]
) -> dict[str, Any]:
    """The paper's correlations (V-D, V-E), where the questionnaires define the scales."""
    out: dict[str, Any] = {}
    table = success.merge(scores, on="participant", how="left").merge(
        flu, on="participant", how="left"
    )

    def column(name: str) -> Any:
        return table[name] if name in table.columns else np.full(len(table), np.nan)

    for key, label in (("trust", "success_trust"), ("safety", "success_safety")):
        scale = analysis.get(key)
        if scale:
            res = inf.pearson(table["success_rate"], column(scale))
            out[label] = {"x": "success_rate", "y": scale, **res.as_dict()}
    scale = analysis.get("perceived_fluency")
    if scale:
        for metric in fluency.METRICS:
            res = inf.pearson(column(f"{metric}_change"), column(scale))
            out[f"{metric}_change_perceived_fluency"] = {
                "x": f"{metric}_change",
                "y": scale,
                **res.as_dict(),
            }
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
    sessions = study.sessions.groupby("participant", sort=True)["session"].agg(";".join)
    out = pd.DataFrame({"participant": study.participants})
    out = out.merge(sessions.rename("sessions").reset_index(), on="participant", how="left")
    out = out.merge(success, on="participant", how="left")
    out = out.merge(
        totals.rename(columns={"comparisons": "comparisons_total", "seconds": "seconds_total"}),
        on="participant",
        how="left",
    )
    for name in order:
        part = per_parameter[per_parameter["parameter"] == name]
        part = part.loc[:, ["participant", "comparisons", "seconds"]].rename(
            columns={"comparisons": f"comparisons_{name}", "seconds": f"seconds_{name}"}
        )
        out = out.merge(part, on="participant", how="left")
    for name in order:
        part = tuned.loc[tuned["parameter"] == name, ["participant", "value_text"]]
        out = out.merge(
            part.rename(columns={"value_text": f"tuned_{name}"}), on="participant", how="left"
        )
    out = out.merge(
        scores.rename(columns={"trials": "evaluation_trials", "correct": "evaluation_correct"}),
        on="participant",
        how="left",
    )
    out = out.merge(flu, on="participant", how="left")
    if len(wide_scores.columns) > 1:
        renamed = {c: f"q_{c}" for c in wide_scores.columns if c != "participant"}
        out = out.merge(wide_scores.rename(columns=renamed), on="participant", how="left")
    for column in out.columns:
        if column.startswith(("comparisons_", "evaluation_", "handovers", "failed")):
            out[column] = out[column].astype("Int64")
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
