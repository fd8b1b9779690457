"""`opto simulate power`: how many participants each effect the paper tests needs
(`power.run`, which writes power.json, .md and .png)."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Annotated, Any

import typer
from rich import box
from rich.console import Group
from rich.table import Table

from opto_cli.commands.common import ProtocolOption, as_text, console, user_errors
from opto_cli.commands.simulate.shared import (
    AddressOption,
    EngineChoice,
    EngineOption,
    PullChoice,
    PullOption,
    SeedOption,
    WorkersOption,
    engine,
    finite,
    plural,
)
from opto_cli.errors import OptoError
from opto_cli.limits import MAX_COHORT, MAX_COHORTS
from opto_cli.protocol import load_protocol


def power_command(
    participants: Annotated[
        str,
        typer.Option(
            "--participants",
            "-n",
            help=f"Cohort sizes to try, separated by commas (each 2 to {MAX_COHORT:,}).",
        ),
    ] = "10,20,30,40",
    cohorts: Annotated[
        int,
        typer.Option(
            "--cohorts",
            "-k",
            min=1,
            max=MAX_COHORTS,
            help=f"Simulated cohorts per size (at most {MAX_COHORTS:,}).",
        ),
    ] = 10,
    seed: SeedOption = 1,
    alpha: Annotated[
        float,
        typer.Option("--alpha", min=0, max=1, callback=finite, help="Significance level."),
    ] = 0.05,
    workers: WorkersOption = None,
    engine_choice: EngineOption = EngineChoice.process,
    address: AddressOption = None,
    out: Annotated[Path, typer.Option("--out", help="Folder for the cohorts and the report.")] = (
        Path("power")
    ),
    pull: PullOption = PullChoice.extrapolated,
    protocol_file: ProtocolOption = None,
) -> None:
    """How many participants each effect the paper tests needs: power from simulated cohorts.

    For each size N and effect (each tuned value against its mid value, H-IDLE up, F-DEL and
    R-IDLE down after tuning, and the evaluation score above chance, a test the paper does not
    report), the share of K simulated cohorts on the simulated Sawyer whose test gives
    p < alpha in the paper's direction, with its Wilson 95% interval, unadjusted and with
    Holm's adjustment, the paper's tests together, and the N for 80% power interpolated with
    its Monte Carlo interval. Cohorts are nested: cohort k (seed S + k - 1) runs the largest N, and
    its first n people are its cohort of size n. Writes OUT/power.json, OUT/power.md and
    OUT/power.png; OUT/cohort_k are ordinary data folders. A rerun resumes, or refuses a folder
    of another seed, protocol, participant model or pull before anything runs.

    A protocol with objects (\\[blocks]): the effects are each parameter's difference between
    each two objects instead (opto analyze's paired signed-rank test, two-sided), counted in
    the direction of the objects' ideal_shift (none: either direction, the false-positive rate).

    Example: opto simulate power --participants 10,20,30,40 --cohorts 10 --seed 1 --out power
    """
    from opto_cli.simulation import power

    chosen = engine(engine_choice, workers or max(1, os.cpu_count() or 1), address)
    with user_errors():
        sizes = power.parse_sizes(participants)
        if not 0 < alpha < 1:
            raise OptoError(f"--alpha must lie between 0 and 1, got {alpha:g}")
        protocol = load_protocol(protocol_file)
        start = time.perf_counter()

        def done(k: int, folder: Path) -> None:
            console.print(
                f"cohort {k + 1}/{cohorts} ({folder}, {max(sizes)} people): "
                f"{time.perf_counter() - start:.0f} s"
            )

        report = power.run(protocol, out, sizes, cohorts, seed, chosen, alpha, done, pull.value)
    console.print(power_report(report))
    if report.get("not_applicable"):
        console.print("Not applicable to this protocol: " + "; ".join(report["not_applicable"]))
    console.print(f"Wrote {out / 'power.json'}, power.md and power.png")


def power_table(report: dict[str, Any], key: str = "") -> Table:
    """Each effect's power at each size, the paper's tests together, and the N that reaches
    80% (interpolated, with its interval); `key` "_holm": with Holm's adjusted p values."""
    from opto_cli.simulation import power

    sizes = report["sizes"]
    seeds = report["seeds"]
    adjusted = ", Holm-adjusted" if key else ""
    view = Table(
        box=box.SIMPLE_HEAD,
        title=f"Power at α = {report['alpha']:g}{adjusted}: {plural(report['cohorts'], 'cohort')} "
        f"per size, seeds {seeds[0]}–{seeds[-1]}, reading {report['reading']}",
        caption="share of cohorts with p < α in the paper's direction (Wilson 95% interval)",
    )
    view.add_column("effect", no_wrap=True)
    for n in sizes:
        view.add_column(f"N = {n}", justify="right", no_wrap=True)
    view.add_column("N for 80%", justify="right", no_wrap=True)
    for e in power.rows(report):
        cells = [power.cell(e["sizes"][str(n)], "\n", key) for n in sizes]
        view.add_row(e["label"], *cells, power.needed_text(e, sizes, key, "\n"))
    return view


def power_report(report: dict[str, Any]) -> Group:
    """The unadjusted table, the Holm-adjusted one, and what their figures mean."""
    from opto_cli.simulation import power

    return Group(
        power_table(report),
        power_table(report, "_holm"),
        as_text("\n".join(power.notes(report))),
    )
