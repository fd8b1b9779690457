"""`opto simulate cohort`: a cohort of simulated participants on the simulated Sawyer
(`cohort.simulate`), into a data folder that `opto analyze` reads."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from opto_cli.commands.common import ProtocolOption, console, err_console, styled, user_errors
from opto_cli.commands.simulate.shared import (
    AddressOption,
    EngineChoice,
    EngineOption,
    PullChoice,
    PullOption,
    SeedOption,
    WorkersOption,
    engine,
    plural,
    progress,
)
from opto_cli.limits import MAX_COHORT
from opto_cli.protocol import Protocol, load_protocol
from opto_cli.shell import opto_command
from opto_cli.simulation import cohort
from opto_cli.simulation.engine import Engine

COHORT_AGAIN = "then run the same command again: it goes on from the sessions already complete"
"""What follows a full disk: a rerun keeps the complete sessions."""
COHORT_PARTICIPANTS = 30
WHOLE_TABLE = 40
"""A cohort of at most this many is listed whole; a larger one by its first and last rows and
its failures (`FIRST`, `LAST`, `FAILURES`), the rows between counted by status. The first
`FAILURES` failures are also printed as they come, the rest counted."""
FIRST, LAST, FAILURES = 10, 5, 10


def cohort_command(
    participants: Annotated[
        int,
        typer.Option(
            "--participants",
            "-n",
            min=1,
            max=MAX_COHORT,
            help=f"Simulated participants (at most {MAX_COHORT:,}, a session folder each).",
        ),
    ] = COHORT_PARTICIPANTS,
    seed: SeedOption = 1,
    data: Annotated[
        Path, typer.Option("--data", help="Data folder the cohort's sessions go to.")
    ] = Path("data"),
    workers: WorkersOption = None,
    engine_choice: EngineOption = EngineChoice.process,
    address: AddressOption = None,
    protocol_file: ProtocolOption = None,
    pull: PullOption = PullChoice.stepped,
) -> None:
    """A cohort of simulated participants running the whole protocol on the simulated Sawyer.

    SIM001, SIM002, ... run in parallel processes, into a data folder that `opto analyze`
    reads. Rerunning it skips participants already complete and resumes unfinished ones (with
    --engine ray: runs them anew); a rerun whose seed, protocol or participant model differs
    from the sessions in --data is refused before anything runs. A participant that fails is
    reported without stopping the others (exit 1). With --engine ray each participant is one
    Ray task and this process writes the sessions into --data. Every pull is stepped, as
    `opto run --simulated` steps it, unless --pull extrapolated; a rerun with the other
    --pull is refused.

    Example: opto simulate cohort --participants 30 --seed 1 --data sim-data
    """
    # os.cpu_count as study.default_workers has it; study itself brings pandas along.
    chosen = engine(engine_choice, workers or max(1, os.cpu_count() or 1), address)
    with user_errors(COHORT_AGAIN):
        protocol = load_protocol(protocol_file)
    failed: list[cohort.MemberResult] = []
    start = time.perf_counter()
    with progress() as bar:
        task = bar.add_task("participants", total=participants)

        def on_start() -> None:
            nonlocal start
            console.print(_heading(protocol, participants, seed, data, chosen))
            start = time.perf_counter()
            bar.start()

        def on_result(result: cohort.MemberResult) -> None:
            bar.advance(task)
            if result.attempts > 1:
                retries = plural(result.attempts - 1, "retry", "retries")
                console.print(
                    styled("[yellow]{}: its Ray worker died; {}[/]", result.participant, retries)
                )
            if result.status == "failed":
                failed.append(result)
                if len(failed) <= FAILURES:
                    console.print(styled("[red]{} failed:[/] {}", result.participant, result.error))
                if len(failed) == FAILURES + 1:  # a screen of them, not thousands
                    console.print(styled("[red]More failed:[/] {}", "the table counts them."))

        try:
            with user_errors(COHORT_AGAIN):
                results = cohort.simulate(
                    protocol,
                    data,
                    participants,
                    seed,
                    chosen,
                    on_start=on_start,
                    on_result=on_result,
                    pull=pull.value,
                )
        except KeyboardInterrupt:
            running = (
                "the results of tasks still in flight are dropped (they run anew next time)"
                if chosen.name == "ray"
                else "running sessions paused"
            )
            err_console.print(
                f"Interrupted: finished participants are kept and {running}. "
                "Run the same command again to go on."
            )
            raise typer.Exit(130) from None
    elapsed = time.perf_counter() - start
    console.print(_cohort_table(results, data))
    counts = {s: sum(r.status == s for r in results) for s in ("complete", "skipped", "failed")}
    console.print(
        f"{counts['complete']} run, {counts['skipped']} already complete, "
        f"{counts['failed']} failed in {elapsed:.1f} s. Next: {opto_command()} analyze {data}"
    )
    if failed:
        raise typer.Exit(1)


def _heading(protocol: Protocol, participants: int, seed: int, data: Path, chosen: Engine) -> str:
    where = plural(chosen.workers, "worker")
    if chosen.name == "ray":
        where = f"on Ray at {chosen.address}" if chosen.address else f"on a local Ray of {where}"
    return (
        f"Cohort of {participants} simulated participants (seed {seed}) into {data}, "
        f"{where}; protocol {protocol.path.name}"
    )


def shown(results: list[cohort.MemberResult]) -> list[cohort.MemberResult | str]:
    """The rows the cohort table shows: every result of a cohort of at most `WHOLE_TABLE`; of
    a larger one the first `FIRST`, the first `FAILURES` failed ones, the last `LAST`, and
    between them what is left out (`9,980 more: 9,978 complete, 2 failed`)."""
    if len(results) <= WHOLE_TABLE:
        return list(results)
    failed = [i for i, r in enumerate(results) if r.status == "failed"][:FAILURES]
    keep = sorted({*range(FIRST), *failed, *range(len(results) - LAST, len(results))})
    rows: list[cohort.MemberResult | str] = []
    previous = -1
    for i in keep:
        if i > previous + 1:
            rows.append(_left_out(results[previous + 1 : i]))
        rows.append(results[i])
        previous = i
    return rows


def _left_out(results: list[cohort.MemberResult]) -> str:
    counts = {s: sum(r.status == s for r in results) for s in ("complete", "skipped", "failed")}
    parts = ", ".join(f"{n:,} {s}" for s, n in counts.items() if n)
    return f"{len(results):,} more: {parts}"


def _cohort_table(results: list[cohort.MemberResult], data: Path) -> Table:
    whole = len(results) <= WHOLE_TABLE
    caption = None if whole else f"Every participant: {opto_command()} sessions {data}"
    table = Table(title="Simulated cohort", caption=caption)
    for col in ("participant", "seed", "status", "seconds", "session / error"):
        table.add_column(col, justify="right" if col in ("seed", "seconds") else "left")
    style = {"complete": "green", "skipped": "dim", "failed": "red"}
    for r in shown(results):
        if isinstance(r, str):
            table.add_row("…", "", "", "", styled("[dim]{}[/]", r))
            continue
        tries = f" ({r.attempts} tries)" if r.attempts > 1 else ""
        table.add_row(
            r.participant,
            str(r.seed),
            styled(f"[{style[r.status]}]{{}}[/]{{}}", r.status, tries),
            f"{r.seconds:.1f}" if r.status != "skipped" else "",
            r.error or r.session,
        )
    return table
