"""Statistical power of the paper's tests under the simulated participant: `opto simulate power`.

For each cohort size N and each effect the paper tests, the share of K simulated cohorts whose
test reaches it at α (p < α, in the paper's direction), with its Wilson 95% interval. The
effects: each tuned value against its range's midpoint (speed faster, x closer, height lower,
grip lower: Wilcoxon signed-rank, one-sample), H-IDLE up and F-DEL down after tuning (paired),
and the evaluation score above chance (each person's share of trials naming their own handover
against 1/2, one-sample signed-rank). Every p value but the last is the one `opto analyze`
reports (`opto_cli.analysis`); the last uses the analysis's own test on its per-person scores.

Cohorts are nested: cohort k is one cohort of the largest N (seed S + k − 1, the people of
`opto simulate cohort --participants N --seed S+k-1`), and its first n people are the cohort
of size n, exactly the cohort `--participants n` with that seed would run. So each size's
estimate is over K independent cohorts, the sizes share people (their curves are correlated,
as a planner adding people to a study would see), and the sessions run are K × max(N), not
K × ΣN. Each cohort folder is an ordinary data folder, checked against what is on disk before
anything runs (`opto_cli.simulation.rerun`), so a rerun resumes or refuses.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from opto_cli import outfolder
from opto_cli.errors import OptoError
from opto_cli.limits import MAX_COHORT
from opto_cli.protocol import Protocol
from opto_cli.simulation import cohort
from opto_cli.simulation.engine import Engine
from opto_cli.simulation.figures import power as power_figure
from opto_cli.simulation.replicate import PAPER_TESTED
from opto_cli.simulation.rerun import Planned, check_rerun

if TYPE_CHECKING:
    import pandas as pd

    from opto_cli.analysis.load import Study

PAPER_N = 30
FILES = ("power.json", "power.md", "power.png")
"""What `run` writes into its folder besides the cohorts (never over a user's file of the same
name), swapped in whole (`outfolder.Staged`)."""
TARGET_POWER = 0.8
HOLM = (
    "Holm: each cohort's p values adjusted by Holm's step-down method over every test of the "
    "table (a test with too few people counts as p = 1), then the same rule."
)
N_NEEDED = (
    "N for 80%: where the power curve first reaches 80%, interpolated linearly between the "
    "sizes tried around it, with its Monte Carlo interval, where the Wilson 95% bounds reach "
    "80% the same way (≤ n: already at the smallest size; > n: not within the sizes tried)."
)


IDEAL = (
    "built into the model: [participant.ideal] puts the ideal values on the paper's side of the "
    "midpoint by hand (means and SDs); only the answer noise around them is fitted"
)
TIMING = "built into the model: [participant.timing] {}, set by hand, not fitted"


@dataclass(frozen=True)
class Effect:
    name: str
    label: str  # what a reader calls it
    sign: int  # +1: the paper's direction is up (or above the midpoint), -1 down
    note: str  # where the effect comes from in the model: its power holds by construction
    paper: bool = True  # a test the paper reports (the joint power is over these)


EFFECTS: tuple[Effect, ...] = (
    Effect("tuned_v_max_vs_mid", "speed faster than mid", +1, IDEAL),
    Effect("tuned_x_vs_mid", "x closer than mid", +1, IDEAL),
    Effect("tuned_z_vs_mid", "height lower than mid", -1, IDEAL),
    Effect("tuned_f_min_vs_mid", "grip lower than mid", -1, IDEAL),
    Effect("h_idle_after_tuning", "H-IDLE up after tuning", +1, TIMING.format("discomfort_rest")),
    Effect(
        "f_del_after_tuning",
        "F-DEL down after tuning",
        -1,
        TIMING.format("discomfort_delay and discomfort_pull"),
    ),
    Effect(
        "r_idle_after_tuning",
        "R-IDLE down after tuning",
        -1,
        TIMING.format("discomfort_delay and discomfort_pull"),
    ),
    Effect(
        "evaluation_above_chance",
        "evaluation above chance*",
        +1,
        "not a test the paper reports (it gives the scores, 3.19 of 5, and no test); the "
        "recognition noise behind it is fitted to those scores",
        paper=False,
    ),
)
NOT_THE_PAPERS = (
    "* not a test the paper reports: each person's share of trials naming their own handover "
    "against 1/2 (one-sample signed-rank), left out of the joint power."
)


BETWEEN = (
    "built into the model: [objects.{second}] ideal_shift {shift:+g} {unit} against "
    "[objects.{first}] {base:+g}, set by hand, not fitted"
)
NO_SHIFT = (
    "no ideal_shift between the two objects: the model's ideal is the same, so the share that "
    "reaches α is the test's false-positive rate"
)


def between_name(parameter: str, first: str, second: str) -> str:
    """The effect's name: `{parameter}_{second}_vs_{first}`."""
    return f"{parameter}_{second}_vs_{first}"


def object_effects(protocol: Protocol) -> tuple[Effect, ...]:
    """A protocol with objects: for each tuned parameter and each two objects, the difference
    between them (`opto analyze`'s paired signed-rank test, second − first, two-sided). Its
    direction is the model's: the sign of the objects' ideal_shift difference (none: either
    direction counts, and the power is the false-positive rate)."""
    if protocol.blocks is None:
        return ()
    names = protocol.blocks.objects
    out = []
    for name in protocol.order:
        unit = protocol.parameters[name].unit
        for i, first in enumerate(names):
            for second in names[i + 1 :]:
                base = protocol.objects[first].ideal_shift.get(name, 0.0)
                shift = protocol.objects[second].ideal_shift.get(name, 0.0)
                sign = (shift > base) - (shift < base)
                note = BETWEEN.format(second=second, shift=shift, unit=unit, first=first, base=base)
                out.append(
                    Effect(
                        between_name(name, first, second),
                        f"{name}: {second} − {first}",
                        sign,
                        note if sign else NO_SHIFT,
                        paper=False,
                    )
                )
    return tuple(out)


def applicable(protocol: Protocol) -> tuple[Effect, ...]:
    """The effects the paper tests that apply to `protocol`: a tuned value's needs a parameter
    of the paper's name (`replicate.PAPER_TESTED`), the others apply to every protocol. A
    protocol with objects: the differences between its objects (`object_effects`)."""
    if protocol.blocks is not None:
        return object_effects(protocol)
    tested = {f"tuned_{name}_vs_mid": name for name in PAPER_TESTED}
    return tuple(
        e for e in EFFECTS if e.name not in tested or tested[e.name] in protocol.parameters
    )


def parse_sizes(text: str) -> list[int]:
    """`10,20,30,40` → [10, 20, 30, 40]: whole numbers ≥ 2, each once, in increasing order."""
    sizes: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        if not part.isdigit() or not 2 <= int(part) <= MAX_COHORT:
            raise OptoError(
                f"--participants {text!r}: {part!r} is not a cohort size (a whole number from "
                f"2 to {MAX_COHORT:,})",
                hint="Give sizes separated by commas: --participants 10,20,30,40",
            )
        sizes.append(int(part))
    if not sizes:
        raise OptoError("--participants: no cohort size given", hint="--participants 10,20,30")
    return sorted(set(sizes))


def wilson(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The Wilson score 95% interval of a binomial proportion."""
    if n <= 0:
        return math.nan, math.nan
    p = successes / n
    denominator = 1 + z**2 / n
    centre = (p + z**2 / (2 * n)) / denominator
    half = z * math.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / denominator
    low = 0.0 if successes == 0 else max(0.0, centre - half)  # exact at the ends, not 1e-18
    high = 1.0 if successes == n else min(1.0, centre + half)
    return low, high


def plan(
    protocol: Protocol,
    out: Path,
    sizes: Sequence[int],
    cohorts: int,
    seed: int,
    pull: str = "extrapolated",
) -> list[tuple[Path, list[cohort.Member]]]:
    """Each cohort's folder and members (the largest size), checked against what is on disk."""
    if cohorts < 1:
        raise OptoError(f"--cohorts must be at least 1, got {cohorts}")
    largest = max(sizes)
    planned = []
    for k in range(cohorts):
        folder = out / f"cohort_{k + 1}"
        members = cohort.members(largest, seed + k)
        how = f"--seed {seed}, cohort {k + 1}"
        check_rerun(
            folder,
            protocol,
            [Planned(m.participant, m.seed, pull) for m in members],
            exact=True,
            how=how,
        )
        planned.append((folder, members))
    return planned


def subset(study: Study, participants: Sequence[str]) -> Study:
    """The study restricted to these participants: every table's rows of theirs (the same
    figures as loading only them: tests/test_power.py checks it)."""
    import pandas as pd

    keep = set(participants)
    changes: dict[str, Any] = {}
    for f in fields(study):
        value = getattr(study, f.name)
        if isinstance(value, pd.DataFrame) and "participant" in value.columns:
            changes[f.name] = value[value["participant"].isin(keep)].reset_index(drop=True)
    return replace(study, **changes)


def above_chance(correct: pd.Series, trials: pd.Series) -> pd.Series:
    """Each person's share of trials naming their own handover, less chance (1/2), computed as
    one division of whole numbers, (2·correct − trials) / (2·trials).

    Two people as far above chance as the other is below (4 of 5 and 1 of 5) are then the same
    distance from 1/2 to the last bit, so the signed-rank test ranks them as the tie they are;
    `correct / trials − 0.5` gives 0.30000000000000004 and 0.3, and breaks it."""
    c = correct.astype(float)
    t = trials.astype(float)
    return (2 * c - t) / (2 * t)


def outcomes(
    study: Study, alpha: float, effects: Sequence[Effect] = EFFECTS
) -> dict[str, dict[str, Any]]:
    """Per effect: the cohort's effect (signed mean difference), p, and whether it reaches α in
    the paper's direction (a study with objects: `object_effects`, the tests between them)."""
    from opto_cli.analysis import inferential as inf
    from opto_cli.analysis.results import analyse, object_differences

    results = analyse(study)
    if study.objects:
        between: dict[str, tuple[float | None, float | None]] = {}
        for b in results.stats.between_objects:
            diffs = object_differences(results.tuned, b.parameter, b.first, b.second)
            mean = float(diffs.mean()) if len(diffs) else None
            between[between_name(b.parameter, b.first, b.second)] = (mean, b.test.p)
        return _judged(between, effects, alpha)
    d = results.stats.as_dict()
    raw: dict[str, tuple[float | None, float | None]] = {}
    for name in (n for n in PAPER_TESTED if n in d["tuned"]):
        t = d["tuned"][name]
        mean = t["mean"]
        raw[f"tuned_{name}_vs_mid"] = (
            None if mean is None else float(mean) - float(t["midpoint"]),
            t["test"]["p"],
        )
    for metric in ("h_idle", "f_del", "r_idle"):
        f = d["fluency"][metric]
        raw[f"{metric}_after_tuning"] = (f["change"]["mean"], f["test"]["p"])
    per = results.per_participant
    shares = above_chance(per["evaluation_correct"], per["evaluation_trials"])
    test = inf.wilcoxon(
        shares.to_numpy(), "wilcoxon signed-rank, one-sample against 1/2", inf.MIN_USED
    )
    clean = shares.dropna()
    raw["evaluation_above_chance"] = (float(clean.mean()) if len(clean) else None, test.p)
    return _judged(raw, EFFECTS, alpha)


def _judged(
    raw: Mapping[str, tuple[float | None, float | None]],
    effects: Sequence[Effect],
    alpha: float,
) -> dict[str, dict[str, Any]]:
    """Each effect's (effect, p) with Holm's adjusted p and whether each reaches α."""
    from opto_cli.analysis import inferential as inf

    present = [e for e in effects if e.name in raw]
    # Holm over every test of the cohort; a test with no p (too few people) counts as p = 1
    ps = [raw[e.name][1] for e in present]
    adjusted = inf.holm([1.0 if p is None or math.isnan(p) else p for p in ps])
    out = {}
    for e, p_holm in zip(present, adjusted, strict=True):
        effect, p = raw[e.name]
        out[e.name] = {
            "effect": effect,
            "p": p,
            "reached": reaches(effect, p, e.sign, alpha),
            "p_holm": None if _missing(p) else p_holm,
            "reached_holm": reaches(effect, None if _missing(p) else p_holm, e.sign, alpha),
        }
    return out


def _missing(p: float | None) -> bool:
    return p is None or math.isnan(float(p))


def reaches(effect: float | None, p: float | None, sign: int, alpha: float) -> bool:
    """p below α with the effect in the paper's direction (`sign` 0: in either)."""
    return bool(
        p is not None
        and effect is not None
        and not math.isnan(float(p))
        and float(p) < alpha
        and (effect * sign > 0 if sign else effect != 0)
    )


def crossing(sizes: Sequence[int], power: Sequence[float], target: float) -> float | None:
    """Where a power curve first reaches `target`, interpolated linearly between the two grid
    sizes around it (the smallest size when it already does there; None when it never does)."""
    for i, (n, p) in enumerate(zip(sizes, power, strict=True)):
        if p >= target:
            if i == 0:
                return float(n)
            n0, p0 = sizes[i - 1], power[i - 1]
            return n0 + (target - p0) * (n - n0) / (p - p0)
    return None


def needed(
    rows: Sequence[Mapping[str, Any]], sizes: Sequence[int], key: str = ""
) -> dict[str, Any]:
    """N for the target power by interpolation (`crossing`) and its Monte Carlo interval: the
    same crossing of the Wilson 95% bounds (the upper bound's is the low end, the lower
    bound's the high end; None: not reached within the sizes tried). `key` "_holm": Holm's."""
    point = crossing(sizes, [r[f"power{key}"] for r in rows], TARGET_POWER)
    low = crossing(sizes, [r[f"high{key}"] for r in rows], TARGET_POWER)
    high = crossing(sizes, [r[f"low{key}"] for r in rows], TARGET_POWER)
    return {"n": point, "low": low, "high": high, "first": float(min(sizes))}


def summarise(
    per_cohort: Sequence[Mapping[int, Mapping[str, Mapping[str, Any]]]],
    sizes: Sequence[int],
    effects: Sequence[Effect] = EFFECTS,
) -> dict[str, dict[str, Any]]:
    """Per effect and size: cohorts reaching it, power and its Wilson interval, unadjusted and
    with Holm's adjusted p (`outcomes`); the smallest size tried that reaches 80% (`n_for_80`)
    and the interpolated N with its interval (`needed`), unadjusted and Holm's."""
    out: dict[str, dict[str, Any]] = {}
    for e in effects:
        by_size: dict[str, Any] = {}
        for n in sizes:
            by_size[str(n)] = {
                **_share([c[n][e.name]["reached"] for c in per_cohort]),
                **_share([c[n][e.name]["reached_holm"] for c in per_cohort], "_holm"),
                "p": [c[n][e.name]["p"] for c in per_cohort],
                "p_holm": [c[n][e.name]["p_holm"] for c in per_cohort],
            }
        rows = [by_size[str(n)] for n in sizes]
        enough = [n for n in sizes if by_size[str(n)]["power"] >= TARGET_POWER]
        out[e.name] = {
            "label": e.label,
            "sign": e.sign,
            "paper": e.paper,
            "note": e.note,
            "sizes": by_size,
            "n_for_80": enough[0] if enough else None,
            "n_needed": needed(rows, sizes),
            "n_needed_holm": needed(rows, sizes, "_holm"),
        }
    return out


def _share(hits: Sequence[bool], key: str = "") -> dict[str, Any]:
    """How many of the cohorts, the share and its Wilson 95% interval."""
    k = len(hits)
    reached = sum(bool(h) for h in hits)
    low, high = wilson(reached, k)
    return {
        f"reached{key}": reached,
        **({"cohorts": k} if not key else {}),
        f"power{key}": reached / k,
        f"low{key}": low,
        f"high{key}": high,
    }


def joint(
    per_cohort: Sequence[Mapping[int, Mapping[str, Mapping[str, Any]]]],
    sizes: Sequence[int],
    effects: Sequence[Effect] = EFFECTS,
) -> dict[str, Any]:
    """The power of the paper's tests together: per size, the share of cohorts in which every
    one of them reaches α in the paper's direction (and with Holm's adjusted p)."""
    names = [e.name for e in effects if e.paper]
    by_size: dict[str, Any] = {}
    for n in sizes:
        by_size[str(n)] = {
            **_share([all(c[n][name]["reached"] for name in names) for c in per_cohort]),
            **_share(
                [all(c[n][name]["reached_holm"] for name in names) for c in per_cohort], "_holm"
            ),
        }
    rows = [by_size[str(n)] for n in sizes]
    return {
        "label": "all the paper's tests",
        "effects": names,
        "sizes": by_size,
        "n_needed": needed(rows, sizes),
        "n_needed_holm": needed(rows, sizes, "_holm"),
    }


def run(
    protocol: Protocol,
    out: Path,
    sizes: Sequence[int],
    cohorts: int,
    seed: int,
    engine: Engine,
    alpha: float = 0.05,
    on_cohort: Callable[[int, Path], None] | None = None,
    pull: str = "extrapolated",
) -> dict[str, Any]:
    """K nested cohorts into `out` (made if need be), each analysed at every size; writes
    power.json, power.md and power.png (`FILES`, `figures.power`: refused before any work over
    a user's file of those names, swapped in whole) and returns power.json's content.

    Every cohort's sessions run in one pool of workers (`cohort.run_cohorts`: one robot per
    worker for the whole sweep), and each cohort is analysed here as soon as its last session
    is done, while the workers go on with the next. A cohort with a failed participant is not
    analysed; the others are run to the end (their sessions kept) before the error.

    The simulated robot extrapolates each pull's end by default (`pull`: opto_cli.robot.sim):
    the choices, and so the tuned values and the evaluation, are the stepped robot's; a
    release can come a step (1/240 s) apart, which the timing effects' tests do not feel."""
    from opto_cli.analysis.load import load_study

    if not 0 < alpha < 1:
        raise OptoError(f"--alpha must lie between 0 and 1, got {alpha}")
    sizes = sorted(set(sizes))
    effects = applicable(protocol)
    outfolder.check(out, FILES)
    planned = plan(protocol, out, sizes, cohorts, seed, pull)
    outfolder.make(out)
    per_cohort: dict[int, dict[int, dict[str, dict[str, Any]]]] = {}
    failures: list[str] = []

    def analyse(k: int, results: list[cohort.MemberResult]) -> None:
        folder, members = planned[k]
        failed = [r for r in results if r.status == "failed"]
        if failed:
            failures.append(
                f"cohort {k + 1} ({folder}): {len(failed)} participant(s) failed, first "
                f"{failed[0].participant}: {failed[0].error}"
            )
            return
        study = load_study(folder)
        ids = [m.participant for m in members]
        per_cohort[k] = {n: outcomes(subset(study, ids[:n]), alpha, effects) for n in sizes}
        if on_cohort:
            on_cohort(k, folder)

    sweep = [
        cohort.Cohort(folder, members, f"--seed {seed}, cohort {k + 1}")
        for k, (folder, members) in enumerate(planned)
    ]
    cohort.run_cohorts(
        protocol, sweep, workers=engine.workers, engine=engine, on_cohort=analyse, pull=pull
    )
    if failures:
        raise OptoError(
            "; ".join(failures),
            hint="Rerun the same command: complete sessions are kept, the rest run again.",
        )
    report = {
        "sizes": list(sizes),
        "cohorts": cohorts,
        "seeds": [seed + k for k in range(cohorts)],
        "alpha": alpha,
        "reading": protocol.reading,
        "paper_n": PAPER_N,
        "nested": True,
        "pull": pull,
        "effects": summarise([per_cohort[k] for k in range(cohorts)], sizes, effects),
        # the paper's tests together (none in a study with objects: its tests are between them)
        **(
            {"joint": joint([per_cohort[k] for k in range(cohorts)], sizes, effects)}
            if any(e.paper for e in effects)
            else {}
        ),
        "holm": HOLM,
        "n_needed_method": N_NEEDED,
    }
    left_out = [e.label for e in EFFECTS if e not in applicable(protocol)]
    if left_out:  # a protocol without the paper's parameter names
        report["not_applicable"] = left_out
    with outfolder.Staged(out) as stage:  # in place whole, or not at all
        (stage.folder / "power.json").write_text(json.dumps(report, indent=2))
        (stage.folder / "power.md").write_text(markdown(report))
        power_figure.draw(report, TARGET_POWER, stage.folder / "power.png")
        stage.keep([stage.folder / name for name in FILES])
    return report


def cell(row: Mapping[str, Any], sep: str = " ", key: str = "") -> str:
    """`80% (62–91%)`: power and its Wilson 95% interval; with `sep` "\n" on two lines, the
    interval `62–91%` (the console's narrow columns). `key` "_holm": Holm's."""
    power, low, high = row[f"power{key}"], row[f"low{key}"], row[f"high{key}"]
    if sep == "\n":
        return f"{power:.0%}\n{100 * low:.0f}–{high:.0%}"
    return f"{power:.0%}{sep}({low:.0%}–{high:.0%})"


def needs_text(effect: Mapping[str, Any], sizes: Sequence[int]) -> str:
    """The smallest size tried whose estimate reaches 80% (`> N`: none does)."""
    n = effect["n_for_80"]
    return f"{n}" if n is not None else f"> {max(sizes)}"


def _people(v: float | None, sizes: Sequence[int]) -> str:
    if v is None:
        return f"> {max(sizes)}"
    if v <= min(sizes):
        return f"≤ {min(sizes)}"
    return f"{math.ceil(v - 1e-9)}"


def needed_text(
    effect: Mapping[str, Any], sizes: Sequence[int], key: str = "", sep: str = " "
) -> str:
    """`17 (12–26)`: the interpolated N for 80% (whole people, rounded up) and its Monte Carlo
    interval (`needed`); `sep` "\n": on two lines. `key` "_holm": Holm's."""
    need = effect[f"n_needed{key}"]
    if need["low"] is None:  # not even the interval's optimistic end reaches 80%
        return f"> {max(sizes)}"
    point = _people(need["n"], sizes)
    low, high = _people(need["low"], sizes), _people(need["high"], sizes)
    span = f"{low}–{high}" if low.isdigit() and high.isdigit() else f"{low} to {high}"
    return f"{point}\n{span}" if sep == "\n" else f"{point} ({span})"


def rows(report: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    """The table's rows: each effect, then the paper's tests together."""
    out: list[Mapping[str, Any]] = list(report["effects"].values())
    if "joint" in report:
        out.append(report["joint"])
    return out


def notes(report: Mapping[str, Any]) -> list[str]:
    """What the tables' figures mean and where each effect comes from in the model."""
    lines = [N_NEEDED, HOLM]
    if any(e["label"].endswith("*") for e in report["effects"].values()):
        lines.append(NOT_THE_PAPERS)
    if "joint" in report:
        lines.append(
            "all the paper's tests: the share of cohorts in which every test the paper reports "
            f"reaches α in its direction at once ({len(report['joint']['effects'])} tests)."
        )
    lines.append(
        "Where each effect comes from (a power near 100% from an effect set by hand measures "
        "the model's setting, not the effect):"
    )
    lines += [f"- {e['label'].rstrip('*')}: {e['note']}." for e in report["effects"].values()]
    return lines


def markdown(report: Mapping[str, Any]) -> str:
    sizes = report["sizes"]
    k = report["cohorts"]
    seeds = report["seeds"]
    lines = [
        f"# Power: {k} cohorts per size, sizes {', '.join(map(str, sizes))}, α = "
        f"{report['alpha']:g} (seeds {seeds[0]}–{seeds[-1]}; reading {report['reading']})",
        "",
    ]
    for key, title in (("", "Unadjusted (as the paper reports its p values)"), ("_holm", "Holm")):
        lines += [
            f"## {title}",
            "",
            "| effect | " + " | ".join(f"N = {n}" for n in sizes) + " | N for 80% |",
            "|---|" + "---|" * (len(sizes) + 1),
        ]
        for e in rows(report):
            cells = [cell(e["sizes"][str(n)], key=key) for n in sizes]
            lines.append(
                f"| {e['label']} | " + " | ".join(cells) + f" | {needed_text(e, sizes, key)} |"
            )
        lines.append("")
    if report.get("not_applicable"):
        lines += [
            "Not applicable to this protocol: " + "; ".join(report["not_applicable"]) + ".",
            "",
        ]
    lines += [
        f"Power: the share of the {k} cohorts whose test gives p < {report['alpha']:g} in the "
        "paper's direction, with its Wilson 95% interval. Cohorts are nested: the first n "
        "people of each cohort are its cohort of size n.",
        "",
    ]
    for line in notes(report):  # a paragraph each; the bullets one list
        lines += [line] if line.startswith("- ") else [line, ""]
    return "\n".join(lines) + "\n"
