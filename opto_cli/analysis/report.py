"""The results as files: `stats.json`, `summary.csv`, `report.md`, and as table sections.

`sections(stats)` turns the typed `results.Stats` into titled tables of formatted text once;
`markdown` prints them for `report.md` and the CLI draws the same sections with rich, so the
terminal and the file always agree. Output is deterministic (no clock, no absolute paths) so
a golden test can hold `report.md`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from opto_cli import outfolder
from opto_cli.analysis import export
from opto_cli.analysis.descriptive import Sample, Summary
from opto_cli.analysis.inferential import METHOD_TEXT, MIN_USED, Wilcoxon
from opto_cli.analysis.reliability import Alpha
from opto_cli.analysis.results import (
    DataUsed,
    Effort,
    Questionnaires,
    Results,
    Stats,
    object_differences,
)
from opto_cli.analysis.select import SIMULATED_STUDY

FIGURES = {
    "tuned_values.png": "tuned values per parameter (histograms, cf. the paper's Fig. 2)",
    "tuning_paths.png": "tuning paths: the values shown and the one chosen at each comparison",
    "evaluation.png": "evaluation: share naming their own handover, 95% intervals over people",
    "fluency.png": "fluency before and after tuning, per participant",
    "comparisons.png": "comparisons per parameter",
}


@dataclass(frozen=True)
class Section:
    """One titled table (first column left-aligned, the others right) and lines below it."""

    title: str
    columns: tuple[str, ...]
    rows: Sequence[tuple[str, ...]]
    lines: list[str] = field(default_factory=list)


# ---------------------------------------------------------------------------------------------
# Number formatting


def num(value: float | None, digits: int = 2) -> str:
    """Fixed decimals; an en dash for a missing value."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    text = f"{value:.{digits}f}"
    return "0" + text[2:] if text.startswith("-0") and float(text) == 0 else text


def mean_sd(s: Summary, digits: int = 2, scale: float = 1.0) -> str:
    if s.mean is None:
        return "–"
    mean = num(s.mean * scale, digits)
    if s.sd is None:
        return mean
    return f"{mean} ± {num(s.sd * scale, digits)}"


def span(s: Summary, digits: int = 0, scale: float = 1.0) -> str:
    if s.min is None or s.max is None:
        return "–"
    return f"{num(s.min * scale, digits)}–{num(s.max * scale, digits)}"


def pval(p: float | None) -> str:
    if p is None:
        return "–"
    return "< 0.0001" if p < 0.0001 else f"{p:.4f}"


def stat(value: float | None) -> str:
    if value is None:
        return "–"
    return f"{value:.0f}" if float(value).is_integer() else f"{value:.1f}"


def test_cells(test: Wilcoxon, with_r: bool = False) -> tuple[str, ...]:
    """T, z, p, how p was computed (and r); a test that was not run says why instead of T."""
    if test.statistic is None:
        why = f"too few (n′ = {test.n_used})" if test.too_few else (test.note or "not run")
        return (why, "–", "–", "–", *(("–",) if with_r else ()))
    method = METHOD_TEXT.get(test.p_method or "", test.p_method or "–")
    cells = (stat(test.statistic), num(test.z), pval(test.p), method)
    return (*cells, num(test.r)) if with_r else cells


WILCOXON_P = (
    "p is exact without ties or zeros (n′ ≤ 50), exact by sign-flip permutation with them "
    "(n ≤ 13), else the normal approximation, as 'p by' says; z always comes from the normal "
    f"approximation (tie-corrected). With fewer than {MIN_USED} non-zero differences the row "
    "says 'too few': p could not fall below 0.05."
)


def _decimals(step: float) -> int:
    """Decimals for a parameter's mean and SD: its step's, and at least two."""
    text = f"{step:.10f}".rstrip("0").rstrip(".")
    return max(2, len(text.split(".")[1]) if "." in text else 0)


# ---------------------------------------------------------------------------------------------
# Sections


def sections(stats: Stats) -> list[Section]:
    """The report's tables, in the order of the paper's Results section."""
    params = stats.parameters

    def label(name: str) -> str:
        return f"{params[name].label} ({name})"

    out = [_data(stats.data, stats)]
    if stats.sample is not None and (stats.sample.ages or _given(stats.sample)):
        out.append(_sample(stats.sample))
    out.append(_success(stats))
    if stats.objects:  # a participant's values of two objects are not independent: never pooled
        for name, one in _per_object(stats).items():
            parts = [_effort(one, label), _tuned(one, label), _evaluation(one, label)]
            out += [replace(s, title=f"{s.title}: object {name}") for s in [*parts, _fluency(one)]]
        out.append(_between_objects(stats, label))
    else:
        out.append(_effort(stats, label))
        out.append(_tuned(stats, label))
        out.append(_evaluation(stats, label))
        out.append(_fluency(stats))
    if stats.questionnaires:
        out.append(_questionnaires(stats.questionnaires))
    if stats.correlations:
        rows = [
            (c.x, c.y, str(c.test.n), num(c.test.r), pval(c.test.p))
            if c.test.r is not None
            else (c.x, c.y, str(c.test.n), f"not computed: {c.test.note}", "–")
            for c in stats.correlations.values()
        ]
        out.append(
            Section(
                "Correlations (Pearson, two-sided)",
                ("x", "y", "n", "r", "p"),
                rows,
                ["*_change: after − before, per participant."],
            )
        )
    tested = _multiple_comparisons(stats, label)
    if tested is not None:
        out.append(tested)
    if stats.data.notes:
        out.append(Section("Notes", (), [], [f"- {n}" for n in stats.data.notes]))
    return out


def _per_object(stats: Stats) -> dict[str, Stats]:
    """Each object's results in the shape of a study's, for the sections that report them."""
    return {
        name: replace(
            stats,
            comparisons=one.comparisons,
            tuned=one.tuned,
            evaluation=one.evaluation,
            fluency=one.fluency,
            objects={},
        )
        for name, one in stats.objects.items()
    }


def _between_objects(stats: Stats, label: Callable[[str], str]) -> Section:
    rows = [
        (
            label(b.parameter),
            f"{b.second} − {b.first}",
            str(b.test.n),
            str(b.test.n_used),
            *test_cells(b.test),
        )
        for b in stats.between_objects
    ]
    return Section(
        "Tuned values between objects",
        ("parameter", "difference", "pairs", "n′", "T", "z", "p", "p by"),
        rows,
        [
            "Test: Wilcoxon signed-rank, paired (second object's tuned value − first's, per "
            "participant who tuned the parameter for both), two-sided; equal values dropped "
            "before ranking (Wilcoxon's zero method), tied |differences| given their average "
            "rank; T = min(W+, W−); z positive when the second object's values are higher. "
            "Each object's values are in its table above. " + WILCOXON_P
        ],
    )


ALPHA = 0.05


def _multiple_comparisons(stats: Stats, label: Callable[[str], str]) -> Section | None:
    """Every p the report gives, unadjusted as the paper reports them, beside Holm's adjustment
    over all of them; None when the report computed no p."""
    from opto_cli.analysis.inferential import holm

    tests = []
    for suffix, one in _per_object(stats).items() if stats.objects else {"": stats}.items():
        at = f" ({suffix})" if suffix else ""
        tests += [(f"tuned {label(k)}{at}", t.test.p) for k, t in one.tuned.items()]
        tests += [(f"fluency {f.label}{at}", f.test.p) for f in one.fluency.values()]
    tests += [
        (f"tuned {label(b.parameter)}: {b.second} − {b.first}", b.test.p)
        for b in stats.between_objects
    ]
    tests += [(f"r {c.x} ~ {c.y}", c.test.p) for c in (stats.correlations or {}).values()]
    computed = [(name, p) for name, p in tests if p is not None]
    if not computed:
        return None
    adjusted = holm([p for _, p in computed])
    rows = [
        (name, pval(p), pval(q), "yes" if q < ALPHA else "no")
        for (name, p), q in zip(computed, adjusted, strict=True)
    ]
    below = sum(p < ALPHA for _, p in computed)
    stay = sum(q < ALPHA for q in adjusted)
    return Section(
        "Multiple comparisons",
        ("test", "p", "Holm p", f"Holm p < {ALPHA:g}"),
        rows,
        [
            f"The p values above are unadjusted, as the paper reports them: {len(computed)} "
            f"tests. Holm's step-down adjustment over all of them keeps the chance of any false "
            f"positive at {ALPHA:g}; with it, {stay} of the {below} results below {ALPHA:g} stay "
            "below it."
        ],
    )


PRATT_MAX_N = 13
"""Up to this many pairs Pratt's p is exact (all 2^n sign flips), as the report's own is."""


def pratt(results: Results) -> Section:
    """The report's signed-rank tests again under Pratt's zero method (`opto analyze --pratt`):
    the zeros (a tuned value at the midpoint, an unchanged metric) are ranked with the rest and
    their ranks then left out of W+ and W− (Pratt 1959), where the report drops them before
    ranking (Wilcoxon's). Under the OA many people end at the midpoint, so the two can differ.
    p: exact by sign flips up to `PRATT_MAX_N` pairs, else the normal approximation
    (tie-corrected, no continuity correction); z signed; r = z/√n over every pair."""
    import numpy as np
    from scipy import stats as sp

    from opto_cli.analysis import descriptive as desc

    params = results.stats.parameters
    tests: list[tuple[str, Wilcoxon, np.ndarray]] = []
    for suffix, one in results.objects.items() if results.objects else {"": results}.items():
        at = f" ({suffix})" if suffix else ""
        for name, t in one.stats.tuned.items():
            d = desc.offsets(one.tuned, one.parameters[name])
            tests.append((f"tuned {params[name].label} ({name}){at}", t.test, d))
        for metric, f in one.stats.fluency.items():
            flu = one.fluency
            d = (flu[f"{metric}_after"] - flu[f"{metric}_before"]).to_numpy(dtype=float)
            tests.append((f"fluency {f.label}{at}", f.test, d))
    for b in results.stats.between_objects:
        d = object_differences(results.tuned, b.parameter, b.first, b.second)
        name = f"tuned {params[b.parameter].label} ({b.parameter}): {b.second} − {b.first}"
        tests.append((name, b.test, d))
    rows = []
    for name, wilcox, d in tests:
        d = d[~np.isnan(d)]
        zeros = int(np.sum(d == 0))
        if np.count_nonzero(d) < MIN_USED:
            rows.append((name, str(len(d)), str(zeros), pval(wilcox.p), "too few", "–", "–", "–"))
            continue
        exact = len(d) <= PRATT_MAX_N
        method: Any = sp.PermutationMethod() if exact else "approx"
        p = sp.wilcoxon(d, zero_method="pratt", correction=False, method=method).pvalue
        z = sp.wilcoxon(
            d, zero_method="pratt", correction=False, alternative="greater", method="approx"
        ).zstatistic
        by = METHOD_TEXT["permutation" if exact else "approx"]
        r = float(z) / math.sqrt(len(d))
        rows.append(
            (
                name,
                str(len(d)),
                str(zeros),
                pval(wilcox.p),
                pval(float(p)),
                by,
                num(float(z)),
                num(r),
            )
        )
    return Section(
        "Zeros ranked (Pratt), on request",
        ("test", "n", "zeros", "p (zeros dropped)", "Pratt p", "Pratt p by", "Pratt z", "Pratt r"),
        rows,
        [
            "The report's tests drop the zeros before ranking (Wilcoxon's zero method) and give "
            "r = z/√n′ over the non-zero differences n′. Pratt's method ranks the zeros with the "
            "rest and then leaves their ranks out, so it uses every pair: its r is z/√n. Its p is "
            f"exact by sign flips up to {PRATT_MAX_N} pairs, else the normal approximation "
            "(tie-corrected, no continuity correction)."
        ],
    )


def _data(data: DataUsed, stats: Stats) -> Section:
    """The report's first lines: every session used, every one left out and why, who is a
    pilot or simulated, and the protocol."""
    protocols = ", ".join(f"{p.name} (sha256 {p.sha256[:12]})" for p in stats.protocols)
    used = [
        k + (f" (evaluates {data.evaluates[k]})" if k in data.evaluates else "")
        for k in data.sessions
    ]
    overview = [
        f"Sessions used ({len(used)}): {', '.join(used)}.",
        f"Left out ({len(data.left_out)}): {', '.join(data.left_out)}."
        if data.left_out
        else "Left out: none.",
        f"Participants: {data.participants}{pilot_words(data)}.",
        f"Protocol: {protocols}.",
    ]
    simulated = [n for n in stats.data.notes if n.startswith(SIMULATED_STUDY)]
    if simulated:  # the report's first line: these are not study data
        overview.insert(0, simulated[0])
    for s in data.skipped:
        overview.append(f"Skipped as malformed: {s.what}: {s.problem}")
    return Section("Data", (), [], overview)


def pilot_words(data: DataUsed) -> str:
    """`` (7 of them pilots, simulated: P02, P03, …)``: who in the figures is not study data."""
    if not data.pilots:
        return ""
    sim = set(data.simulated)
    parts = []
    if sim:
        parts.append(f"simulated: {', '.join(p for p in data.pilots if p in sim)}")
    other = [p for p in data.pilots if p not in sim]
    if other:
        parts.append(f"pilot: {', '.join(other)}")
    n = len(data.pilots)
    everyone = "all pilots" if n == data.participants else f"{n} of them pilot{'s' * (n > 1)}"
    return f" ({everyone}, not study data; {'; '.join(parts)})"


def _success(stats: Stats) -> Section:
    h, sr = stats.handovers, stats.success_rate
    reasons: dict[str, int] = {}
    for f in sr.failures:
        reasons[f.failure] = reasons.get(f.failure, 0) + f.count
    why = ", ".join(f"{k} {v}" for k, v in sorted(reasons.items()))
    per = h.per_participant
    return Section(
        "Handover success",
        ("per participant", "n", "mean ± SD", "range"),
        [
            ("success rate (%)", str(sr.rate.n), mean_sd(sr.rate, 2, 100), span(sr.rate, 2, 100)),
            ("handovers", str(per.n), mean_sd(per, 1), span(per)),
            *(
                [("session (min)", str(m.n), mean_sd(m, 1), span(m, 1))]
                if (m := stats.session_minutes) is not None and m.n
                else []
            ),
        ],
        [
            f"Failed handovers: {sr.failed} of {sr.handovers}" + (f" ({why})." if why else "."),
            "Success rate: 1 − failed / all handovers of the participant, every phase."
            + (
                " Session: the tuning session at the console, every run counted, pauses "
                "between runs left out."
                if stats.session_minutes is not None and stats.session_minutes.n
                else ""
            ),
        ],
    )


def _effort(stats: Stats, label: Callable[[str], str]) -> Section:
    comp = stats.comparisons

    def row(name: str, e: Effort) -> tuple[str, ...]:
        c = e.comparisons
        zeros = f"{e.no_preference} ({e.no_preference_participants})"
        return (name, str(c.n), mean_sd(c), span(c), zeros, mean_sd(e.seconds, 1))

    rows = [row(label(name), comp.per_parameter[name]) for name in stats.parameters]
    rows.append(row("total", comp.total))
    total = comp.total
    return Section(
        "Tuning effort: comparisons and seconds per parameter",
        ("parameter", "n", "comparisons", "range", "no preference", "seconds"),
        rows,
        [
            "Seconds: the tuning handovers' durations plus the answers' response times "
            "(tuned.csv); the total counts participants who finished every parameter.",
            f"No preference: comparisons answered 0 (the participant felt no difference), "
            f"counted among the comparisons, and in brackets how many participants gave one; "
            f"over the participants who finished every parameter, {total.no_preference} "
            f"answers from {total.no_preference_participants} of {total.comparisons.n}. Each "
            "OA reading's rule for a 0 is in the README (No preference); none is read as a 1 "
            "or a 2.",
        ],
    )


def _tuned(stats: Stats, label: Callable[[str], str]) -> Section:
    params = stats.parameters
    rows = []
    for name in params:
        t = stats.tuned[name]
        test, at = t.test, t.at_midpoint
        rows.append(
            (
                label(name),
                str(t.values.n),
                mean_sd(t.values, _decimals(params[name].step)),
                f"{t.midpoint:g}",
                "–" if not at.n else f"{at.count} ({num((at.share or 0) * 100, 0)}%)",
                f"{test.n_used}",
                *test_cells(test),
            )
        )
    lines = []
    if "y" in stats.tuned and stats.tuned["y"].at_midpoint.n:
        at, y = stats.tuned["y"].at_midpoint, params["y"]
        lines.append(
            f"Side (y) kept at the centre ({y.midpoint:g} {y.unit}): {at.count} of {at.n} "
            f"participants ({num((at.share or 0) * 100, 1)}%)."
        )
    lines.append(
        "Test: Wilcoxon signed-rank, one-sample, two-sided, of each tuned value against the "
        "range's midpoint (mid); values at the midpoint (at mid) are dropped before ranking "
        "(Wilcoxon's zero method; --pratt adds Pratt's), n′ are ranked; "
        "T = min(W+, W−); z positive above the midpoint. " + WILCOXON_P
    )
    return Section(
        "Tuned values against the range's midpoint",
        ("parameter", "n", "mean ± SD", "mid", "at mid", "n′", "T", "z", "p", "p by"),
        rows,
        lines,
    )


def _evaluation(stats: Stats, label: Callable[[str], str]) -> Section:
    ev = stats.evaluation
    rows = [
        (label(name), str(e.trials), str(e.participants), str(e.correct), num(e.share))
        for name, e in ev.per_parameter.items()
    ]
    score = ev.score
    per = [
        f"{mean_sd(summary)} named own out of {trials} trials (n = {summary.n})"
        for trials, summary in score.by_trials.items()
    ]
    alone = [
        f"{mean_sd(summary)} named own out of {n} trials" for n, summary in score.by_trials.items()
    ]
    if len(per) > 1:
        line = (
            "Score per participant, by their number of trials (never pooled): "
            + "; ".join(per)
            + f". As a share of their trials: {mean_sd(score.share)} (n = {score.correct.n})."
        )
    else:
        line = (
            f"Score per participant: {alone[0] if alone else '–'}; "
            f"as a share of their trials {mean_sd(score.share)} (n = {score.correct.n})."
        )
    return Section(
        "Evaluation: naming one's own handover",
        ("moved parameter", "trials", "participants", "named own", "share"),
        rows,
        [line],
    )


def _given(sample: Sample) -> bool:
    return any(k != "not given" for k in [*sample.gender, *sample.handedness])


def _sample(sample: Sample) -> Section:
    """The Participants paragraph: n, age mean ± SD and range, gender and handedness."""
    age = (
        (f"{sample.age_mean:.1f} ± {sample.age_sd:.1f}" if sample.age_sd is not None else "–")
        if sample.age_mean is not None
        else "–"
    )
    span = f"{sample.age_min}–{sample.age_max}" if sample.age_min is not None else "–"

    def share(counts: Mapping[str, int]) -> str:
        return ", ".join(f"{k} {v} ({100 * v / sample.n:.0f}%)" for k, v in counts.items()) or "–"

    return Section(
        "Participants",
        ("n", "age (years)", "age range", "gender", "handedness"),
        [(str(sample.n), age, span, share(sample.gender), share(sample.handedness))],
        [
            f"Age from {sample.ages} of {sample.n} participants (mean ± SD, sample SD); from "
            "each participant's participant.json (opto run asks it, or --info)."
        ],
    )


def _fluency(stats: Stats) -> Section:
    rows = [
        (
            f.label,
            str(f.test.n),
            mean_sd(f.before, 1, 100),
            mean_sd(f.after, 1, 100),
            *test_cells(f.test, with_r=True),
        )
        for f in stats.fluency.values()
    ]
    return Section(
        "Fluency before (first practice block) and after tuning (second)",
        ("metric (%)", "pairs", "before", "after", "T", "z", "p", "p by", "r"),
        rows,
        [
            "Each metric is a share of the block's task time, in % (Hoffman 2019; see "
            "opto_cli.analysis.fluency). Test: Wilcoxon signed-rank, paired (after − before), "
            "two-sided; unchanged pairs dropped before ranking (Wilcoxon's zero method; "
            "--pratt adds Pratt's); z signed, r = z/√n′ (n′: the non-zero differences, not "
            "every pair). " + WILCOXON_P + " "
            "Each participant's change is in summary.csv and stats.json.",
            *(
                [
                    "Not measured (no activity timeline: a manual robot): "
                    + ", ".join(stats.fluency_not_measured)
                    + "."
                ]
                if stats.fluency_not_measured
                else []
            ),
        ],
    )


def _questionnaires(q: Questionnaires) -> Section:
    rows = [
        (
            s.scale,
            s.when,
            f"{s.range[0]}–{s.range[1]}",
            str(s.items),
            str(s.scores.n),
            mean_sd(s.scores),
            "–" if s.agree is None else f"{s.agree} of {s.scores.n} (≥ {s.agree_at})",
            _alpha(s.alpha),
        )
        for s in q.scales
    ]
    return Section(
        "Questionnaires",
        ("scale", "when", "range", "items", "n", "mean ± SD", "agree", "α (n)"),
        rows,
        [
            "A scale is the mean of its items after reverse scoring; agree = a score at or "
            "above the instrument's agree point; α: Cronbach's alpha over the participants who "
            "answered every item (n), reverse-scored items reversed first."
        ],
    )


def _alpha(a: Alpha | None) -> str:
    if a is None:
        return "–"
    if a.alpha is None:
        return "– (1 item)" if a.items < 2 else f"– (n = {a.n})"
    return f"{num(a.alpha)} ({a.n})"


# ---------------------------------------------------------------------------------------------
# Files


def markdown(parts: Iterable[Section], figures: Sequence[str] = ()) -> str:
    """report.md: a title, one table per section, the figures written beside it."""
    lines = ["# Results", ""]
    for s in parts:
        lines += [f"## {s.title}", ""]
        if s.columns:
            lines.append("| " + " | ".join(s.columns) + " |")
            lines.append("|" + "|".join([":--"] + ["--:"] * (len(s.columns) - 1)) + "|")
            for row in s.rows:
                lines.append("| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |")
            lines.append("")
        for line in s.lines:
            lines += [line, ""]
    if figures:
        lines += ["## Figures", ""]
        for name in figures:
            lines += [f"![{_figure_text(name)}]({name})", ""]
    return "\n".join(lines).rstrip("\n") + "\n"


def figure_name(name: str, obj: str | None) -> str:
    """`tuned_values.png`, or `tuned_values_heavy.png` for one object's blocks."""
    return name if obj is None else name.replace(".png", f"_{obj}.png")


def _figure_text(name: str) -> str:
    """What a figure shows (`tuned_values_heavy.png`: the heavy object's blocks alone)."""
    if name in FIGURES:
        return FIGURES[name]
    for figure, text in FIGURES.items():
        stem = figure.removesuffix(".png") + "_"
        if name.startswith(stem) and name.endswith(".png"):
            return f"{text}: object {name.removeprefix(stem).removesuffix('.png')}"
    return name


def object_figures(objects: Sequence[str], more: Sequence[str] = ()) -> list[str]:
    """The figures drawn for a study with these objects (one set per object): `write`'s and
    the `more` the command adds."""
    return [figure_name(f, o) for o in objects for f in [*FIGURES, *more]]


def report_sections(results: Results, with_pratt: bool = False) -> list[Section]:
    """The report's sections; with `with_pratt`, the Pratt section after the tests' own."""
    parts = sections(results.stats)
    if not with_pratt:
        return parts
    at = next((i for i, s in enumerate(parts) if s.title == "Multiple comparisons"), len(parts))
    return [*parts[:at], pratt(results), *parts[at:]]


def stats_json(stats: Stats) -> str:
    """stats.json: `Stats.as_dict()` as indented UTF-8 JSON."""
    return json.dumps(stats.as_dict(), indent=2, ensure_ascii=False, allow_nan=False) + "\n"


def summary_csv(results: Results) -> str:
    """summary.csv: shares in percent (`_pct`), floats with at most 4 decimals."""
    return export.csv_text(export.summary_table(results.per_participant))


def output_names(figures: bool = True, spss: bool = False) -> list[str]:
    """Every file `write` may put into its folder."""
    names = [export.SUMMARY, export.TRIALS, export.DATAPACKAGE, "stats.json", "report.md"]
    return names + (list(FIGURES) if figures else []) + ([export.SAV] if spss else [])


def write(
    results: Results,
    out: Path,
    figures: bool = True,
    spss: bool = False,
    notes: list[str] | None = None,
    with_pratt: bool = False,
) -> list[Path]:
    """Write summary.csv, trials.csv, datapackage.json (describing both), stats.json,
    report.md (with `with_pratt`, its tests under Pratt's zero method too), the PNGs (with
    `figures`) and trials.sav (with `spss`) into `out`; what the reader should know about them
    (a label SPSS could not hold whole) goes to `notes`."""
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    drawn: list[str] = []
    if figures:
        outfolder.quiet_matplotlib()
        from opto_cli.analysis import figures as fig  # matplotlib loads only when drawing

        for path in fig.draw_all(results, out, notes):
            written.append(path)
            drawn.append(path.name)
    tables = {
        export.SUMMARY: export.summary_table(results.per_participant),
        export.TRIALS: results.trials,
    }
    for name, text in (
        *((n, export.csv_text(t)) for n, t in tables.items()),
        (export.DATAPACKAGE, export.datapackage_json(tables, results.parameters)),
        ("stats.json", stats_json(results.stats)),
        ("report.md", markdown(report_sections(results, with_pratt), drawn)),
    ):
        path = out / name
        path.write_text(text, encoding="utf-8")
        written.append(path)
    if spss:
        sav = out / export.SAV
        written.append(
            export.write_sav(results.trials, sav, results.parameters, results.order, notes)
        )
    return written
