"""A simulated replication of the paper's Results: K cohorts scored against section V.

Each cohort is an ordinary data folder (`DIR/cohort_<k>`, for `opto analyze`), run on the
simulated Sawyer by `opto_cli.simulation.cohort` and scored by `opto_cli.analysis` (load_study +
analyse): nothing here recomputes a measure the analysis reports. Per target, `within` is the share
of cohorts whose figure lies inside the paper's mean ± SD (or range), or, for a significance target,
that show the paper's direction at its significance.

Means alone hide what a cohort looks like, so each figure the paper reports with an SD is also
judged on its spread (`SPREADS`): each cohort's within-cohort SD against the paper's SD (inside
it ± its standard error at the paper's n, σ/√(2(n − 1))) and, where the paper gives one, its
range. For the whole-number counts, `opto_cli.simulation.consistency` states what the paper's own
figures require of 30 integers and whether the protocol's reading can give them, so a gap that no
model could close (the paper's) is told from one the model leaves (ours).
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from opto_cli import outfolder
from opto_cli.errors import OptoError
from opto_cli.protocol import Protocol
from opto_cli.simulation import cohort, consistency
from opto_cli.simulation.engine import Engine
from opto_cli.simulation.figures import replicate as replicate_figure
from opto_cli.simulation.participant import draw
from opto_cli.simulation.rerun import Planned, check_rerun
from opto_cli.vocab import PARAMETERS

if TYPE_CHECKING:
    import pandas as pd

    from opto_cli.analysis.load import Study

PAPER_TESTED = ("v_max", "x", "z", "f_min")
"""The parameters whose tuned values the paper tests against the range's midpoint (section V;
the side, y, is reported as the share kept at the centre instead)."""

PAPER_PARAMETERS = PARAMETERS
"""The parameter names the paper's Results are by (the side's and height's comparisons, the
side kept at the centre, the tuned values' tests)."""

PAPER_N = 30
FILES = ("replication.json", "replication.md", "replication.png")
"""What `run` writes into its folder (never over a user's file of the same name)."""


Rule = Literal["mean", "share", "rate", "range", "test", "null"]
"""How a cohort's figure is judged against the paper's (`RULES` says each in words)."""

SE_BAND = 2.0
"""A mean, share or rate matches when it lies within this many standard errors of the
difference from the paper's figure."""

RULES: dict[str, str] = {
    "mean": "mean within 2 SE of the paper's (SE of the difference: √(SD²/30 + sd²/n))",
    "share": "share within 2 SE of the paper's (binomial SE; the cohort's over its people)",
    "rate": "rate per handover within 2 SE of the paper's (Poisson SEs)",
    "range": "every person inside the paper's per-person range",
    "test": "significant at the paper's α in its direction",
    "null": "no significant change: p above the paper's bound",
}


@dataclass(frozen=True)
class Target:
    """One quantitative result of section V and how a cohort is judged against it (`rule`)."""

    name: str
    paper: str  # as the paper reports it
    rule: Rule
    value: float = 0.0  # the paper's mean, share or rate
    sd: float | None = None  # the paper's per-person SD (a mean); None: not reported
    n: int = PAPER_N  # what the paper's figure is over (people; a share of trials: trials)
    low: float = 0.0  # a per-person range (rule "range")
    high: float = 0.0
    sign: int = 0  # a test: +1 up / above the midpoint, -1 down
    alpha: float = 0.0  # a test: the paper's significance; "null": its bound on p
    percent: bool = False  # a share: shown as a percentage
    note: str = ""  # where the model's figure comes from, when it is not the model's own

    @property
    def tested(self) -> bool:
        """A test's p is its figure (rules "test" and "null")."""
        return self.rule in ("test", "null")

    @property
    def paper_se(self) -> float:
        """The standard error of the paper's figure (0 where the paper gives no SD)."""
        if self.rule == "mean":
            return self.sd / math.sqrt(self.n) if self.sd is not None else 0.0
        if self.rule == "share":
            return math.sqrt(self.value * (1 - self.value) / self.n)
        if self.rule == "rate":
            return math.sqrt(self.value / self.n)
        return 0.0


FITTED = "fitted to this figure (opto simulate calibrate --joint: opto_cli.simulation.fit)"
BUILT_IN = "built into the model"
CLOCK = f"{BUILT_IN}: [participant.session] reset_time and speaking_rate, set by hand"
PAPER_HANDOVERS = 1740
"""The paper's handovers, about 30 × 58 (V-A's failures are out of these)."""

# Section V of the paper, in its order (DESIGN.md, "The paper's Results, as targets").
TARGETS: tuple[Target, ...] = (
    Target("session_minutes", "18 ± 1.4 min", "mean", 18.0, 1.4, note=CLOCK),
    Target("handovers_per_session", "58 ± 4", "mean", 58.0, 4.0),
    Target("success_rate", "mean 99.46% (no SD)", "mean", 0.9946, percent=True),
    Target(
        "success_rate_range", "94.83–100% per person", "range", low=0.9483, high=1.0, percent=True
    ),
    Target(
        "failures",
        "8 in about 1,740 handovers",
        "rate",
        8 / PAPER_HANDOVERS,
        n=PAPER_HANDOVERS,
        percent=True,
        note=f"{BUILT_IN}: [participant.failures] sets each cause's rate from V-A's counts",
    ),
    Target("tuned_x_vs_mid", "closer than mid, p < 0.01", "test", sign=+1, alpha=0.01),
    Target("side_centre_share", "73.33% (22 of 30)", "share", 22 / 30, percent=True, note=FITTED),
    Target(
        "side_dominant_share",
        "100% (8 of 8)",
        "share",
        1.0,
        n=8,
        percent=True,
        note=f"{BUILT_IN} (a person who moves the side wants it on the dominant hand's side) "
        "and fitted (opto simulate calibrate --joint)",
    ),
    Target("tuned_z_vs_mid", "lower than mid, p < 0.001", "test", sign=-1, alpha=0.001),
    Target("tuned_v_max_vs_mid", "faster than mid, p < 0.001", "test", sign=+1, alpha=0.001),
    Target("tuned_f_min_vs_mid", "lower than mid, p < 0.02", "test", sign=-1, alpha=0.02),
    Target("tuning_minutes", "10–12 min per person", "range", low=10.0, high=12.0),
    Target("comparisons_total", "19.2 ± 1.5 (18–21)", "mean", 19.2, 1.5, note=FITTED),
    Target("comparisons_z", "4.1 ± 0.9 (height most)", "mean", 4.1, 0.9, note=FITTED),
    Target("seconds_z", "143 ± 32 s (height)", "mean", 143.0, 32.0, note=CLOCK),
    Target("comparisons_y", "3.2 ± 0.5 (side fewest)", "mean", 3.2, 0.5, note=FITTED),
    Target("seconds_y", "110 ± 21 s (side)", "mean", 110.0, 21.0, note=CLOCK),
    # V-C: the protocol's five trials a person: x once, speed twice, force twice
    Target("evaluation_v_max", "0.75 (speed)", "share", 0.75, n=60, note=FITTED),
    Target("evaluation_f_min", "0.58 (force)", "share", 0.58, n=60, note=FITTED),
    Target("evaluation_location", "0.53 (location)", "share", 0.53, n=30, note=FITTED),
    Target("evaluation_score", "3.19 ± 0.92 of 5", "mean", 3.19, 0.92, note=FITTED),
    Target(
        "h_idle_after_tuning",
        "up, p < 0.01",
        "test",
        sign=+1,
        alpha=0.01,
        note=f"{BUILT_IN}: [participant.timing] discomfort_rest, set by hand",
    ),
    Target(
        "f_del_after_tuning",
        "down, p < 0.01",
        "test",
        sign=-1,
        alpha=0.01,
        note=f"{BUILT_IN}: [participant.timing] discomfort_delay and discomfort_pull, set by hand",
    ),
    Target("c_act_after_tuning", "no significant change, z = 1.17, p > 0.1", "null", alpha=0.1),
    Target(
        "r_idle_after_tuning",
        "down, p < 0.01",
        "test",
        sign=-1,
        alpha=0.01,
        note=f"{BUILT_IN}: [participant.timing] discomfort_delay and discomfort_pull, set by hand",
    ),
)

NOT_SCORED: tuple[tuple[str, str], ...] = (
    (
        "NARS 4.63 ± 1.39, TAP 5.18 ± 1.41, NASA-TLX 2.68 ± 1.49, TAM, MDMT, Godspeed and the "
        "perceived fluency scales (V, V-B, V-D, V-E)",
        "the simulated participant answers no questionnaire",
    ),
    (
        "the correlations r = 0.20 (success, safety), 0.15 (success, trust), 0.096 and −0.092 "
        "(H-IDLE and F-DEL changes, perceived fluency)",
        "each needs a questionnaire scale",
    ),
    (
        "the failures by cause (3 no trajectory, 4 false triggering, 1 drop)",
        "each cause's rate is set from them by hand ([participant.failures]); "
        "their total is scored",
    ),
)
"""Section V's quantitative results the replication does not score, and why."""


@dataclass(frozen=True)
class Spread:
    """A figure the paper reports per person with an SD (and maybe a range): its spread."""

    name: str  # the value target it belongs to
    mean: str  # as reported (decimal strings: their places say how they were rounded)
    sd: str
    span: tuple[int, int] | None = None  # the reported range
    parameter: str | None = None  # comparison counts: whose (None with `counts`: the total)
    counts: bool = False  # whole numbers per person (consistency of the figures applies)

    @property
    def band(self) -> tuple[float, float]:
        """The paper's SD ± its standard error at the paper's n."""
        sd = float(self.sd)
        half = sd / math.sqrt(2 * (PAPER_N - 1))
        return sd - half, sd + half


SPREADS: tuple[Spread, ...] = (
    Spread("comparisons_total", "19.2", "1.5", (18, 21), counts=True),
    Spread("comparisons_z", "4.1", "0.9", parameter="z", counts=True),
    Spread("comparisons_y", "3.2", "0.5", parameter="y", counts=True),
    Spread("seconds_z", "143", "32"),
    Spread("seconds_y", "110", "21"),
    Spread("handovers_per_session", "58", "4"),
    Spread("session_minutes", "18", "1.4"),
    Spread("evaluation_score", "3.19", "0.92", (0, 5), counts=True),
)


def requirements(protocol: Protocol) -> dict[str, consistency.Requirement]:
    """Per whole-number spread: what the paper's figures require of 30 integers, and whether
    the counts the protocol's reading can give could produce them."""
    import itertools

    per = {name: consistency.oa_counts(protocol.spec(name)) for name in protocol.order}
    total = tuple(sorted({sum(c) for c in itertools.product(*per.values())}))
    out = {}
    for sp in SPREADS:
        if not sp.counts:
            continue
        reachable: tuple[int, ...] | None
        if sp.name == "evaluation_score":
            reachable = None  # any score 0..trials can come about
        else:
            reachable = per[sp.parameter] if sp.parameter else total
        out[sp.name] = consistency.needs(sp.name, PAPER_N, sp.mean, sp.sd, reachable, sp.span)
    return out


def smallest_p(n: int) -> float:
    """The smallest two-sided p an exact signed-rank test gives on n non-zero differences."""
    return 2.0 / 2.0**n if n > 0 else 1.0


def unreachable(participants: int) -> list[str]:
    """The significance targets no cohort of this size can reach (their α ≤ the smallest p)."""
    floor = smallest_p(participants)
    return [t.name for t in TARGETS if t.sign and t.alpha <= floor]


def ratio_se(pairs: Sequence[tuple[int, int]]) -> float | None:
    """The standard error of a share of trials pooled over people, (trials, correct) each: the
    ratio estimator's, over people (one person's trials are not independent). With one trial
    each it is the sample SD of the 0/1 answers over √n."""
    n = len(pairs)
    if n < 2:
        return None
    trials = sum(t for t, _ in pairs)
    share = sum(c for _, c in pairs) / trials
    squares = sum((c - share * t) ** 2 for t, c in pairs)
    return math.sqrt(squares / (n * (n - 1))) / (trials / n)


def _se(summary: Mapping[str, Any]) -> float | None:
    sd, n = summary.get("sd"), summary.get("n") or 0
    return float(sd) / math.sqrt(n) if sd is not None and n > 1 else None


def _share_se(share: float | None, n: int) -> float | None:
    return math.sqrt(share * (1 - share) / n) if share is not None and n > 1 else None


def score(folder: Path, dominant: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Every target's figure for one cohort folder (tests: (sign·effect, p)), with
    `name:se` (the figure's standard error), `name:min` and `name:max` (a per-person range),
    `name:z` (a test's signed z) and the spreads' `name:sd|min|max`. `dominant`: each person's
    dominant hand (the side's target), from the simulated participants."""
    from opto_cli.analysis.load import load_study
    from opto_cli.analysis.results import analyse

    study = load_study(folder)
    stats = analyse(study).stats
    d = stats.as_dict()
    h = study.handovers
    ends = (h["sim_start"] + h["duration"]).groupby(h["participant"]).max()
    minutes = ends / 60.0
    per = d["comparisons"]["per_parameter"]
    total = d["comparisons"]["total"]
    rate = d["success_rate"]
    centre = d["tuned"]["y"]["at_midpoint"]
    evaluation = stats.evaluation.per_parameter
    out: dict[str, Any] = {
        "session_minutes": float(minutes.mean()),
        "session_minutes:se": _se({"sd": minutes.std(), "n": len(minutes)}),
        "handovers_per_session": d["handovers"]["per_participant"]["mean"],
        "handovers_per_session:se": _se(d["handovers"]["per_participant"]),
        "success_rate": rate["mean"],
        "success_rate:se": _se(rate),
        "success_rate_range": rate["mean"],
        "success_rate_range:min": rate["min"],
        "success_rate_range:max": rate["max"],
        "failures": rate["failed"] / rate["handovers"],
        "failures:se": math.sqrt(rate["failed"]) / rate["handovers"],
        "side_centre_share": centre["share"],
        "side_centre_share:se": _share_se(centre["share"], centre["n"]),
        "tuning_minutes": total["seconds"]["mean"] / 60.0,
        "tuning_minutes:min": total["seconds"]["min"] / 60.0,
        "tuning_minutes:max": total["seconds"]["max"] / 60.0,
        "comparisons_total": total["comparisons"]["mean"],
        "comparisons_total:se": _se(total["comparisons"]),
        "evaluation_score": d["evaluation"]["score"]["mean"],
        "evaluation_score:se": _se(d["evaluation"]["score"]),
    }
    for name in ("z", "y"):
        out[f"comparisons_{name}"] = per[name]["comparisons"]["mean"]
        out[f"comparisons_{name}:se"] = _se(per[name]["comparisons"])
        out[f"seconds_{name}"] = per[name]["seconds"]["mean"]
        out[f"seconds_{name}:se"] = _se(per[name]["seconds"])
    for target, names in (
        ("evaluation_v_max", ("v_max",)),
        ("evaluation_f_min", ("f_min",)),
        ("evaluation_location", ("x", "y", "z")),
    ):
        moved = [evaluation[n] for n in names if n in evaluation]
        trials = sum(m.trials for m in moved)
        out[target] = sum(m.correct for m in moved) / trials if trials else None
        out[f"{target}:se"] = ratio_se(_pooled(study.evaluation, names))
    out["side_dominant_share"], out["side_dominant_share:se"] = _dominant(study, dominant)
    for name in PAPER_TESTED:
        t = d["tuned"][name]
        out[f"tuned_{name}_vs_mid"] = (t["mean"] - t["midpoint"], t["test"]["p"])
        out[f"tuned_{name}_vs_mid:z"] = t["test"]["z"]
    for metric in ("h_idle", "f_del", "c_act", "r_idle"):
        f = d["fluency"][metric]
        out[f"{metric}_after_tuning"] = (f["change"]["mean"], f["test"]["p"])
        out[f"{metric}_after_tuning:z"] = f["test"]["z"]
    out.update(_concurrent(study))
    spreads = {
        "comparisons_total": total["comparisons"],
        "comparisons_z": per["z"]["comparisons"],
        "comparisons_y": per["y"]["comparisons"],
        "seconds_z": per["z"]["seconds"],
        "seconds_y": per["y"]["seconds"],
        "handovers_per_session": d["handovers"]["per_participant"],
        "session_minutes": {
            "sd": float(minutes.std()) if len(minutes) > 1 else None,
            "min": float(minutes.min()),
            "max": float(minutes.max()),
        },
        "evaluation_score": d["evaluation"]["score"],
    }
    for name, summary in spreads.items():
        for key in ("sd", "min", "max"):
            out[f"{name}:{key}"] = summary.get(key)
    return out


def _concurrent(study: Study) -> dict[str, float]:
    """A practice block's mean task time and concurrent seconds (C-ACT × task time), before
    and after tuning: what C-ACT's change is made of."""
    from opto_cli.analysis import descriptive as desc

    handovers = desc.full_sessions(study.handovers, study.sessions)
    activities = desc.full_sessions(study.activities, study.sessions)
    blocks = desc.fluency_blocks(handovers, activities, [])
    out: dict[str, float] = {}
    for block in ("before", "after"):
        rows = blocks[blocks["block"] == block]
        out[f"c_act:task_{block}"] = float(rows["task_time"].mean())
        out[f"c_act:both_{block}"] = float((rows["c_act"] * rows["task_time"]).mean())
    return out


def _pooled(evaluation: pd.DataFrame, names: Sequence[str]) -> list[tuple[int, int]]:
    """(trials, correct) of each person over the evaluation trials that moved `names`."""
    rows = evaluation[evaluation["parameter"].isin(names)]
    grouped = rows.groupby("participant", sort=True)["correct"]
    return [(int(n), int(c)) for n, c in zip(grouped.size(), grouped.sum(), strict=True)]


def _dominant(
    study: Study, dominant: Mapping[str, str] | None
) -> tuple[float | None, float | None]:
    """Of the people who tuned the side off the centre, the share on their dominant hand's side
    (the robot's +y is the person's right), and its binomial SE."""
    if not dominant:
        return None, None
    tuned = study.tuned[study.tuned["parameter"] == "y"]
    mid = float(study.parameters["y"].midpoint)
    off = [
        (float(v) - mid) * (1 if dominant[p] == "right" else -1) > 0
        for p, v in zip(tuned["participant"], tuned["value_text"], strict=True)
        if float(v) != mid and p in dominant
    ]
    if not off:
        return None, None
    share = sum(off) / len(off)
    return share, _share_se(share, len(off)) or 0.0


def distance(target: Target, value: Any, se: Any) -> float | None:
    """(cohort − paper) in standard errors of the difference (rules mean, share and rate);
    None without a figure, or where both SEs are 0 and the figures differ (no match)."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return None
    spread = math.sqrt(target.paper_se**2 + (float(se) if se is not None else 0.0) ** 2)
    gap = float(value) - target.value
    if spread == 0:
        return 0.0 if abs(gap) < 1e-12 else None
    return gap / spread


def inside(target: Target, cohort: Mapping[str, Any]) -> bool:
    """Whether one cohort's scores match the paper's figure by the target's rule (`RULES`)."""
    value = cohort[target.name]
    if target.rule == "test":
        effect, p = value
        return p is not None and p < target.alpha and effect * target.sign > 0
    if target.rule == "null":
        return value[1] is not None and value[1] > target.alpha
    if target.rule == "range":
        low, high = cohort.get(f"{target.name}:min"), cohort.get(f"{target.name}:max")
        return (
            low is not None
            and high is not None
            and target.low - 1e-9 <= low
            and high <= target.high + 1e-9
        )
    z = distance(target, value, cohort.get(f"{target.name}:se"))
    return z is not None and abs(z) <= SE_BAND + 1e-9


def summarise(scores: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """replication.json: per target the paper's figure, mean and SD over cohorts, `within`,
    the rule, and whether the model reproduces it (`reproduced`: at least half the cohorts
    within) and, if not, `why`."""
    out: dict[str, dict[str, Any]] = {}
    for t in TARGETS:
        values = [s[t.name] for s in scores]
        nums = _numbers([v[1] if t.tested else v for v in values])  # tests: the p values
        within = sum(inside(t, s) for s in scores) / len(scores)
        row: dict[str, Any] = {
            "paper": t.paper,
            "measure": "p" if t.tested else "value",
            "rule": RULES[t.rule],
            "mean": statistics.fmean(nums) if nums else None,
            "sd": statistics.stdev(nums) if len(nums) > 1 else None,
            "within": within,
            "cohorts": [list(v) if t.tested else v for v in values],
            "reproduced": within >= 0.5,
        }
        if t.tested:
            row["effect_mean"] = statistics.fmean(float(v[0]) for v in values)
            zs = _numbers([s.get(f"{t.name}:z") for s in scores])
            row["z_mean"] = statistics.fmean(zs) if zs else None
        if t.rule in ("mean", "share", "rate"):
            row["paper_value"] = t.value
            row["paper_se"] = t.paper_se
            row["cohort_se"] = [s.get(f"{t.name}:se") for s in scores]
            row["distance_se"] = [distance(t, s[t.name], s.get(f"{t.name}:se")) for s in scores]
        if t.rule == "range":
            row["person_range"] = [[s.get(f"{t.name}:min"), s.get(f"{t.name}:max")] for s in scores]
        if t.note:
            row["note"] = t.note
        if t.name == "c_act_after_tuning" and all("c_act:task_before" in s for s in scores):
            row["made_of"] = {
                key: statistics.fmean(s[f"c_act:{key}"] for s in scores)
                for key in ("task_before", "task_after", "both_before", "both_after")
            }
        if not row["reproduced"]:
            row["why"] = why(t, row)
        out[t.name] = row
    return out


def why(target: Target, row: Mapping[str, Any]) -> str:
    """What the cohorts show where they miss the paper's figure, in the paper's terms."""
    if target.rule == "null":
        text = (
            f"p at most {target.alpha:g} in {1 - row['within']:.0%} of cohorts (mean z "
            f"{_signed(row.get('z_mean'))}, the paper's {target.paper.split(', ', 1)[1]})"
        )
        if "made_of" in row:
            m = row["made_of"]
            text += (
                f": a practice block's concurrent time is {m['both_before']:.2f} s before and "
                f"{m['both_after']:.2f} s after tuning (the robot's release and retract overlap "
                "the person's pull and return, a fixed stretch of every handover) while its "
                f"task time falls from {m['task_before']:.1f} s to {m['task_after']:.1f} s, so "
                "the share rises; the paper's controller kept the overlap negligible (IV-D)"
            )
        return text
    if target.rule == "test":
        return (
            f"p below {target.alpha:g} in the paper's direction in {row['within']:.0%} of "
            f"cohorts (mean effect {_signed(row.get('effect_mean'))})"
        )
    if target.rule == "range":
        spans = [r for r in row["person_range"] if None not in r]
        low = min((r[0] for r in spans), default=None)
        high = max((r[1] for r in spans), default=None)
        return (
            f"people fall outside the paper's per-person range in "
            f"{1 - row['within']:.0%} of cohorts (all cohorts' people: "
            f"{fmt_value(target, low)}–{fmt_value(target, high)})"
        )
    ds = _numbers(row["distance_se"])
    mean = statistics.fmean(ds) if ds else math.nan
    return f"the cohorts' figure lies {_signed(mean)} standard errors from the paper's on average"


def _signed(v: Any) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:+.2f}"


def _numbers(values: list[Any]) -> list[float]:
    return [float(v) for v in values if v is not None and not math.isnan(float(v))]


def summarise_spreads(scores: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per spread: the paper's SD (and range), each cohort's SD and range, and the shares of
    cohorts whose SD lies in the paper's band and whose range lies inside the paper's."""
    out: dict[str, dict[str, Any]] = {}
    for sp in SPREADS:
        sds = [s.get(f"{sp.name}:sd") for s in scores]
        lows = [s.get(f"{sp.name}:min") for s in scores]
        highs = [s.get(f"{sp.name}:max") for s in scores]
        lo, hi = sp.band
        nums = _numbers(sds)
        row: dict[str, Any] = {
            "paper_sd": float(sp.sd),
            "paper_range": list(sp.span) if sp.span else None,
            "sd_band": [lo, hi],
            "sd_mean": statistics.fmean(nums) if nums else None,
            "sd_min": min(nums) if nums else None,
            "sd_max": max(nums) if nums else None,
            "sd_within": sum(v is not None and lo <= v <= hi for v in sds) / len(scores),
            "range_min": min(_numbers(lows), default=None),
            "range_max": max(_numbers(highs), default=None),
            "cohorts": [[a, b, c] for a, b, c in zip(sds, lows, highs, strict=True)],
        }
        if sp.span:
            row["range_inside"] = sum(
                a is not None and b is not None and sp.span[0] <= a and b <= sp.span[1]
                for a, b in zip(lows, highs, strict=True)
            ) / len(scores)
        out[sp.name] = row
    return out


def run(
    protocol: Protocol,
    out: Path,
    participants: int,
    cohorts: int,
    seed: int,
    engine: Engine,
    on_cohort: Callable[[int, Path], None] | None = None,
    pull: str = "stepped",
) -> dict[str, Any]:
    """K cohorts (seeds seed, seed + 1, …) into `out`, scored; writes the report files (`FILES`,
    recorded in the folder's manifest: `opto_cli.outfolder`) and returns replication.json's
    content (targets, spreads, the run's n, seeds, reading and the simulated robot's pull:
    opto_cli.robot.sim).

    Every cohort folder already in `out` is checked first (`check`): a rerun either matches
    what is on disk or refuses before any cohort runs, so replication.json's seeds are the
    seeds its figures came from.
    """
    missing = [name for name in PAPER_PARAMETERS if name not in protocol.parameters]
    if missing:  # the targets are the paper's figures, by the paper's parameter names
        raise OptoError(
            f"the replication scores against the paper's Results, which are by its parameters "
            f"({', '.join(PAPER_PARAMETERS)}); this protocol has no {', '.join(missing)}",
            hint="Run opto simulate cohort and opto analyze on it, or opto simulate power "
            "(the effects that apply).",
        )
    plan = check(protocol, out, participants, cohorts, seed, pull)
    outfolder.check(out, FILES)
    outfolder.make(out)
    scored: dict[int, Any] = {}

    def done(k: int, results: list[cohort.MemberResult]) -> None:
        folder, members = plan[k]
        hands = {m.participant: draw(protocol, m.seed).dominant for m in members}
        scored[k] = score(folder, hands)
        if on_cohort:
            on_cohort(k, folder)

    sweep = [
        cohort.Cohort(folder, members, f"--seed {seed}, cohort {k + 1}")
        for k, (folder, members) in enumerate(plan)
    ]
    # one pool (and one kept robot a worker) for every cohort, each scored as it completes
    cohort.run_cohorts(
        protocol, sweep, workers=engine.workers, engine=engine, on_cohort=done, pull=pull
    )
    scores = [scored[k] for k in range(cohorts)]
    table = summarise(scores)
    spreads = summarise_spreads(scores)
    needs = {k: v.sentence for k, v in requirements(protocol).items()}
    for name, sentence in needs.items():
        spreads[name]["paper_requires"] = sentence
        if "why" in table.get(name, {}):
            table[name]["why"] += f"; {sentence}"
    meta = {
        "participants": participants,
        "cohorts": cohorts,
        "seeds": [seed + k for k in range(cohorts)],
        "reading": protocol.reading,
        "pull": pull,
        "unreachable": unreachable(participants),
    }
    report = {
        **meta,
        "targets": table,
        "spreads": spreads,
        "not_reproduced": not_reproduced(table, spreads),
        "not_scored": [{"result": r, "why": w} for r, w in NOT_SCORED],
    }
    with outfolder.Staged(out) as stage:  # in place whole, or not at all
        (stage.folder / "replication.json").write_text(json.dumps(report, indent=2))
        (stage.folder / "replication.md").write_text(markdown(table, meta, spreads))
        replicate_figure.draw(figure(table, spreads, meta), stage.folder / "replication.png")
        stage.keep([stage.folder / name for name in FILES])
    return report


def not_reproduced(
    table: Mapping[str, Mapping[str, Any]], spreads: Mapping[str, Mapping[str, Any]]
) -> list[dict[str, str]]:
    """Every target and spread the model does not reproduce (fewer than half the cohorts
    match), with what the cohorts show and, where known, why."""
    out = [{"figure": name, "why": row["why"]} for name, row in table.items() if "why" in row]
    for name, row in spreads.items():
        if row["sd_within"] >= 0.5:
            continue
        text = (
            f"the within-cohort SD is {_two(row['sd_mean'])} on average against the paper's "
            f"{row['paper_sd']:g} (band {row['sd_band'][0]:.2f}–{row['sd_band'][1]:.2f})"
        )
        if "paper_requires" in row:
            text += f"; {row['paper_requires']}"
        out.append({"figure": f"{name} (SD)", "why": text})
    return out


def pulls(meta: Mapping[str, Any]) -> str:
    """`; pulls extrapolated` for a replication whose simulated robot extrapolated them (the
    default, stepped, goes unsaid: every replication before the choice existed was)."""
    pull = meta.get("pull", "stepped")
    return "" if pull == "stepped" else f"; pulls {pull}"


def check(
    protocol: Protocol,
    out: Path,
    participants: int,
    cohorts: int,
    seed: int,
    pull: str = "stepped",
) -> list[tuple[Path, list[cohort.Member]]]:
    """Each cohort's folder and members, every folder checked against what is on disk: the
    same seeds, protocol, participant model and pull, and no participant the cohort does not
    have (the cohort's analysis would count it)."""
    plan = []
    for k in range(cohorts):
        folder = out / f"cohort_{k + 1}"
        members = cohort.members(participants, seed + k)
        planned = [Planned(m.participant, m.seed, pull) for m in members]
        check_rerun(folder, protocol, planned, exact=True, how=f"--seed {seed}, cohort {k + 1}")
        plan.append((folder, members))
    return plan


def _fmt(v: Any) -> str:
    return "–" if v is None else f"{v:.4g}"


def fmt_p(p: Any) -> str:
    """A p value as a reader wants it: 3 decimals, or below 0.001 two significant digits."""
    if p is None or (isinstance(p, float) and math.isnan(p)):
        return "–"
    if p < 0.0001:
        return "< 0.0001"
    return f"{p:.3f}" if p >= 0.001 else f"{p:.2g}"


def fmt_value(target: Target, v: Any, sd: bool = False) -> str:
    """A figure in the target's own terms: a share as a percentage, else 3 significant digits
    (an SD to 2)."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if target.percent:
        return f"{100 * v:.1f}%" if not sd else f"{100 * v:.1f} pp"
    return f"{v:.2g}" if sd and abs(v) < 1 else (f"{v:.2f}" if sd else f"{v:.3g}")


WITHIN = (
    "within: the share of cohorts that match the paper's figure by the target's rule: a mean, "
    f"share or rate within {SE_BAND:g} standard errors of the paper's (the SE of the "
    "difference, the paper's at its n and the cohort's at its own), every person inside a "
    "per-person range, a test at the paper's significance in its direction, or, where the "
    "paper found no change, p above its bound. Reproduced: at least half the cohorts within."
)
"""What a target's `within` column says (the console's table and replication.md)."""
SPREAD_OVER_COHORTS = (
    "mean, sd or largest p: over the cohorts (a test: the mean p, and the largest p any "
    "cohort gave; where the paper found no change, the smallest; a per-person range: the "
    "lowest and highest person of every cohort)."
)
SPREADS_NOTE = (
    "SD within: the share of cohorts whose SD lies in the paper's SD ± its standard "
    f"error at n = {PAPER_N} (σ/√(2(n − 1))); range inside: whose lowest and highest "
    "person lie inside the paper's range."
)


def cell(target: Target, row: Mapping[str, Any]) -> tuple[str, str]:
    """(mean, spread over cohorts) of one target, formatted: a value's SD, or for a p value
    the largest any cohort gave (an SD of p values below 0.0001 reads as nothing); a per-person
    range: the lowest and highest person of all cohorts."""
    if target.rule == "range":
        ends = _numbers([v for pair in row.get("person_range", []) for v in pair])
        low, high = (min(ends), max(ends)) if ends else (None, None)
        return f"{fmt_value(target, low)}–{fmt_value(target, high)}", "every person"
    if row["measure"] == "p":
        ps = [float(c[1]) for c in row["cohorts"] if c[1] is not None and not math.isnan(c[1])]
        if target.rule == "null":
            return "p " + fmt_p(row["mean"]), "smallest " + fmt_p(min(ps) if ps else None)
        return "p " + fmt_p(row["mean"]), "largest " + fmt_p(max(ps) if ps else None)
    return fmt_value(target, row["mean"]), fmt_value(target, row["sd"], sd=True)


def unreachable_sentence(meta: Mapping[str, Any]) -> str | None:
    names = meta.get("unreachable") or []
    if not names:
        return None
    n = meta["participants"]
    return (
        f"With {n} participants a two-sided signed-rank test cannot give p below "
        f"2/2^{n} = {smallest_p(n):.2g}, so no cohort can reach the paper's significance on "
        f"{', '.join(names)}: take at least {_fewest_for(names)} participants."
    )


def _fewest_for(names: list[str]) -> int:
    alpha = min(t.alpha for t in TARGETS if t.name in names)
    n = 1
    while smallest_p(n) >= alpha:
        n += 1
    return n


BY_NAME = {t.name: t for t in TARGETS}


def markdown(
    table: Mapping[str, Mapping[str, Any]],
    meta: Mapping[str, Any],
    spreads: Mapping[str, Mapping[str, Any]] | None = None,
) -> str:
    lines = [
        f"# Simulated replication: {_cohorts(meta['cohorts'])} of {meta['participants']} "
        f"(seeds {', '.join(map(str, meta['seeds']))}; reading {meta.get('reading', '?')}"
        f"{pulls(meta)})",
        "",
        "| target | paper | simulated mean ± SD over cohorts (p: mean, largest) | within |",
        "|---|---|---|---|",
    ]
    for name, row in table.items():
        mean, sd = cell(BY_NAME[name], row)
        extra = f" (effect {row['effect_mean']:+.3g})" if "effect_mean" in row else ""
        spread = f"{mean} ± {sd}"
        if row["measure"] == "p":
            spread = f"{mean}, {sd}"
        elif BY_NAME[name].rule == "range":
            spread = f"{sd} {mean}"
        lines.append(f"| {name} | {row['paper']} | {spread}{extra} | {row['within']:.0%} |")
    lines.append("")
    lines.append(WITHIN)
    sentence = unreachable_sentence(meta)
    if sentence:
        lines += ["", sentence]
    if spreads:
        lines += [
            "",
            "## Spreads within a cohort",
            "",
            "| figure | paper SD (band) | cohort SD: mean (min–max) | SD within | paper range | "
            "cohort ranges | range inside |",
            "|---|---|---|---|---|---|---|",
        ]
        for name, row in spreads.items():
            lines.append(spread_row_md(name, row))
        lines += [
            "",
            SPREADS_NOTE,
            "",
            "What the paper's own figures require of 30 whole numbers:",
            "",
        ]
        for name, row in spreads.items():
            if "paper_requires" in row:
                lines.append(f"- {name}: {row['paper_requires']}.")
    lines += ["", *verdict_lines(table, meta, spreads, "- ")]
    return "\n".join(lines) + "\n"


def verdict_lines(
    table: Mapping[str, Mapping[str, Any]],
    meta: Mapping[str, Any],
    spreads: Mapping[str, Mapping[str, Any]] | None,
    bullet: str,
) -> list[str]:
    """What the model does not reproduce and why, what is built into it, and what is not
    scored: the end of replication.md and of the console's report."""
    missed = meta.get("not_reproduced")
    if missed is None:
        missed = not_reproduced(table, spreads or {})
    lines = ["Not reproduced by the model (fewer than half the cohorts match):"]
    lines += [f"{bullet}{m['figure']}: {m['why']}." for m in missed] or [f"{bullet}none."]
    noted = [(name, row["note"]) for name, row in table.items() if "note" in row]
    if noted:
        lines += ["", "Built into the model or fitted to the paper (a match tests no hypothesis):"]
        lines += [f"{bullet}{name}: {note}." for name, note in noted]
    lines += ["", "Not scored (section V results the simulation cannot give):"]
    lines += [f"{bullet}{r}: {w}." for r, w in NOT_SCORED]
    return lines


def spread_cells(name: str, row: Mapping[str, Any]) -> list[str]:
    """figure, paper SD (band), cohort SD, SD within, paper range, cohort ranges, range inside."""
    lo, hi = row["sd_band"]
    rng = row["paper_range"]
    return [
        name,
        f"{row['paper_sd']:g} ({lo:.2f}–{hi:.2f})",
        f"{_two(row['sd_mean'])} ({_two(row['sd_min'])}–{_two(row['sd_max'])})",
        f"{row['sd_within']:.0%}",
        f"{rng[0]}–{rng[1]}" if rng else "–",
        f"{_two(row['range_min'])}–{_two(row['range_max'])}",
        f"{row['range_inside']:.0%}" if "range_inside" in row else "–",
    ]


def spread_row_md(name: str, row: Mapping[str, Any]) -> str:
    return "| " + " | ".join(spread_cells(name, row)) + " |"


def _two(v: Any) -> str:
    return "–" if v is None else f"{v:.3g}"


@dataclass(frozen=True)
class Figure:
    """What replication.png shows (`figures.replicate` draws it)."""

    rows: list[tuple[str, list[float]]]
    """Each value target and spread, its cohorts in units of the paper's band (−1 to 1)."""
    significance: list[tuple[str, list[float], float]]
    """Each significance target: its cohorts' p values (at least 1e-12) and the paper's α."""
    title: str


def figure(
    table: Mapping[str, Mapping[str, Any]],
    spreads: Mapping[str, Mapping[str, Any]],
    meta: Mapping[str, Any],
) -> Figure:
    """Simulated against paper: each mean, share or rate in units of 2 SE of its difference
    from the paper's (clipped at ±4), each per-person range's lowest and highest person and
    each spread in units of the paper's range or SD band, and the p values of the tests
    against the paper's α (or, where it found no change, its bound)."""
    rows: list[tuple[str, list[float]]] = []
    for t in TARGETS:
        row = table[t.name]
        if t.rule == "range":
            centre, half = (t.low + t.high) / 2, (t.high - t.low) / 2
            ends = _numbers([v for pair in row["person_range"] for v in pair])
            rows.append((f"{t.name} (people)", [(v - centre) / half for v in ends]))
        elif not t.tested:
            ds = _numbers(row["distance_se"])
            rows.append((t.name, [max(-4.0, min(4.0, v / SE_BAND)) for v in ds]))
    for name, srow in spreads.items():
        lo, hi = srow["sd_band"]
        centre, half = (lo + hi) / 2, (hi - lo) / 2
        values = _numbers([c[0] for c in srow["cohorts"]])
        rows.append((f"{name} (SD)", [(v - centre) / half for v in values]))
    significance = [
        (
            t.name,
            [max(float(v[1]), 1e-12) for v in table[t.name]["cohorts"] if v[1] is not None],
            t.alpha,
        )
        for t in TARGETS
        if t.tested
    ]
    title = (
        f"Simulated replication of the paper's Results: {_cohorts(meta['cohorts'])} of "
        f"n = {meta['participants']}, seeds {_seeds(meta['seeds'])}, reading "
        f"{meta.get('reading', '?')}"
    )
    return Figure(rows, significance, title)


def _cohorts(k: int) -> str:
    return f"{k} cohort" if k == 1 else f"{k} cohorts"


def _seeds(seeds: list[int]) -> str:
    if len(seeds) > 2 and seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}–{seeds[-1]}"
    return ", ".join(map(str, seeds))
