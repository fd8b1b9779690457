"""The figures, drawn from `results.Results` (what they show is prepared in `plotdata`).

Matplotlib's object API with the Agg canvas: no pyplot state and no display, so figures draw
the same headless, in tests and in CI. Every figure is drawn inside `rc_context(STYLE)`, one
small style for all of them; every axis label has its unit and every title its n.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib import rc_context
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator, PercentFormatter
from matplotlib.typing import RcKeyType

from opto_cli.analysis import fluency, plotdata
from opto_cli.analysis.inferential import METHOD_TEXT, Wilcoxon
from opto_cli.analysis.report import figure_name
from opto_cli.analysis.results import Results
from opto_cli.errors import OptoError
from opto_cli.protocol import Parameter

DPI = 100
BAR = "#4C72B0"
LINE = "#999999"
MEAN = "#C44E52"
LIMIT = "#555555"
STYLE: dict[RcKeyType, Any] = {
    "font.size": 9,
    "axes.titlesize": 9,
    "axes.labelsize": 9,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "legend.fontsize": 8,
    "legend.frameon": False,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": True,
    "axes.grid.axis": "y",
    "axes.axisbelow": True,
    "grid.color": "#E5E5E5",
    "grid.linewidth": 0.6,
    "lines.linewidth": 1.0,
    "figure.dpi": DPI,
    "savefig.dpi": DPI,
    "figure.autolayout": False,
    "figure.constrained_layout.use": False,
}
"""The one style of every figure (matplotlib rcParams)."""


@contextmanager
def _styled() -> Iterator[None]:
    with rc_context(STYLE):
        yield


def _save(fig: Figure, path: Path, obj: str | None = None) -> Path:
    """The figure as a PNG, drawn once: its constrained layout is computed here and the engine
    then removed (with one set, `savefig` draws the whole figure without output first). `obj`:
    the object whose blocks alone it shows (a study with objects), named in its title."""
    if obj is not None:
        if fig.get_suptitle():
            fig.suptitle(f"{fig.get_suptitle()}: object {obj}")
        else:
            ax = fig.axes[0]
            ax.set_title(f"{ax.get_title()}: object {obj}")
    FigureCanvasAgg(fig)
    engine = fig.get_layout_engine()
    if engine is not None:
        engine.execute(fig)
        fig.set_layout_engine(None)  # no engine: STYLE turns the rc layouts off
    fig.savefig(path, dpi=DPI, metadata={"Software": None})
    return path


def _range_marks(ax: Axes, p: Parameter, *, vertical: bool) -> None:
    """The range's limits (dotted) and its midpoint (dashed), across the axes."""
    line = ax.axvline if vertical else ax.axhline
    for limit in (p.minimum, p.maximum):
        line(float(limit), color=LIMIT, linestyle=":", linewidth=0.9, zorder=1)
    line(float(p.midpoint), color=MEAN, linestyle="--", linewidth=1.0, zorder=1)


RANGE_LEGEND = [
    Line2D([], [], color=LIMIT, linestyle=":", linewidth=0.9, label="range limits (min, max)"),
    Line2D([], [], color=MEAN, linestyle="--", linewidth=1.0, label="range midpoint"),
]


def tuned_histograms(results: Results, path: Path) -> Path:
    """One panel per parameter: how many participants tuned it to each value (Fig. 2).

    One bar per grid value (min, min + step, … max) and one per off-grid value someone tuned
    (the midpoint, say), all as wide, each at its value (`plotdata.tuned_counts`)."""
    order = results.order
    with _styled():
        fig = Figure(figsize=(2.6 * len(order), 3.2), layout="constrained")
        axes = fig.subplots(1, len(order), squeeze=False, sharey=True)[0]
        for ax, name in zip(axes, order, strict=True):
            p = results.parameters[name]
            counts = plotdata.tuned_counts(results.tuned, p)
            x = counts["value"].to_numpy(dtype=float)
            gaps = np.diff(x)
            width = 0.8 * min(float(p.step), float(gaps.min()) if len(gaps) else float(p.step))
            colours = [BAR if g else "#DD8452" for g in counts["on_grid"]]
            ax.bar(x, counts["participants"], width=width, color=colours, zorder=2)
            _range_marks(ax, p, vertical=True)
            n = int(counts["participants"].sum())
            ax.set_title(f"{p.label} ({name}), n = {n}")
            ax.set_xlabel(f"tuned {name} ({p.unit})")
            pad = float(p.step) / 2
            ax.set_xlim(float(p.minimum) - pad, float(p.maximum) + pad)
            ax.yaxis.set_major_locator(MaxNLocator(integer=True))
            ax.tick_params(axis="y", labelleft=True)
        axes[0].set_ylabel("participants (count)")
        fig.legend(
            handles=[
                Patch(color=BAR, label="grid value (min + k·step, or max)"),
                Patch(color="#DD8452", label="off-grid value (e.g. the midpoint)"),
                *RANGE_LEGEND,
            ],
            loc="outside lower center",
            ncols=4,
        )
        fig.suptitle("Tuned value of each parameter: participants per value")
        return _save(fig, path, results.object)


def tuning_paths(results: Results, path: Path, participant: str | None = None) -> Path:
    """Per parameter, the value chosen at each comparison.

    All participants: one thin line each through their chosen values, the values shown as
    small open circles. One `participant`: both values shown at each comparison joined by a
    grey bar, the chosen one filled. A no-preference answer (0) chose neither: the line skips
    it and an × between the two values marks it. Raises OptoError for a participant without
    choices."""
    paths = plotdata.tuning_paths(results.trials, results.order, results.groups)
    if participant is not None:
        paths = paths[paths["participant"] == participant]
        if paths.empty:
            raise OptoError(f"{participant} has no tuning choices to draw")
    order = results.order
    with _styled():
        fig = Figure(figsize=(2.6 * len(order), 3.2), layout="constrained")
        axes = fig.subplots(1, len(order), squeeze=False)[0]
        for ax, name in zip(axes, order, strict=True):
            p = results.parameters[name]
            rows = paths[paths["parameter"] == name]
            _range_marks(ax, p, vertical=False)
            if participant is None:
                _all_paths(ax, rows)
                ax.set_title(f"{p.label} ({name}), n = {rows['participant'].nunique()}")
            else:
                _one_path(ax, rows)
                ax.set_title(f"{p.label} ({name}): {len(rows)} comparisons")
            ax.set_xlabel("comparison (number)")
            ax.set_ylabel(f"{name} ({p.unit})")
            pad = float(p.step) / 2
            ax.set_ylim(float(p.minimum) - pad, float(p.maximum) + pad)
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            _no_preference(ax, rows, small=participant is None)
        shown = Line2D([], [], linestyle="", marker="o", markerfacecolor="white", color=LINE)
        chosen = Line2D([], [], color=BAR, marker="o", markersize=4)
        handles = [*RANGE_LEGEND, shown, chosen]
        labels = ["range limits (min, max)", "range midpoint", "value shown", "value chosen"]
        if (paths["choice"] == 0).any():
            handles.append(Line2D([], [], linestyle="", marker="x", color=MEAN))
            labels.append("no preference (0)")
        who = "participants" if participant is None else participant
        fig.legend(handles=handles, labels=labels, loc="outside lower center", ncols=len(labels))
        title = "Tuning path: the value chosen at each comparison"
        if participant is None:
            title += f" (each line one of {paths['participant'].nunique()} {who})"
        else:
            title += f" by {participant}, with the other value shown"
        fig.suptitle(title)
        return _save(fig, path, results.object)


def _all_paths(ax: Axes, rows: pd.DataFrame) -> None:
    shown = np.r_[rows["option_1"].to_numpy(dtype=float), rows["option_2"].to_numpy(dtype=float)]
    at = np.r_[rows["comparison"].to_numpy(dtype=float), rows["comparison"].to_numpy(dtype=float)]
    ax.scatter(at, shown, s=10, facecolors="white", edgecolors=LINE, linewidths=0.6, zorder=2)
    lines = [
        np.column_stack([g["comparison"].to_numpy(dtype=float), g["chosen"].to_numpy(dtype=float)])
        for _, g in rows.groupby(["participant", "session"], sort=False)
    ]
    ax.add_collection(LineCollection(lines, colors=BAR, linewidths=0.7, alpha=0.35, zorder=3))
    ax.scatter(rows["comparison"], rows["chosen"], s=5, color=BAR, alpha=0.5, zorder=4)
    if len(rows):
        ax.set_xlim(0.5, float(rows["comparison"].max()) + 0.5)


def _no_preference(ax: Axes, rows: pd.DataFrame, small: bool) -> None:
    """An × halfway between the two values of each comparison answered 0 (no preference)."""
    zero = rows[rows["choice"] == 0]
    if zero.empty:
        return
    middle = (zero["option_1"].to_numpy(dtype=float) + zero["option_2"].to_numpy(dtype=float)) / 2
    ax.scatter(
        zero["comparison"].to_numpy(dtype=float),
        middle,
        marker="x",
        s=10 if small else 30,
        color=MEAN,
        alpha=0.5 if small else 1.0,
        zorder=5,
    )


def _one_path(ax: Axes, rows: pd.DataFrame) -> None:
    c = rows["comparison"].to_numpy(dtype=float)
    o1, o2 = rows["option_1"].to_numpy(dtype=float), rows["option_2"].to_numpy(dtype=float)
    ax.vlines(c, np.minimum(o1, o2), np.maximum(o1, o2), color=LINE, linewidth=2.5, alpha=0.5)
    ax.scatter(np.r_[c, c], np.r_[o1, o2], s=28, facecolors="white", edgecolors=LINE, zorder=3)
    ax.plot(c, rows["chosen"], color=BAR, marker="o", markersize=5, linewidth=1.2, zorder=4)
    if len(rows):
        ax.set_xlim(0.5, float(c.max()) + 0.5)


def evaluation_shares(results: Results, path: Path) -> Path:
    """Per moved parameter, the share of evaluation trials in which participants named their
    own handover, with its 95% interval over people (Wilson at the trials' effective sample
    size: one person's trials are not independent), the chance level, and n per bar."""
    shares = plotdata.evaluation_shares(results.stats.evaluation.per_parameter)
    with _styled():
        fig = Figure(figsize=(1.6 * max(len(shares), 2) + 1.6, 3.4), layout="constrained")
        ax = fig.subplots()
        x = np.arange(len(shares), dtype=float)
        share = shares["share"].to_numpy(dtype=float) * 100
        low = shares["low"].to_numpy(dtype=float) * 100
        high = shares["high"].to_numpy(dtype=float) * 100
        ax.bar(x, share, width=0.6, color=BAR, zorder=2, label="share named own")
        ax.errorbar(
            x,
            share,
            yerr=np.vstack([share - low, high - share]),
            fmt="none",
            ecolor="black",
            elinewidth=1,
            capsize=4,
            zorder=3,
            label="95% interval over people",
        )
        ax.axhline(50, color=MEAN, linestyle="--", linewidth=1, zorder=1, label="chance (50%)")
        for xi, hi, r in zip(
            x, np.where(np.isfinite(high), high, share), shares.itertuples(), strict=True
        ):
            ax.annotate(
                f"{r.correct}/{r.trials}",
                (xi, hi),
                xytext=(0, 3),
                textcoords="offset points",
                ha="center",
                fontsize=8,
            )
        labels = [
            f"{results.parameters[str(r.parameter)].label} ({r.parameter})\n"
            f"{r.trials} trials, {r.participants} people"
            for r in shares.itertuples()
        ]
        ax.set_xticks(x, labels)
        ax.set_xlim(-0.6, max(len(shares), 2) - 0.4)
        ax.set_ylim(0, 108)
        ax.yaxis.set_major_formatter(PercentFormatter(decimals=0))
        ax.set_ylabel("own handover named (% of trials)")
        ax.set_xlabel("parameter moved in the other handover")
        ax.legend(loc="upper center", ncols=3, bbox_to_anchor=(0.5, -0.32))
        n = int(shares["trials"].sum())
        people = results.stats.evaluation.score.share.n
        ax.set_title(f"Evaluation: naming one's own handover ({n} trials, {people} participants)")
        return _save(fig, path, results.object)


def _p_text(test: Wilcoxon) -> str:
    """The paired test's p as the report gives it (or why there is none)."""
    if test.p is None:
        return f"too few (n′ = {test.n_used})" if test.too_few else (test.note or "no test")
    method = METHOD_TEXT.get(test.p_method or "", "")
    return ("p < 0.0001" if test.p < 0.0001 else f"p = {test.p:.4f}") + f", {method}"


def _nice_top(value: float) -> float:
    """A round upper limit above `value` (percent)."""
    if not np.isfinite(value) or value <= 0:
        return 10.0
    step = 5.0 if value <= 30 else 10.0
    return float(min(100.0, step * np.ceil(value * 1.08 / step)))


def fluency_pairs(results: Results, path: Path) -> Path:
    """Each metric before and after tuning, in % of task time: a line per participant, the
    mean in colour, and the paired Wilcoxon test's p in the panel. Before and after share
    one y axis per metric, from 0 (no cut-off axis)."""
    flu = results.fluency
    with _styled():
        fig = Figure(figsize=(10, 3.2), layout="constrained")
        axes = fig.subplots(1, len(fluency.METRICS), squeeze=False)[0]
        for ax, metric in zip(axes, fluency.METRICS, strict=True):
            before = flu[f"{metric}_before"].to_numpy(dtype=float) * 100
            after = flu[f"{metric}_after"].to_numpy(dtype=float) * 100
            keep = ~(np.isnan(before) | np.isnan(after))
            b, a = before[keep], after[keep]
            segments = [((0.0, float(y0)), (1.0, float(y1))) for y0, y1 in zip(b, a, strict=True)]
            ax.add_collection(LineCollection(segments, colors=LINE, linewidths=0.7, alpha=0.7))
            ax.scatter(np.r_[np.zeros(len(b)), np.ones(len(a))], np.r_[b, a], s=4, color=LINE)
            if keep.any():
                ax.plot(
                    [0, 1],
                    [b.mean(), a.mean()],
                    color=MEAN,
                    linewidth=2.2,
                    marker="o",
                    label="mean",
                )
            ax.set_xticks([0, 1], ["before tuning", "after tuning"])
            ax.set_xlim(-0.3, 1.3)
            ax.set_ylim(0, _nice_top(float(np.r_[b, a].max()) if keep.any() else 0.0))
            ax.yaxis.set_major_locator(MaxNLocator(nbins=6, steps=[1, 2, 5, 10], integer=True))
            ax.yaxis.set_major_formatter(PercentFormatter(decimals=0))
            test = results.stats.fluency[metric].test
            ax.set_title(f"{fluency.LABELS[metric]} (n = {int(keep.sum())})\n{_p_text(test)}")
            ax.set_ylabel(f"{fluency.LABELS[metric]} (% of task time)")
        fig.legend(
            handles=[
                Line2D([], [], color=LINE, linewidth=0.7, label="one participant"),
                Line2D([], [], color=MEAN, linewidth=2.2, marker="o", label="mean"),
            ],
            loc="outside lower center",
            ncols=2,
        )
        fig.suptitle("Fluency in the practice blocks before and after tuning (paired Wilcoxon)")
        return _save(fig, path, results.object)


def comparisons_box(results: Results, path: Path) -> Path:
    """Comparisons per parameter: a box per parameter with every participant as a dot."""
    order = results.order
    comp = results.comparisons
    with _styled():
        fig = Figure(figsize=(1.3 * len(order) + 1.5, 3.0), layout="constrained")
        ax = fig.subplots()
        data = [
            comp.loc[comp["parameter"] == n, "comparisons"].to_numpy(dtype=float) for n in order
        ]
        positions = list(range(1, len(order) + 1))
        nonempty = [(pos, d) for pos, d in zip(positions, data, strict=True) if len(d)]
        if nonempty:
            ax.boxplot(
                [d for _, d in nonempty],
                positions=[pos for pos, _ in nonempty],
                widths=0.5,
                showfliers=False,
            )
        for pos, d in zip(positions, data, strict=True):
            # Dots side by side where values repeat, so every participant shows.
            values, counts = np.unique(d, return_counts=True)
            for v, c in zip(values, counts, strict=True):
                xs = pos + (np.arange(c) - (c - 1) / 2) * min(0.05, 0.6 / c)
                ax.scatter(xs, np.full(c, v), s=8, color=BAR, zorder=3)
        labels = [
            f"{results.parameters[n].label} ({n})\nn = {len(d)}"
            for n, d in zip(order, data, strict=True)
        ]
        ax.set_xticks(positions, labels)
        ax.set_ylabel("comparisons (effective choices)")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_title("Comparisons to tune each parameter, per participant")
        return _save(fig, path, results.object)


def draw_all(results: Results, out: Path, notes: list[str] | None = None) -> list[Path]:
    """Every figure into `out`; returns the paths written (what matplotlib warned of while
    drawing goes to `notes`, see `warnings_as_notes`)."""
    with warnings_as_notes([] if notes is None else notes):
        if results.objects:  # one set per object, never the objects pooled
            return [p for one in results.objects.values() for p in _draw(one, out)]
        return _draw(results, out)


def _draw(results: Results, out: Path) -> list[Path]:
    def at(name: str) -> Path:
        return out / figure_name(name, results.object)

    return [
        tuned_histograms(results, at("tuned_values.png")),
        tuning_paths(results, at("tuning_paths.png")),
        evaluation_shares(results, at("evaluation.png")),
        fluency_pairs(results, at("fluency.png")),
        comparisons_box(results, at("comparisons.png")),
    ]


_GLYPH = re.compile(r"Glyph (\d+) .*missing from (?:current )?font(?:\(s\))? (.+?)\.?$")


@contextmanager
def warnings_as_notes(notes: list[str]) -> Iterator[None]:
    """matplotlib's warnings while drawing (a glyph its font lacks, from a CJK label; a layout
    that does not fit, from a long one) as one plain line each in `notes`, never as Python
    warnings with source paths on the screen."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield
    missing: dict[str, None] = {}
    fonts: dict[str, None] = {}
    said: dict[str, None] = {}
    for w in caught:
        text = str(w.message)
        glyph = _GLYPH.match(text)
        if glyph:
            missing[chr(int(glyph.group(1)))] = None
            fonts[glyph.group(2)] = None
        else:
            said[" ".join(text.split())] = None
    if missing:
        shown = "".join(list(missing)[:10]) + ("…" if len(missing) > 10 else "")
        notes.append(
            f"figures: {len(missing)} characters of the labels ({shown}) are not in the "
            f"figure font ({', '.join(fonts)}): they show as empty boxes"
        )
    notes.extend(f"figures: {text}" for text in said)
