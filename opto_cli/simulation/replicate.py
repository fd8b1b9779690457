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
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from opto_cli import outfolder
from opto_cli.errors import OptoError
from opto_cli.protocol import Protocol
from opto_cli.simulation import cohort, consistency
from opto_cli.simulation.engine import Engine
from opto_cli.simulation.figures import replicate as replicate_figure
from opto_cli.simulation.rerun import Planned, check_rerun
from opto_cli.vocab import PARAMETERS

PAPER_TESTED = ("v_max", "x", "z", "f_min")
"""The parameters whose tuned values the paper tests against the range's midpoint (section V;
the side, y, is reported as the share kept at the centre instead)."""

PAPER_PARAMETERS = PARAMETERS
"""The parameter names the paper's Results are by (the side's and height's comparisons, the
side kept at the centre, the tuned values' tests)."""

PAPER_N = 30
FILES = ("replication.json", "replication.md", "replication.png")
"""What `run` writes into its folder (never over a user's file of the same name)."""


@dataclass(frozen=True)
class Target:
    name: str
    paper: str  # as the paper reports it
    low: float  # the band a cohort's figure must fall in (value targets)
    high: float
    sign: int = 0  # significance targets: +1 up / above the midpoint, -1 down / below
    alpha: float = 0.0
    percent: bool = False  # a share: shown as a percentage


# Section V of the paper (DESIGN.md, "The paper's Results, as targets").
TARGETS: tuple[Target, ...] = (
    Target("comparisons_total", "19.2 ± 1.5 (18–21)", 17.7, 20.7),
    Target("comparisons_z", "4.1 ± 0.9 (height most)", 3.2, 5.0),
    Target("comparisons_y", "3.2 ± 0.5 (side fewest)", 2.7, 3.7),
    Target("tuning_minutes", "10–12 min", 10.0, 12.0),
    Target("handovers_per_session", "58 ± 4", 54.0, 62.0),
    Target("session_minutes", "18 ± 1.4 min", 16.6, 19.4),
    Target("success_rate", "94.83–100%, mean 99.46%", 0.9483, 1.0, percent=True),
    # 22 of 30; the band is the binomial SD at n = 30
    Target(
        "side_centre_share",
        "73.33% (22 of 30)",
        0.7333 - 0.0807,
        0.7333 + 0.0807,
        percent=True,
    ),
    Target("evaluation_score", "3.19 ± 0.92 of 5", 2.27, 4.11),
    Target("tuned_v_max_vs_mid", "faster than mid, p < 0.001", 0, 0, +1, 0.001),
    Target("tuned_x_vs_mid", "closer than mid, p < 0.01", 0, 0, +1, 0.01),
    Target("tuned_z_vs_mid", "lower than mid, p < 0.001", 0, 0, -1, 0.001),
    Target("tuned_f_min_vs_mid", "lower than mid, p < 0.02", 0, 0, -1, 0.02),
    Target("h_idle_after_tuning", "up, p < 0.01", 0, 0, +1, 0.01),
    Target("f_del_after_tuning", "down, p < 0.01", 0, 0, -1, 0.01),
)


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
    for name in PAPER_TESTED:
        t = d["tuned"][name]
        out[f"tuned_{name}_vs_mid"] = (t["mean"] - t["midpoint"], t["test"]["p"])
    for metric in ("h_idle", "f_del"):
        f = d["fluency"][metric]
        out[f"{metric}_after_tuning"] = (f["change"]["mean"], f["test"]["p"])
    minutes = ends / 60.0
    spreads = {
        "comparisons_total": d["comparisons"]["total"]["comparisons"],
        "comparisons_z": per["z"]["comparisons"],
        "comparisons_y": per["y"]["comparisons"],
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
        folder = plan[k][0]
        scored[k] = score(folder)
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
    meta = {
        "participants": participants,
        "cohorts": cohorts,
        "seeds": [seed + k for k in range(cohorts)],
        "reading": protocol.reading,
        "pull": pull,
        "unreachable": unreachable(participants),
    }
    report = {**meta, "targets": table, "spreads": spreads}
    (out / "replication.json").write_text(json.dumps(report, indent=2))
    (out / "replication.md").write_text(markdown(table, meta, spreads))
    replicate_figure.draw(figure(table, spreads, meta), out / "replication.png")
    outfolder.record(out, [out / name for name in FILES])
    return report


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
    "within: the share of cohorts inside the paper's mean ± SD (or range), or with the "
    "paper's direction at its significance."
)
"""What a target's `within` column says (the console's table and replication.md)."""
SPREAD_OVER_COHORTS = (
    "mean, sd or largest p: over the cohorts (a test: the mean p, and the largest p any "
    "cohort gave)."
)
SPREADS_NOTE = (
    "SD within: the share of cohorts whose SD lies in the paper's SD ± its standard "
    f"error at n = {PAPER_N} (σ/√(2(n − 1))); range inside: whose lowest and highest "
    "person lie inside the paper's range."
)


def cell(target: Target, row: Mapping[str, Any]) -> tuple[str, str]:
    """(mean, spread over cohorts) of one target, formatted: a value's SD, or for a p value
    the largest any cohort gave (an SD of p values below 0.0001 reads as nothing)."""
    if row["measure"] == "p":
        ps = [float(c[1]) for c in row["cohorts"] if c[1] is not None and not math.isnan(c[1])]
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
        spread = f"{mean}, {sd}" if row["measure"] == "p" else f"{mean} ± {sd}"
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
    return "\n".join(lines) + "\n"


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
    """Simulated against paper: each value and spread in units of the paper's band, and the p
    values of the significance targets against the paper's α."""
    rows: list[tuple[str, list[float]]] = []
    for t in TARGETS:
        if t.sign:
            continue
        centre, half = (t.low + t.high) / 2, (t.high - t.low) / 2
        values = _numbers(table[t.name]["cohorts"])
        rows.append((t.name, [(v - centre) / half for v in values]))
    for name, row in spreads.items():
        lo, hi = row["sd_band"]
        centre, half = (lo + hi) / 2, (hi - lo) / 2
        values = _numbers([c[0] for c in row["cohorts"]])
        rows.append((f"{name} (SD)", [(v - centre) / half for v in values]))
    significance = [
        (
            t.name,
            [max(float(v[1]), 1e-12) for v in table[t.name]["cohorts"] if v[1] is not None],
            t.alpha,
        )
        for t in TARGETS
        if t.sign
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
