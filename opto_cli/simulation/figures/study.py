"""`opto simulate algorithm`'s figure, study.png (`study_run.algorithm_study` writes it)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from opto_cli.simulation.figures import agg

if TYPE_CHECKING:
    from opto_cli.simulation.study_run import StudyFigure


def draw(figure: StudyFigure, path: Path) -> None:
    """Left, where tuning ends: per parameter and reading, the mean distance of the tuned value
    from the ideal with its 95% interval; right, how many comparisons tuning takes per
    participant (a box per reading), with a second axis in minutes."""
    agg()
    import matplotlib.pyplot as plt

    readings, params = figure.readings, figure.parameters
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.5))
    width = 0.8 / max(len(readings), 1)
    for k, reading in enumerate(readings):
        xs = [i + (k - (len(readings) - 1) / 2) * width for i in range(len(params))]
        left.bar(xs, figure.means[k], width, yerr=figure.halves[k], capsize=3, label=reading)
    left.set_xticks(range(len(params)), params)
    left.set_ylabel("distance of the tuned value from the ideal (steps)")
    left.set_title("Where tuning ends: mean and 95% interval of the mean")
    left.legend(loc="upper left", fontsize="small")
    right.boxplot(figure.totals, showmeans=True)
    right.set_xticks(range(1, len(readings) + 1), readings)
    right.set_ylabel("comparisons per participant, all parameters")
    right.set_title("How many comparisons tuning takes (box: quartiles; triangle: mean)")
    seconds = figure.seconds_per_comparison
    minutes = right.secondary_yaxis(
        "right", functions=(lambda c: c * seconds / 60, lambda m: m * 60 / seconds)
    )
    minutes.set_ylabel(f"minutes at {seconds:g} s a comparison")
    fig.suptitle(figure.title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
