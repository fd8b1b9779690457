"""`opto simulate power`: how many participants each effect the paper tests needs
(`power.run`, which writes power.json, .md and .png)."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Annotated, Any

import typer
from rich import box
from rich.table import Table

from opto_cli.commands.common import ProtocolOption, console, user_errors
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

    For each size N and effect (each tuned value against its mid value, H-IDLE up and F-DEL
    down after tuning, the evaluation score above chance), the share of K simulated cohorts
    on the simulated Sawyer whose test gives p < alpha in the paper's direction, with its
    Wilson 95% interval. Cohorts are nested: cohort k (seed S + k - 1) runs the largest N, and
    its first n people are its cohort of size n. Writes OUT/power.json, OUT/power.md and
    OUT/power.png; OUT/cohort_k are ordinary data folders. A rerun resumes, or refuses a folder
    of another seed, protocol, participant model or pull before anything runs.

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
    console.print(power_table(report))
    if report.get("not_applicable"):
        console.print("Not applicable to this protocol: " + "; ".join(report["not_applicable"]))
    console.print(f"Wrote {out / 'power.json'}, power.md and power.png")


def power_table(report: dict[str, Any]) -> Table:
    """Each effect's power at each size, and the size that reaches 80%."""
    from opto_cli.simulation import power

    sizes = report["sizes"]
    seeds = report["seeds"]
    view = Table(
        box=box.SIMPLE_HEAD,
        title=f"Power at α = {report['alpha']:g}: {plural(report['cohorts'], 'cohort')} per "
        f"size, seeds {seeds[0]}–{seeds[-1]}, reading {report['reading']}",
        caption="share of cohorts with p < α in the paper's direction (Wilson 95% interval)",
    )
    view.add_column("effect", no_wrap=True)
    for n in sizes:
        view.add_column(f"N = {n}", justify="right", no_wrap=True)
    view.add_column("N for 80%", justify="right", no_wrap=True)
    for e in report["effects"].values():
        cells = [power.cell(e["sizes"][str(n)], "\n") for n in sizes]
        view.add_row(e["label"], *cells, power.needs_text(e, sizes))
    return view
