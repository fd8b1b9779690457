"""`opto simulate replicate`: K simulated cohorts scored against the paper's Results
(`replicate.run`, which writes replication.json, .md and .png)."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Annotated, Any

import typer
from rich import box
from rich.console import Group
from rich.table import Table

from opto_cli.commands.common import ProtocolOption, as_text, console, styled, user_errors
from opto_cli.commands.simulate.shared import (
    AddressOption,
    EngineChoice,
    EngineOption,
    PullChoice,
    PullOption,
    SeedOption,
    WorkersOption,
    engine,
)
from opto_cli.limits import MAX_COHORT, MAX_COHORTS
from opto_cli.protocol import load_protocol


def replicate_command(
    participants: Annotated[
        int,
        typer.Option(
            "--participants",
            "-n",
            min=1,
            max=MAX_COHORT,
            help=f"Participants per cohort (at most {MAX_COHORT:,}).",
        ),
    ] = 30,
    cohorts: Annotated[
        int,
        typer.Option(
            "--cohorts", "-k", min=1, max=MAX_COHORTS, help=f"Cohorts (at most {MAX_COHORTS:,})."
        ),
    ] = 5,
    seed: SeedOption = 1,
    workers: WorkersOption = None,
    engine_choice: EngineOption = EngineChoice.process,
    address: AddressOption = None,
    out: Annotated[
        Path, typer.Option("--out", help="Folder for the cohorts and the report.")
    ] = Path("replication"),
    pull: PullOption = PullChoice.stepped,
    protocol_file: ProtocolOption = None,
) -> None:
    """K simulated cohorts on the simulated Sawyer, scored against the paper's Results.

    Cohort k (seed S + k - 1) is an ordinary data folder OUT/cohort_k; every figure comes from
    the analysis (opto analyze's own measures). Writes OUT/replication.json (per target: paper,
    mean, sd, within, its rule, whether reproduced and why not), OUT/replication.md and
    OUT/replication.png. Rerunning skips the sessions
    already complete; a rerun with another seed, protocol, participant model or pull, or
    fewer participants than a cohort folder holds, is refused before anything runs.

    Example: opto simulate replicate --participants 30 --cohorts 5 --seed 1 --out replication
    """
    from opto_cli.simulation import replicate

    chosen = engine(engine_choice, workers or max(1, os.cpu_count() or 1), address)
    with user_errors():
        protocol = load_protocol(protocol_file)
        start = time.perf_counter()

        def done(k: int, folder: Path) -> None:
            console.print(
                f"cohort {k + 1}/{cohorts} ({folder}): {time.perf_counter() - start:.0f} s"
            )

        report = replicate.run(protocol, out, participants, cohorts, seed, chosen, done, pull.value)
    console.print(replication_tables(report, cohorts, participants, seed))
    console.print(f"Wrote {out / 'replication.json'}, replication.md and replication.png")


def replication_tables(report: dict[str, Any], cohorts: int, participants: int, seed: int) -> Group:
    """The report's targets, then its spreads as two tables (SDs, then ranges), so that each
    fits 80 columns with its cells whole; then what cannot be reached at this n."""
    from opto_cli.simulation import replicate

    view = Table(
        box=box.SIMPLE_HEAD,
        title=f"{cohorts} cohorts of {participants}, seeds from {seed}, "
        f"reading {report['reading']}{replicate.pulls(report)}",
        caption=f"{replicate.SPREAD_OVER_COHORTS} {replicate.WITHIN}",
        caption_justify="left",
    )
    view.add_column("target", no_wrap=True)
    view.add_column("paper")
    for col in ("mean", "sd or largest p", "within"):
        view.add_column(col, justify="right")
    for name, row in report["targets"].items():
        mean, sd = replicate.cell(replicate.BY_NAME[name], row)
        view.add_row(name, row["paper"], mean, sd, f"{row['within']:.0%}")
    sds = Table(
        box=box.SIMPLE_HEAD,
        title="Spreads within a cohort: SDs (band: the paper's SD ± its standard error, n = 30)",
    )
    ranges = Table(
        box=box.SIMPLE_HEAD,
        title="Spreads within a cohort: ranges",
        caption=replicate.SPREADS_NOTE,
        caption_justify="left",
    )
    for table, cols in (
        (sds, ("figure", "paper SD (band)", "cohort SD (min–max)", "SD within")),
        (ranges, ("figure", "paper range", "cohort ranges", "range inside")),
    ):
        for col in cols:
            table.add_column(col, justify="left" if col == "figure" else "right", no_wrap=True)
    for name, row in report["spreads"].items():
        cells = replicate.spread_cells(name, row)
        sds.add_row(*cells[:4])
        ranges.add_row(name, *cells[4:])
    parts: list[Any] = [view, sds, ranges]
    sentence = replicate.unreachable_sentence(report)
    if sentence:
        parts.append(styled("[yellow]{}[/]", sentence))
    needs = [
        f"  {n}: {r['paper_requires']}."
        for n, r in report["spreads"].items()
        if "paper_requires" in r
    ]
    if needs:
        parts.append("What the paper's own figures require of 30 whole numbers:")
        parts.append(as_text("\n".join(needs)))
    verdict = replicate.verdict_lines(report["targets"], report, report["spreads"], "  ")
    parts.append(as_text("\n".join(verdict)))
    return Group(*parts)
