"""`opto simulate algorithm`: the OA alone against simulated participants
(`study_run.algorithm_study`, or `no_preference_study` with --no-preference), no robot."""

from __future__ import annotations

import math
from collections.abc import Hashable, Mapping
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich import box
from rich.table import Table

from opto_cli.algorithm import GROUP_READINGS, READINGS
from opto_cli.commands.common import ProtocolOption, console, styled, user_errors
from opto_cli.commands.simulate.shared import (
    AddressOption,
    EngineChoice,
    EngineOption,
    SeedOption,
    WorkersOption,
    counted,
    engine,
    finite,
    plural,
    progress,
    unwritten,
)
from opto_cli.limits import MAX_SIMULATED
from opto_cli.protocol import Protocol, load_protocol

if TYPE_CHECKING:
    import pandas as pd

    from opto_cli.simulation import algorithm_study

STUDY_PARTICIPANTS = 2000
STUDY_READINGS = (*READINGS, *GROUP_READINGS)
"""`study.study_readings()`, spelled out here so that --help needs no pandas (a test keeps the
two the same)."""
NO_PREFERENCE_FILE = "no_preference.csv"
"""`study_run.NO_PREFERENCE_FILE`, for --help likewise (a test keeps the two the same)."""


class PopulationChoice(StrEnum):
    protocol = "protocol"
    uniform = "uniform"


def algorithm_command(
    participants: Annotated[
        int,
        typer.Option(
            "--participants",
            "-n",
            min=1,
            max=MAX_SIMULATED,
            help=f"Simulated participants (at most {MAX_SIMULATED:,}).",
        ),
    ] = STUDY_PARTICIPANTS,
    seed: SeedOption = 1,
    readings: Annotated[
        str | None,
        typer.Option(
            "--readings",
            help=f"Comma-separated OA readings (default: {','.join(STUDY_READINGS)}).",
        ),
    ] = None,
    noise: Annotated[
        float,
        typer.Option(
            "--noise",
            min=0,
            callback=finite,
            help="Multiply the calibrated choice noise (0 = perfectly consistent).",
        ),
    ] = 1.0,
    population: Annotated[
        PopulationChoice,
        typer.Option(
            "--population",
            help="Ideals from the protocol's population, or uniform over each range.",
        ),
    ] = PopulationChoice.protocol,
    workers: WorkersOption = None,
    engine_choice: EngineOption = EngineChoice.process,
    address: AddressOption = None,
    no_preference: Annotated[
        bool,
        typer.Option(
            "--no-preference",
            help="Measure what allowing a no-preference answer (0) does: the same people run "
            "twice, \\[participant.choice] no_preference off (a pair inside the threshold keeps "
            "option 1) and on (they answer 0), compared per reading. --out then writes "
            f"{NO_PREFERENCE_FILE}.",
        ),
    ] = False,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Write study_summary.csv, study_runs.csv and study.png here."),
    ] = None,
    protocol_file: ProtocolOption = None,
) -> None:
    """The OA alone against simulated participants: comparisons, distance from the ideal, time.

    No handovers: each simulated participant answers every pair the OA shows, per reading and
    parameter; the table gives comparisons, the distance of the tuned value from the ideal and
    the session time at 50 s a comparison. With --engine ray each chunk of people (100–500) is
    one Ray task. With --no-preference it compares the study without and with the answer 0.

    Example: opto simulate algorithm --participants 10000 --readings printed,inclusive
    """
    from opto_cli.simulation import algorithm_study, study_run

    chosen = engine(engine_choice, workers or algorithm_study.default_workers(), address)
    names = (
        [r.strip() for r in readings.split(",") if r.strip()]
        if readings is not None
        else list(algorithm_study.study_readings())
    )
    with user_errors():
        protocol = load_protocol(protocol_file)
        config = algorithm_study.StudyConfig(
            readings=algorithm_study.check_readings(names),
            participants=participants,
            seed=seed,
            noise=noise,
            population="uniform" if population is PopulationChoice.uniform else "protocol",
        )
    if no_preference:
        with user_errors(), progress() as bar:
            advance = counted(bar, "participants (twice)", 2 * participants, "summarising")
            both = study_run.no_preference_study(protocol, config, chosen, out, advance, bar.start)
        console.print(_no_preference_table(both.table, config))
        console.print(
            f"{_study_note(config, protocol)} forced: a pair inside the threshold keeps option 1 "
            "(the paper's forced choice); allowed: the person answers 0 there "
            "(\\[participant.choice] no_preference = true). zeros: answers of 0 per person. "
            f"The same {config.participants} people both times, in {both.seconds:.1f} s."
        )
        unwritten(both.unwritten)
        if both.written is not None:
            console.print(f"Wrote {both.written}")
        return
    with user_errors(), progress() as bar:
        then = "summarising and writing" if out is not None else "summarising"
        advance = counted(bar, "participants", participants, then)
        ran = study_run.algorithm_study(protocol, config, chosen, out, advance, bar.start)
    used = ran.ray or plural(ran.processes, "process", "processes")
    console.print(_study_table(ran.summary, config))
    console.print(_study_note(config, protocol))
    console.print(
        f"{participants} participants × {plural(len(config.readings), 'reading')} "
        f"in {ran.seconds:.1f} s "
        f"({participants / ran.seconds:.0f} participants/s, {used})."
    )
    unwritten(ran.unwritten)
    if ran.written:
        console.print(f"Wrote {', '.join(str(p) for p in ran.written)}")


def _no_preference_table(table: pd.DataFrame, config: algorithm_study.StudyConfig) -> Table:
    out = Table(
        box=box.SIMPLE_HEAD,
        pad_edge=False,
        title=f"No preference, forced → allowed: {config.participants} simulated participants",
    )
    for col in ("reading", "param", "comparisons", "dist", "≤1 step", "zeros"):
        left = col in ("reading", "param")
        out.add_column(col, justify="left" if left else "right", no_wrap=True)
    previous: str | None = None
    for row in table.to_dict("records"):
        reading, name = str(row["reading"]), str(row["parameter"])
        if previous is not None and reading != previous:
            out.add_section()
        forced, allowed = (_counts(row, which) for which in ("forced", "allowed"))
        out.add_row(
            reading if reading != previous else "",
            styled("[bold]{}[/]", name) if name == "total" else name,
            forced if forced == allowed == "(group)" else f"{forced} → {allowed}",
            f"{float(row['distance_forced']):.2f} → {float(row['distance_allowed']):.2f}",
            f"{float(row['within_one_forced']):.0%} → {float(row['within_one_allowed']):.0%}",
            f"{float(row['no_preference_mean']):.1f}",
        )
        previous = reading
    return out


def _counts(row: Mapping[Hashable, Any], which: str) -> str:
    mean = float(row[f"comparisons_{which}"])
    if math.isnan(mean):
        return "(group)"
    return f"{mean:.1f} ± {float(row[f'comparisons_{which}_sd']):.1f}"


def _study_note(config: algorithm_study.StudyConfig, protocol: Protocol) -> str:
    noise = (
        "Fitted answer model"
        if config.noise == 1
        else f"Fitted answer model, noise × {config.noise:g}"
    )
    if config.noise == 0:
        noise = "No noise (perfectly consistent)"
    return (
        f"{noise}; ideals: {config.population}; seed {config.seed}. dist: mean "
        "|tuned − ideal| in steps; nearest: tuned to the shown value nearest the ideal; "
        "time: comparisons × 50 s (paper IV-D). stochastic: the "
        f"{protocol.stochastic.label} group together, the rest {protocol.reading}."
    )


def _study_table(summary: pd.DataFrame, config: algorithm_study.StudyConfig) -> Table:
    table = Table(
        box=box.SIMPLE_HEAD,
        pad_edge=False,
        title=f"Algorithm study: {config.participants} simulated participants",
    )
    for col in ("reading", "param", "comparisons", "range", "dist", "nearest", "≤1 step"):
        table.add_column(col, justify="left" if col in ("reading", "param") else "right")
    table.add_column("time", justify="right")
    previous: str | None = None
    for row in summary.to_dict("records"):
        reading, name = str(row["reading"]), str(row["parameter"])
        if previous is not None and reading != previous:
            table.add_section()
        mean = float(row["comparisons_mean"])
        has_counts = not math.isnan(mean)
        total = name == "total"
        seconds = float(row["seconds_mean"])
        if has_counts:
            counts = f"{mean:.1f} ± {float(row['comparisons_sd']):.1f}"
            spread = f"{int(row['comparisons_min'])}–{int(row['comparisons_max'])}"
            when = f"{seconds / 60:.1f} min" if total else f"{seconds:.0f} s"
        else:
            counts, spread, when = "(group)", "", ""
        table.add_row(
            reading if reading != previous else "",
            styled("[bold]{}[/]", name) if total else name,
            counts,
            spread,
            f"{float(row['distance_mean']):.2f}",
            f"{float(row['nearest_share']):.0%}",
            f"{float(row['within_one_share']):.0%}",
            when,
        )
        previous = reading
    return table
