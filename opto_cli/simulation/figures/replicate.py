"""`opto simulate replicate`'s figure, replication.png (`replicate.run` writes it)."""

from __future__ import annotations

import math
import statistics
from pathlib import Path
from typing import TYPE_CHECKING

from opto_cli.simulation.figures import agg

if TYPE_CHECKING:
    from opto_cli.simulation.replicate import Figure


def draw(figure: Figure, path: Path) -> None:
    """Each figure in units of its judgement's band (−1 to 1: within 2 SE of the paper's, inside
    its per-person range or SD band), each cohort a dot, the mean with its 95% interval over
    cohorts; the p values of the tests on a log scale against the paper's α or bound."""
    agg()
    import matplotlib.pyplot as plt

    rows, sig = figure.rows, figure.significance
    fig, (left, right) = plt.subplots(
        1, 2, figsize=(13, 0.32 * len(rows) + 2), gridspec_kw={"width_ratios": [3, 2]}
    )
    left.axvspan(-1, 1, color="#dddddd", label="paper: ± 2 SE, per-person range or SD band")
    for i, (_, values) in enumerate(rows):
        if not values:
            continue
        left.plot(values, [i] * len(values), "o", color="#4477aa", alpha=0.5, ms=4)
        mean = statistics.fmean(values)
        half = 1.96 * statistics.stdev(values) / math.sqrt(len(values)) if len(values) > 1 else 0
        left.errorbar([mean], [i], xerr=[[half], [half]], fmt="D", color="#cc3311", capsize=3)
    left.set_yticks(range(len(rows)), [r[0] for r in rows])
    left.invert_yaxis()
    left.set_xlabel("(simulated − paper) / half-band (2 SE, range or SD band)")
    left.set_title("Values and spreads: dots cohorts, diamond mean ± 95% interval")
    left.legend(loc="lower right", fontsize="small")
    for i, (_, ps, alpha) in enumerate(sig):
        right.plot(ps, [i] * len(ps), "o", color="#4477aa", alpha=0.5, ms=4)
        right.plot([alpha], [i], "|", color="#cc3311", ms=14, mew=2)
    right.set_xscale("log")
    right.set_yticks(range(len(sig)), [name for name, _, _ in sig])
    right.invert_yaxis()
    right.set_xlabel("p per cohort (red bar: the paper's α; C-ACT: its bound)")
    right.set_title("Tests")
    fig.suptitle(figure.title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
