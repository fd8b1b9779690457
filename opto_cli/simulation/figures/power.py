"""`opto simulate power`'s figure: power against N per effect (`power.run` writes it)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from opto_cli.simulation.figures import agg


def curves(report: Mapping[str, Any]) -> list[tuple[str, list[Mapping[str, float]]]]:
    """(label, the rows by N) of each curve to draw: effects whose power and bands are the same
    at every N share one curve, labelled with all their names (drawn apart, the last one drawn
    hid the others: 4 of 7 effects at power 1 showed as one line)."""
    sizes = report["sizes"]
    grouped: dict[tuple[tuple[float, float, float], ...], list[str]] = {}
    rows_of: dict[tuple[tuple[float, float, float], ...], list[Mapping[str, float]]] = {}
    for e in report["effects"].values():
        rows = [e["sizes"][str(n)] for n in sizes]
        key = tuple((r["power"], r["low"], r["high"]) for r in rows)
        grouped.setdefault(key, []).append(e["label"])
        rows_of[key] = rows
    return [(", ".join(labels), rows_of[key]) for key, labels in grouped.items()]


def draw(report: Mapping[str, Any], target_power: float, path: Path) -> None:
    """Power against N per effect, Wilson 95% bands, the `target_power` line and the paper's
    N, from power.json's content."""
    agg()
    import matplotlib.pyplot as plt

    sizes = report["sizes"]
    fig, ax = plt.subplots(figsize=(8, 5))
    markers = "osD^vP*X<>"
    for k, (label, rows) in enumerate(curves(report)):
        power = [r["power"] for r in rows]
        (line,) = ax.plot(sizes, power, "-", marker=markers[k % len(markers)], label=label)
        ax.fill_between(
            sizes,
            [r["low"] for r in rows],
            [r["high"] for r in rows],
            color=line.get_color(),
            alpha=0.12,
        )
    ax.axhline(target_power, color="black", linestyle="--", linewidth=1, label="80% power")
    ax.axvline(report["paper_n"], color="grey", linestyle=":", linewidth=1.5, label="paper's N")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("participants per cohort (N)")
    ax.set_ylabel(f"share of cohorts with p < {report['alpha']:g}, paper's direction")
    seeds = report["seeds"]
    ax.set_title(
        f"Power under the simulated participant: {report['cohorts']} cohorts per N, "
        f"seeds {seeds[0]}–{seeds[-1]}, reading {report['reading']}",
        fontsize="medium",
    )
    ax.legend(fontsize="small", loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
