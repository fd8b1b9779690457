"""`opto simulate cohort | algorithm | calibrate`: simulated participants, with or without a robot.

The study code (`opto_cli.study`, with pandas) and the figures (matplotlib) are imported inside
the commands that use them, so that the rest of the CLI starts without them.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Hashable, Mapping
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich import box
from rich.console import Group
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from opto_cli import cohort, outfolder
from opto_cli.algorithm import GROUP_READINGS, READINGS
from opto_cli.commands.common import (
    ProtocolOption,
    as_text,
    console,
    err_console,
    styled,
    user_errors,
)
from opto_cli.engine import Engine, check_ray_address, import_ray, pool
from opto_cli.errors import OptoError
from opto_cli.limits import MAX_COHORT, MAX_COHORTS, MAX_ROUNDS, MAX_SIMULATED, MAX_WORKERS
from opto_cli.protocol import Protocol, load_protocol
from opto_cli.shell import opto_command

if TYPE_CHECKING:
    import pandas as pd

    from opto_cli import fit, study

STUDY_FILES = ("study_runs.csv", "study_summary.csv", "study.png")
NO_PREFERENCE_FILE = "no_preference.csv"
"""What `simulate algorithm --out` writes (never over a user's file of the same name)."""
REPLICATION_FILES = ("replication.json", "replication.md", "replication.png")
COHORT_PARTICIPANTS = 30
STUDY_PARTICIPANTS = 2000
CALIBRATION_PARTICIPANTS = 10000
JOINT_PARTICIPANTS = 1000

STUDY_READINGS = (*READINGS, *GROUP_READINGS)
"""`study.study_readings()`, taken from the registry here so that --help needs no pandas (a test
keeps the two the same)."""


class EngineChoice(StrEnum):
    process = "process"
    ray = "ray"


class PullChoice(StrEnum):
    extrapolated = "extrapolated"
    stepped = "stepped"


PullOption = Annotated[
    PullChoice,
    typer.Option(
        "--pull",
        help="How the simulated Sawyer runs each person's pull: extrapolated steps its first "
        "0.1 s and computes the rest (a release can come 1/240 s from the stepped one; 9 in 10 "
        "physics steps saved), stepped steps all of it.",
    ),
]


class PopulationChoice(StrEnum):
    protocol = "protocol"
    uniform = "uniform"


def register(app: typer.Typer) -> None:
    group = typer.Typer(
        name="simulate",
        help="Simulated participants: a cohort on the simulated Sawyer, the OA alone, or the "
        "noise calibration.",
        no_args_is_help=True,
    )
    group.command("cohort")(cohort_command)
    group.command("algorithm")(algorithm)
    group.command("calibrate")(calibrate)
    group.command("replicate")(replicate_command)
    group.command("power")(power_command)
    app.add_typer(group)


SeedOption = Annotated[int, typer.Option("--seed", help="Seed of the simulated participants.")]
WorkersOption = Annotated[
    int | None,
    typer.Option(
        "--workers",
        "-w",
        min=1,
        max=MAX_WORKERS,
        help="Processes to run in, or the CPUs of a local Ray (default: the CPU cores; at most "
        f"{MAX_WORKERS:,}).",
    ),
]
EngineOption = Annotated[
    EngineChoice,
    typer.Option(
        "--engine",
        help="Local processes, or Ray tasks (pip install -e '.\\[ray]'; see docs/ray.md).",
    ),
]
AddressOption = Annotated[
    str | None,
    typer.Option(
        "--address",
        help="Ray cluster to run on (auto, ray://host:10001); none: a local Ray of --workers "
        "CPUs. Needs --engine ray.",
    ),
]


def _engine(choice: EngineChoice, workers: int, address: str | None) -> Engine:
    """The engine asked for, checked before anything runs (Ray installed, --address with it)."""
    with user_errors():
        engine = Engine("ray" if choice is EngineChoice.ray else "process", workers, address)
        if engine.name == "ray":
            import_ray()
            check_ray_address(engine.address)
    return engine


def _finite(value: float) -> float:
    if not math.isfinite(value):
        raise typer.BadParameter(f"must be a finite number, got {value}")
    return value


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
    engine: EngineOption = EngineChoice.process,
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
    mean, sd, within), OUT/replication.md and OUT/replication.png. Rerunning skips the sessions
    already complete; a rerun with another seed, protocol, participant model or pull, or
    fewer participants than a cohort folder holds, is refused before anything runs.

    Example: opto simulate replicate --participants 30 --cohorts 5 --seed 1 --out replication
    """
    from opto_cli import replicate

    chosen = _engine(engine, workers or max(1, os.cpu_count() or 1), address)
    with user_errors():
        protocol = load_protocol(protocol_file)
        replicate.check(protocol, out, participants, cohorts, seed, pull.value)
        outfolder.check(out, REPLICATION_FILES)
        _mkdir(out)
        start = time.perf_counter()

        def done(k: int, folder: Path) -> None:
            console.print(
                f"cohort {k + 1}/{cohorts} ({folder}): {time.perf_counter() - start:.0f} s"
            )

        report = replicate.run(protocol, out, participants, cohorts, seed, chosen, done, pull.value)
        outfolder.record(out, [out / name for name in REPLICATION_FILES])
    console.print(_replication_tables(report, cohorts, participants, seed))
    console.print(f"Wrote {out / 'replication.json'}, replication.md and replication.png")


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
        typer.Option("--alpha", min=0, max=1, callback=_finite, help="Significance level."),
    ] = 0.05,
    workers: WorkersOption = None,
    engine: EngineOption = EngineChoice.process,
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
    from opto_cli import power

    chosen = _engine(engine, workers or max(1, os.cpu_count() or 1), address)
    with user_errors():
        sizes = power.parse_sizes(participants)
        if not 0 < alpha < 1:
            raise OptoError(f"--alpha must lie between 0 and 1, got {alpha:g}")
        protocol = load_protocol(protocol_file)
        power.plan(protocol, out, sizes, cohorts, seed, pull.value)
        _mkdir(out)
        start = time.perf_counter()

        def done(k: int, folder: Path) -> None:
            console.print(
                f"cohort {k + 1}/{cohorts} ({folder}, {max(sizes)} people): "
                f"{time.perf_counter() - start:.0f} s"
            )

        report = power.run(protocol, out, sizes, cohorts, seed, chosen, alpha, done, pull.value)
    console.print(_power_table(report))
    console.print(f"Wrote {out / 'power.json'}, power.md and power.png")


def _power_table(report: dict[str, Any]) -> Table:
    from opto_cli import power

    sizes = report["sizes"]
    seeds = report["seeds"]
    view = Table(
        box=box.SIMPLE_HEAD,
        title=f"Power at α = {report['alpha']:g}: {_plural(report['cohorts'], 'cohort')} per "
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


def _replication_tables(
    report: dict[str, Any], cohorts: int, participants: int, seed: int
) -> Group:
    from opto_cli import replicate

    view = Table(
        box=box.SIMPLE_HEAD,
        title=f"{cohorts} cohorts of {participants}, seeds from {seed}, "
        f"reading {report['reading']}{replicate.pulls(report)}",
    )
    view.add_column("target", no_wrap=True)
    view.add_column("paper")
    for col in ("mean", "sd or largest p", "within"):
        view.add_column(col, justify="right")
    for name, row in report["targets"].items():
        mean, sd = replicate.cell(replicate.BY_NAME[name], row)
        view.add_row(name, row["paper"], mean, sd, f"{row['within']:.0%}")
    # the spreads as two tables (SDs, then ranges), so each fits 80 columns with its cells whole
    sds = Table(
        box=box.SIMPLE_HEAD,
        title="Spreads within a cohort: SDs (band: the paper's SD ± its standard error, n = 30)",
    )
    ranges = Table(box=box.SIMPLE_HEAD, title="Spreads within a cohort: ranges")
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
        parts.append(f"[yellow]{sentence}[/]")
    needs = [
        f"  {n}: {r['paper_requires']}."
        for n, r in report["spreads"].items()
        if "paper_requires" in r
    ]
    if needs:
        parts.append("What the paper's own figures require of 30 whole numbers:")
        parts.append(as_text("\n".join(needs)))
    return Group(*parts)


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
    engine: EngineOption = EngineChoice.process,
    address: AddressOption = None,
    protocol_file: ProtocolOption = None,
) -> None:
    """A cohort of simulated participants running the whole protocol on the simulated Sawyer.

    SIM001, SIM002, ... run in parallel processes, into a data folder that `opto analyze`
    reads. Rerunning it skips participants already complete and resumes unfinished ones (with
    --engine ray: runs them anew); a rerun whose seed, protocol or participant model differs
    from the sessions in --data is refused before anything runs. A participant that fails is
    reported without stopping the others (exit 1). With --engine ray each participant is one
    Ray task and this process writes the sessions into --data.

    Example: opto simulate cohort --participants 30 --seed 1 --data sim-data
    """
    # os.cpu_count as study.default_workers has it; study itself brings pandas along.
    chosen = _engine(engine, workers or max(1, os.cpu_count() or 1), address)
    with user_errors():
        protocol = load_protocol(protocol_file)
    _cohort(protocol, participants, seed, data, chosen)


def algorithm(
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
            callback=_finite,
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
    engine: EngineOption = EngineChoice.process,
    address: AddressOption = None,
    no_preference: Annotated[
        bool,
        typer.Option(
            "--no-preference",
            help="Measure what allowing a no-preference answer (0) does: the same people run "
            "twice, [participant.choice] no_preference off (a pair inside the threshold keeps "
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
    from opto_cli import study

    chosen = _engine(engine, workers or study.default_workers(), address)
    names = (
        [r.strip() for r in readings.split(",") if r.strip()]
        if readings is not None
        else list(study.study_readings())
    )
    with user_errors():
        protocol = load_protocol(protocol_file)
        config = study.StudyConfig(
            readings=study.check_readings(names),
            participants=participants,
            seed=seed,
            noise=noise,
            population="uniform" if population is PopulationChoice.uniform else "protocol",
        )
        if no_preference:
            if out is not None:
                outfolder.check(out, (NO_PREFERENCE_FILE,))
            _no_preference_study(protocol, config, chosen, out)
            return
        if out is not None:
            outfolder.check(out, STUDY_FILES)
        _algorithm_study(protocol, config, chosen, out)


def calibrate(
    participants: Annotated[
        int | None,
        typer.Option(
            "--participants",
            "-n",
            min=1,
            max=MAX_SIMULATED,
            help=f"Simulated participants (at most {MAX_SIMULATED:,}; default "
            f"{CALIBRATION_PARTICIPANTS}; "
            f"with --joint {JOINT_PARTICIPANTS}, the same people for every candidate).",
        ),
    ] = None,
    seed: SeedOption = 1,
    workers: WorkersOption = None,
    engine: EngineOption = EngineChoice.process,
    address: AddressOption = None,
    out: Annotated[Path | None, typer.Option("--out", help="Write calibration.csv here.")] = None,
    joint: Annotated[
        bool,
        typer.Option(
            "--joint",
            help="Fit the whole answer model (noise, threshold, lapse, recognition, the share "
            "at the centre) against every target its answers decide, at once: a stated loss, "
            "a coordinate search (opto_cli/fit.py).",
        ),
    ] = False,
    write: Annotated[
        Path | None,
        typer.Option(
            "--write",
            metavar="FILE",
            help="With --joint: write a new protocol file, the input's text with the fitted "
            "values in its [participant] tables and a `# fitted` line naming the command "
            "that gives them again. An existing file is never overwritten.",
        ),
    ] = None,
    in_place: Annotated[
        bool,
        typer.Option(
            "--in-place",
            help="With --joint: rewrite the input protocol itself instead (sessions already "
            "recorded under it then name a different protocol sha256).",
        ),
    ] = False,
    rounds: Annotated[
        int,
        typer.Option(
            "--rounds",
            min=1,
            max=MAX_ROUNDS,
            help=f"With --joint: search rounds (each halves every part's span; at most "
            f"{MAX_ROUNDS}).",
        ),
    ] = 3,
    protocol_file: ProtocolOption = None,
) -> None:
    """Fit the simulated participant to the paper's Results.

    Alone: the recognition noise per parameter at which simulated participants name their
    tuned handover as often as the paper's did (bisection); it prints the lines for the
    protocol's participant.recognition table. With --joint: the whole answer model against
    every target its answers decide, at once; it prints the fit table (paper, scale, before,
    after, each loss term) and with --write FILE writes a new protocol with the values. The
    search starts mid-span, never from the file's values, and keeps the file's values when
    they are at least as good: run on the file it wrote, it gives them back exactly. Each
    candidate runs the people in chunks, one process or Ray task each.

    Example: opto simulate calibrate --joint --write fitted.toml
    """
    chosen = _engine(engine, workers or max(1, os.cpu_count() or 1), address)
    with user_errors():
        if (write or in_place or rounds != 3) and not joint:
            raise OptoError("--write, --in-place and --rounds are for --joint", hint="Add --joint.")
        if write and in_place:
            raise OptoError(
                "--write FILE makes a new file; --in-place rewrites the input: not both",
                hint="Choose one.",
            )
        protocol = load_protocol(protocol_file)
        if out is not None:
            outfolder.check(out, ["fit.csv" if joint else "calibration.csv"])
        if joint:
            from opto_cli import fit

            # refused now (a file that exists, one read-only or hard-linked, a form the
            # editor cannot keep), not after the whole fit
            target = fit.check_target(protocol, write) if write or in_place else None
            n = participants or JOINT_PARTICIPANTS
            _joint_fit(protocol, n, seed, rounds, out, target, chosen)
        else:
            _calibrate(protocol, participants or CALIBRATION_PARTICIPANTS, seed, out, chosen)


def _joint_fit(
    protocol: Protocol,
    participants: int,
    seed: int,
    rounds: int,
    out: Path | None,
    target: fit.Target | None,
    engine: Engine,
) -> None:
    import pandas as pd

    from opto_cli import fit

    start = time.perf_counter()
    with _progress() as progress:
        task = progress.add_task("fitting", total=None)

        def on_step(part: str, value: float, loss: float) -> None:
            progress.update(task, description=f"{part} = {value:g} → loss {loss:.3g}", advance=1)

        with pool(engine) as people:
            result = fit.fit(
                protocol, participants, seed, rounds=rounds, pool=people, progress=on_step
            )
    elapsed = time.perf_counter() - start
    before, after = fit.terms(result.start_figures), fit.terms(result.figures)
    table = Table(
        title=f"Joint fit: {participants} simulated participants, seed {seed}, "
        f"reading {protocol.reading}",
        caption="term: ((simulated − paper) / scale)², below 1 inside the paper's mean ± SD; "
        f"loss: their sum. {result.evaluations} candidates in {elapsed:.0f} s.",
    )
    table.add_column("target", no_wrap=True)
    for col in ("paper", "scale", "before", "after", "term before", "term after"):
        table.add_column(col, justify="right")
    for t in fit.FIT_TARGETS:
        table.add_row(
            t.name,
            f"{t.paper:.4g}",
            f"{t.scale:.3g}",
            f"{result.start_figures[t.name]:.4g}",
            f"{result.figures[t.name]:.4g}",
            f"{before[t.name]:.3f}",
            f"{after[t.name]:.3f}",
        )
    table.add_row("loss", "", "", "", "", f"{result.start_loss:.3f}", f"{result.loss:.3f}")
    console.print(table)
    parts = Table(title="Fitted parts")
    parts.add_column("part", no_wrap=True)
    parts.add_column("protocol key")
    for col in ("before", "after"):
        parts.add_column(col, justify="right")
    for part in fit.FIT_PARTS:
        parts.add_row(
            part.name,
            part.key,
            f"{result.start_values[part.name]:g}",
            f"{result.values[part.name]:g}",
        )
    console.print(parts)
    if result.kept:
        console.print(
            f"The protocol's own values (loss {result.loss:.3f}) are at least as good as where "
            f"the search from mid-span ended (loss {result.search_loss:.3f}): they are kept, so "
            "this command on this file gives them back exactly.",
            markup=False,
        )
    if out is not None:
        _mkdir(out)
        path = out / "fit.csv"
        rows = [
            {
                "target": t.name,
                "paper": t.paper,
                "scale": t.scale,
                "before": result.start_figures[t.name],
                "after": result.figures[t.name],
                "term_before": before[t.name],
                "term_after": after[t.name],
            }
            for t in fit.FIT_TARGETS
        ]
        pd.DataFrame(rows).to_csv(path, index=False)
        outfolder.record(out, [path])
        console.print(f"Wrote {path}")
    if target is None:
        console.print(
            "To keep them: the same command with --write FILE (a new protocol file) or "
            f"--in-place (rewrites {protocol.path}).",
            markup=False,
        )
        return
    with user_errors():
        fit.write_protocol(target, result, protocol)
    if target.in_place:
        console.print(f"Rewrote {protocol.path} with the fitted values.", markup=False)
    else:
        console.print(
            f"Wrote {target.path}: {protocol.path} with the fitted values; "
            f"{protocol.path} is unchanged. Use it with --protocol {target.path}.",
            markup=False,
        )


# --- cohort -----------------------------------------------------------------------------------


def _cohort(protocol: Protocol, participants: int, seed: int, data: Path, engine: Engine) -> None:
    with user_errors():
        members = cohort.members(participants, seed)
        cohort.check_folder(protocol, data, members, how=f"--seed {seed}")
    where = _plural(engine.workers, "worker")
    if engine.name == "ray":
        where = f"on Ray at {engine.address}" if engine.address else f"on a local Ray of {where}"
    console.print(
        f"Cohort of {participants} simulated participants (seed {seed}) into {data}, "
        f"{where}; protocol {protocol.path.name}"
    )
    failed: list[cohort.MemberResult] = []
    start = time.perf_counter()
    with _progress() as progress:
        task = progress.add_task("participants", total=participants)

        def on_result(result: cohort.MemberResult) -> None:
            progress.advance(task)
            if result.attempts > 1:
                retries = _plural(result.attempts - 1, "retry", "retries")
                progress.console.print(
                    styled("[yellow]{}: its Ray worker died; {}[/]", result.participant, retries)
                )
            if result.status == "failed":
                failed.append(result)
                progress.console.print(
                    styled("[red]{} failed:[/] {}", result.participant, result.error)
                )

        try:
            with user_errors():
                results = cohort.run_cohort(
                    protocol,
                    data,
                    members,
                    workers=engine.workers,
                    on_result=on_result,
                    engine=engine,
                    how=f"--seed {seed}",
                )
        except KeyboardInterrupt:
            running = (
                "the results of tasks still in flight are dropped (they run anew next time)"
                if engine.name == "ray"
                else "running sessions paused"
            )
            err_console.print(
                f"Interrupted: finished participants are kept and {running}. "
                "Run the same command again to go on."
            )
            raise typer.Exit(130) from None
    elapsed = time.perf_counter() - start
    console.print(_cohort_table(results))
    counts = {s: sum(r.status == s for r in results) for s in ("complete", "skipped", "failed")}
    console.print(
        f"{counts['complete']} run, {counts['skipped']} already complete, "
        f"{counts['failed']} failed in {elapsed:.1f} s. Next: {opto_command()} analyze {data}"
    )
    if failed:
        raise typer.Exit(1)


def _cohort_table(results: list[cohort.MemberResult]) -> Table:
    table = Table(title="Simulated cohort")
    for col in ("participant", "seed", "status", "seconds", "session / error"):
        table.add_column(col, justify="right" if col in ("seed", "seconds") else "left")
    style = {"complete": "green", "skipped": "dim", "failed": "red"}
    for r in results:
        tries = f" ({r.attempts} tries)" if r.attempts > 1 else ""
        table.add_row(
            r.participant,
            str(r.seed),
            styled(f"[{style[r.status]}]{{}}[/]{{}}", r.status, tries),
            f"{r.seconds:.1f}" if r.status != "skipped" else "",
            r.error or r.session,
        )
    return table


# --- algorithm study --------------------------------------------------------------------------


def _algorithm_study(
    protocol: Protocol, config: study.StudyConfig, engine: Engine, out: Path | None
) -> None:
    from opto_cli import study

    participants = config.participants
    start = time.perf_counter()
    with _progress() as progress:
        task = progress.add_task("participants", total=participants)

        def advance(k: int) -> None:
            progress.advance(task, k)

        if engine.name == "ray":
            with pool(engine) as ray_pool:
                runs = study.run_study(protocol, config, progress=advance, pool=ray_pool)
                used = ray_pool.label
        else:
            runs = study.run_study(protocol, config, workers=engine.workers, progress=advance)
            used = _plural(study.processes(participants, engine.workers), "process", "processes")
    elapsed = time.perf_counter() - start
    summary = study.summarise(runs)
    console.print(_study_table(summary, config))
    console.print(_study_note(config, protocol))
    console.print(
        f"{participants} participants × {_plural(len(config.readings), 'reading')} "
        f"in {elapsed:.1f} s "
        f"({participants / elapsed:.0f} participants/s, {used})."
    )
    if out is not None:
        paths = _write_study(out, runs, summary, config)
        console.print(f"Wrote {', '.join(str(p) for p in paths)}")


def _no_preference_study(
    protocol: Protocol, config: study.StudyConfig, engine: Engine, out: Path | None
) -> None:
    from opto_cli import study

    start = time.perf_counter()
    with _progress() as progress:
        task = progress.add_task("participants (twice)", total=2 * config.participants)

        def advance(k: int) -> None:
            progress.advance(task, k)

        if engine.name == "ray":
            with pool(engine) as ray_pool:
                table = study.run_no_preference_study(
                    protocol, config, progress=advance, pool=ray_pool
                )
        else:
            table = study.run_no_preference_study(
                protocol, config, workers=engine.workers, progress=advance
            )
    elapsed = time.perf_counter() - start
    console.print(_no_preference_table(table, config))
    console.print(
        f"{_study_note(config, protocol)} forced: a pair inside the threshold keeps option 1 "
        "(the paper's forced choice); allowed: the person answers 0 there "
        "([participant.choice] no_preference = true). zeros: answers of 0 per person. "
        f"The same {config.participants} people both times, in {elapsed:.1f} s."
    )
    if out is not None:
        _mkdir(out)
        path = out / NO_PREFERENCE_FILE
        table.to_csv(path, index=False, float_format="%.4f")
        outfolder.record(out, [path])
        console.print(f"Wrote {path}")


def _no_preference_table(table: pd.DataFrame, config: study.StudyConfig) -> Table:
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


def _study_note(config: study.StudyConfig, protocol: Protocol) -> str:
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


def _study_table(summary: pd.DataFrame, config: study.StudyConfig) -> Table:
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


def _write_study(
    out: Path, runs: pd.DataFrame, summary: pd.DataFrame, config: study.StudyConfig
) -> list[Path]:
    _mkdir(out)
    runs_path, summary_path, figure_path = (out / name for name in STUDY_FILES)
    runs.to_csv(runs_path, index=False)
    summary.to_csv(summary_path, index=False, float_format="%.4f")
    _figure(runs, summary, config, figure_path)
    outfolder.record(out, [summary_path, runs_path, figure_path])
    return [summary_path, runs_path, figure_path]


def _mkdir(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OptoError(
            f"cannot write to {out}: {exc.strerror}", "Pass another --out folder."
        ) from None


def _figure(
    runs: pd.DataFrame, summary: pd.DataFrame, config: study.StudyConfig, path: Path
) -> None:
    from opto_cli.outfolder import quiet_matplotlib

    quiet_matplotlib()
    import matplotlib

    from opto_cli import study

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    readings = list(dict.fromkeys(summary["reading"]))
    params = list(dict.fromkeys(runs["parameter"]))
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.5))
    width = 0.8 / max(len(readings), 1)
    for k, reading in enumerate(readings):
        per = runs[runs["reading"] == reading].groupby("parameter")["distance"]
        mean = per.mean().reindex(params)
        half = (1.96 * per.std(ddof=1) / per.count().pow(0.5)).reindex(params).fillna(0.0)
        xs = [i + (k - (len(readings) - 1) / 2) * width for i in range(len(params))]
        left.bar(xs, mean, width, yerr=half, capsize=3, label=reading)
    left.set_xticks(range(len(params)), params)
    left.set_ylabel("distance of the tuned value from the ideal (steps)")
    left.set_title("Where tuning ends: mean and 95% interval of the mean")
    left.legend(loc="upper left", fontsize="small")
    totals = []
    for reading in readings:
        r = runs[runs["reading"] == reading].drop_duplicates(["participant", "unit"])
        totals.append(r.groupby("participant")["comparisons"].sum().to_numpy())
    right.boxplot(totals, showmeans=True)
    right.set_xticks(range(1, len(readings) + 1), readings)
    right.set_ylabel("comparisons per participant, all parameters")
    right.set_title("How many comparisons tuning takes (box: quartiles; triangle: mean)")
    minutes = right.secondary_yaxis(
        "right",
        functions=(
            lambda c: c * study.SECONDS_PER_COMPARISON / 60,
            lambda m: m * 60 / study.SECONDS_PER_COMPARISON,
        ),
    )
    minutes.set_ylabel(f"minutes at {study.SECONDS_PER_COMPARISON:g} s a comparison")
    fig.suptitle(
        f"{config.participants} simulated participants, noise × {config.noise:g}, "
        f"{config.population} ideals, seed {config.seed}"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# --- calibration ------------------------------------------------------------------------------


def _calibrate(
    protocol: Protocol, participants: int, seed: int, out: Path | None, engine: Engine
) -> None:
    import pandas as pd

    from opto_cli import study

    targets = study.calibration_targets(protocol)
    if not targets:
        raise OptoError(
            "the protocol's evaluation moves none of v_max, f_min or x: nothing to calibrate"
        )
    with _progress() as progress:
        task = progress.add_task("calibrating", total=None)

        def on_step(name: str, sigma: float, share: float) -> None:
            progress.update(task, description=f"{name}: sigma {sigma:.3f} → {share:.3f}", advance=1)

        with pool(engine) as people:
            rows = study.calibrate(protocol, participants, seed, progress=on_step, pool=people)
            table_now = study.calibration_table(protocol, participants, seed, pool=people)
    current = {r.parameter: r for r in table_now}
    table = Table(
        title=f"Noise calibration: evaluation scores, {participants} simulated participants, "
        f"seed {seed}",
        caption="target: the paper's share of trials where participants named their own "
        "handover (V-C); n: evaluation trials simulated.",
    )
    for col in ("parameter", "target", "simulated", "n", "sigma (steps)", "protocol now"):
        table.add_column(col, justify="left" if col == "parameter" else "right")
    for r in rows:
        now = current[r.parameter]
        table.add_row(
            r.parameter,
            f"{r.target:.2f}",
            f"{r.simulated:.3f}",
            str(r.n),
            f"{r.sigma:.2f}",
            f"{now.sigma:.2f} → {now.simulated:.3f}",
        )
    console.print(table)
    noise = study.noise_for_protocol(rows, protocol)
    console.print("For the protocol (y and z are never moved in the evaluation: x's noise):")
    console.print("[participant.recognition]")
    for name, value in noise.items():
        console.print(f"{name} = {value:g}")
    if out is not None:
        _mkdir(out)
        path = out / "calibration.csv"
        pd.DataFrame([r.__dict__ for r in rows]).to_csv(path, index=False)
        outfolder.record(out, [path])
        console.print(f"Wrote {path}")


def _progress() -> Progress:
    return Progress(
        TextColumn("{task.description}", markup=False),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        transient=True,
    )


def _plural(n: int, word: str, plural: str | None = None) -> str:
    return f"{n} {word if n == 1 else plural or word + 's'}"
