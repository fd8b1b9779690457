"""The figures, drawn from `results.Results` (nothing is computed here).

Matplotlib's object API with the Agg canvas: no pyplot state and no display, so figures draw
the same headless, in tests and in CI.
"""

from __future__ import annotations

from decimal import Decimal
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from opto_cli import fluency
from opto_cli.analysis.inferential import METHOD_TEXT, Wilcoxon
from opto_cli.analysis.results import Results

DPI = 100
BAR = "#4C72B0"
LINE = "#999999"
MEAN = "#C44E52"


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=DPI, metadata={"Software": None})
    return path


def tuned_histograms(results: Results, path: Path) -> Path:
    """One histogram per parameter: how many participants tuned it to each value (Fig. 2)."""
    order = results.order
    fig = Figure(figsize=(2.6 * len(order), 2.8), layout="constrained")
    axes = fig.subplots(1, len(order), squeeze=False)[0]
    for ax, name in zip(axes, order, strict=True):
        p = results.parameters[name]
        texts = results.tuned.loc[results.tuned["parameter"] == name, "value_text"]
        counts: dict[Decimal, int] = {v: 0 for v in p.grid()}
        for t in texts:
            counts[Decimal(t)] = counts.get(Decimal(t), 0) + 1
        values = sorted(counts)
        # Off-grid values (a midpoint, the range's end) sit close to grid values: each bar is
        # as wide as the gaps to its neighbours allow.
        x = np.array([float(v) for v in values])
        gaps = np.diff(x)
        room = np.minimum(np.append(gaps, np.inf), np.insert(gaps, 0, np.inf))
        ax.bar(
            x, [counts[v] for v in values], width=np.minimum(room, float(p.step)) * 0.8, color=BAR
        )
        ax.axvline(float(p.midpoint), color=MEAN, linestyle="--", linewidth=1, label="midpoint")
        ax.set_title(f"{p.label} (n = {len(texts)})", fontsize=10)
        ax.set_xlabel(f"{name} ({p.unit})", fontsize=9)
        ax.set_xlim(float(p.minimum - p.step), float(p.maximum + p.step))
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.tick_params(labelsize=8)
    axes[0].set_ylabel("participants", fontsize=9)
    axes[0].legend(fontsize=7, frameon=False, loc="upper left")
    return _save(fig, path)


def _p_text(test: Wilcoxon) -> str:
    """The paired test's p as the report gives it (or why there is none)."""
    if test.p is None:
        return f"too few (n′ = {test.n_used})" if test.too_few else (test.note or "no test")
    method = METHOD_TEXT.get(test.p_method or "", "")
    return ("p < 0.0001" if test.p < 0.0001 else f"p = {test.p:.4f}") + f", {method}"


def fluency_pairs(results: Results, path: Path) -> Path:
    """Each metric before and after tuning, in % of task time: a line per participant, the
    mean in colour, and the paired Wilcoxon test's p in the panel."""
    fig = Figure(figsize=(10, 3.0), layout="constrained")
    axes = fig.subplots(1, len(fluency.METRICS), squeeze=False)[0]
    flu = results.fluency
    for ax, metric in zip(axes, fluency.METRICS, strict=True):
        before = flu[f"{metric}_before"].to_numpy(dtype=float) * 100
        after = flu[f"{metric}_after"].to_numpy(dtype=float) * 100
        keep = ~(np.isnan(before) | np.isnan(after))
        b, a = before[keep], after[keep]
        segments = [((0.0, float(y0)), (1.0, float(y1))) for y0, y1 in zip(b, a, strict=True)]
        ax.add_collection(LineCollection(segments, colors=LINE, linewidths=0.8, alpha=0.7))
        ax.scatter(np.r_[np.zeros(len(b)), np.ones(len(a))], np.r_[b, a], s=4, color=LINE)
        if keep.any():
            ax.plot(
                [0, 1],
                [before[keep].mean(), after[keep].mean()],
                color=MEAN,
                linewidth=2.2,
                marker="o",
                label="mean",
            )
        ax.set_xticks([0, 1], ["before", "after"])
        ax.set_xlim(-0.3, 1.3)
        test = results.stats.fluency[metric].test
        title = f"{fluency.LABELS[metric]} (n = {int(keep.sum())})\n{_p_text(test)}"
        ax.set_title(title, fontsize=9)
        ax.set_ylabel(f"{fluency.LABELS[metric]} (% of task time)", fontsize=9)
        ax.tick_params(labelsize=8)
    if axes[0].get_legend_handles_labels()[1]:
        axes[0].legend(fontsize=7, frameon=False)
    return _save(fig, path)


def comparisons_box(results: Results, path: Path) -> Path:
    """Comparisons per parameter: a box per parameter with every participant as a dot."""
    order = results.order
    comp = results.comparisons
    fig = Figure(figsize=(1.3 * len(order) + 1.5, 3.0), layout="constrained")
    ax = fig.subplots()
    data = [comp.loc[comp["parameter"] == n, "comparisons"].to_numpy(dtype=float) for n in order]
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
        f"{results.parameters[n].label}\n(n = {len(d)})" for n, d in zip(order, data, strict=True)
    ]
    ax.set_xticks(positions, labels, fontsize=8)
    ax.set_ylabel("comparisons", fontsize=9)
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    return _save(fig, path)


def draw_all(results: Results, out: Path) -> list[Path]:
    """Every figure into `out`; returns the paths written."""
    return [
        tuned_histograms(results, out / "tuned_values.png"),
        fluency_pairs(results, out / "fluency.png"),
        comparisons_box(results, out / "comparisons.png"),
    ]
