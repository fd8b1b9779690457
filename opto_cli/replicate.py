"""A simulated replication of the paper's Results: K cohorts scored against section V.

Each cohort is an ordinary data folder (`DIR/cohort_<k>`, for `opto analyze`), run on the
simulated Sawyer by `opto_cli.cohort` and scored by `opto_cli.analysis` (load_study + analyse):
nothing here recomputes a measure the analysis reports. Per target, `within` is the share of
cohorts whose figure lies inside the paper's mean ± SD (or range), or, for a significance
target, that show the paper's direction at its significance.
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from opto_cli import cohort
from opto_cli.engine import Engine
from opto_cli.protocol import Protocol
from opto_cli.rerun import Planned, check_rerun


@dataclass(frozen=True)
class Target:
    name: str
    paper: str  # as the paper reports it
    low: float  # the band a cohort's figure must fall in (value targets)
    high: float
    sign: int = 0  # significance targets: +1 up / above the midpoint, -1 down / below
    alpha: float = 0.0


# Section V of the paper (DESIGN.md, "The paper's Results, as targets").
TARGETS: tuple[Target, ...] = (
    Target("comparisons_total", "19.2 ± 1.5 (18–21)", 17.7, 20.7),
    Target("comparisons_z", "4.1 ± 0.9 (height most)", 3.2, 5.0),
    Target("comparisons_y", "3.2 ± 0.5 (side fewest)", 2.7, 3.7),
    Target("tuning_minutes", "10–12 min", 10.0, 12.0),
    Target("handovers_per_session", "58 ± 4", 54.0, 62.0),
    Target("session_minutes", "18 ± 1.4 min", 16.6, 19.4),
    Target("success_rate", "94.83–100%, mean 99.46%", 0.9483, 1.0),
    # 22 of 30; the band is the binomial SD at n = 30
    Target("side_centre_share", "73.33% (22 of 30)", 0.7333 - 0.0807, 0.7333 + 0.0807),
    Target("evaluation_score", "3.19 ± 0.92 of 5", 2.27, 4.11),
    Target("tuned_v_max_vs_mid", "faster than mid, p < 0.001", 0, 0, +1, 0.001),
    Target("tuned_x_vs_mid", "closer than mid, p < 0.01", 0, 0, +1, 0.01),
    Target("tuned_z_vs_mid", "lower than mid, p < 0.001", 0, 0, -1, 0.001),
    Target("tuned_f_min_vs_mid", "lower than mid, p < 0.02", 0, 0, -1, 0.02),
    Target("h_idle_after_tuning", "up, p < 0.01", 0, 0, +1, 0.01),
    Target("f_del_after_tuning", "down, p < 0.01", 0, 0, -1, 0.01),
)


def score(folder: Path) -> dict[str, Any]:
    """Every target's figure for one cohort folder (significance targets: (sign·effect, p))."""
    from opto_cli.analysis.load import load_study
    from opto_cli.analysis.results import analyse

    study = load_study(folder)
    d = analyse(study).stats.as_dict()
    h = study.handovers
    ends = (h["sim_start"] + h["duration"]).groupby(h["participant"]).max()
    per = d["comparisons"]["per_parameter"]
    out: dict[str, Any] = {
        "comparisons_total": d["comparisons"]["total"]["comparisons"]["mean"],
        "comparisons_z": per["z"]["comparisons"]["mean"],
        "comparisons_y": per["y"]["comparisons"]["mean"],
        "tuning_minutes": d["comparisons"]["total"]["seconds"]["mean"] / 60.0,
        "handovers_per_session": d["handovers"]["per_participant"]["mean"],
        "session_minutes": float(ends.mean()) / 60.0,
        "success_rate": d["success_rate"]["mean"],
        "side_centre_share": d["tuned"]["y"]["at_midpoint"]["share"],
        "evaluation_score": d["evaluation"]["score"]["mean"],
    }
    for name in ("v_max", "x", "z", "f_min"):
        t = d["tuned"][name]
        out[f"tuned_{name}_vs_mid"] = (t["mean"] - t["midpoint"], t["test"]["p"])
    for metric in ("h_idle", "f_del"):
        f = d["fluency"][metric]
        out[f"{metric}_after_tuning"] = (f["change"]["mean"], f["test"]["p"])
    return out


def inside(target: Target, value: Any) -> bool:
    if target.sign:
        effect, p = value
        return p is not None and p < target.alpha and effect * target.sign > 0
    return value is not None and target.low - 1e-9 <= value <= target.high + 1e-9


def summarise(scores: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """replication.json: per target the paper's figure, mean and SD over cohorts, `within`."""
    out: dict[str, dict[str, Any]] = {}
    for t in TARGETS:
        values = [s[t.name] for s in scores]
        nums = [v[1] if t.sign else v for v in values]  # significance targets: the p values
        nums = [float(v) for v in nums if v is not None and not math.isnan(float(v))]
        out[t.name] = {
            "paper": t.paper,
            "measure": "p" if t.sign else "value",
            "mean": statistics.fmean(nums) if nums else None,
            "sd": statistics.stdev(nums) if len(nums) > 1 else None,
            "within": sum(inside(t, v) for v in values) / len(values),
            "cohorts": [list(v) if t.sign else v for v in values],
        }
        if t.sign:
            effects = [float(v[0]) for v in values]
            out[t.name]["effect_mean"] = statistics.fmean(effects)
    return out


def run(
    protocol: Protocol,
    out: Path,
    participants: int,
    cohorts: int,
    seed: int,
    engine: Engine,
    on_cohort: Callable[[int, Path], None] | None = None,
) -> dict[str, dict[str, Any]]:
    """K cohorts (seeds seed, seed + 1, …) into `out`, scored; writes the report files.

    Every cohort folder already in `out` is checked first (`check`): a rerun either matches
    what is on disk or refuses before any cohort runs, so replication.json's seeds are the
    seeds its figures came from.
    """
    plan = check(protocol, out, participants, cohorts, seed)
    scores = []
    for k, (folder, members) in enumerate(plan):
        how = f"--seed {seed}, cohort {k + 1}"
        cohort.run_cohort(protocol, folder, members, workers=engine.workers, engine=engine, how=how)
        scores.append(score(folder))
        if on_cohort:
            on_cohort(k, folder)
    table = summarise(scores)
    meta = {
        "participants": participants,
        "cohorts": cohorts,
        "seeds": [seed + k for k in range(cohorts)],
    }
    (out / "replication.json").write_text(json.dumps({**meta, "targets": table}, indent=2))
    (out / "replication.md").write_text(markdown(table, meta))
    figure(table, out / "replication.png")
    return table


def check(
    protocol: Protocol, out: Path, participants: int, cohorts: int, seed: int
) -> list[tuple[Path, list[cohort.Member]]]:
    """Each cohort's folder and members, every folder checked against what is on disk: the
    same seeds, protocol and participant model, and no participant the cohort does not have
    (the cohort's analysis would count it)."""
    plan = []
    for k in range(cohorts):
        folder = out / f"cohort_{k + 1}"
        members = cohort.members(participants, seed + k)
        planned = [Planned(m.participant, m.seed) for m in members]
        check_rerun(folder, protocol, planned, exact=True, how=f"--seed {seed}, cohort {k + 1}")
        plan.append((folder, members))
    return plan


def _fmt(v: Any) -> str:
    return "–" if v is None else f"{v:.4g}"


def markdown(table: Mapping[str, Mapping[str, Any]], meta: Mapping[str, Any]) -> str:
    lines = [
        f"# Simulated replication: {meta['cohorts']} cohorts of {meta['participants']} "
        f"(seeds {', '.join(map(str, meta['seeds']))})",
        "",
        "| target | paper | simulated mean ± SD over cohorts | within |",
        "|---|---|---|---|",
    ]
    for name, row in table.items():
        what = "p " if row["measure"] == "p" else ""
        extra = f" (effect {row['effect_mean']:+.4g})" if "effect_mean" in row else ""
        lines.append(
            f"| {name} | {row['paper']} | {what}{_fmt(row['mean'])} ± {_fmt(row['sd'])}{extra} "
            f"| {row['within']:.0%} |"
        )
    lines.append("")
    lines.append(
        "within: the share of cohorts inside the paper's mean ± SD (or range), or with the "
        "paper's direction at its significance."
    )
    return "\n".join(lines) + "\n"


def figure(table: Mapping[str, Mapping[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(table)
    within = [table[n]["within"] for n in names]
    fig, ax = plt.subplots(figsize=(8, 0.35 * len(names) + 1.2))
    ax.barh(names, within, color="#4477aa")
    ax.set_xlim(0, 1)
    ax.set_xlabel("share of cohorts matching the paper")
    ax.invert_yaxis()
    ax.set_title("Simulated replication of the paper's Results")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
