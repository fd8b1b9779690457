"""`opto simulate calibrate`: the simulated participant fitted to the paper's Results, its
recognition noise alone (`study_run.calibration`) or the whole answer model at once
(`fit.joint_fit`, with --joint)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.table import Table

from opto_cli.commands.common import ProtocolOption, console, user_errors
from opto_cli.commands.simulate.shared import (
    AddressOption,
    EngineChoice,
    EngineOption,
    SeedOption,
    WorkersOption,
    engine,
    progress,
    unwritten,
)
from opto_cli.errors import OptoError
from opto_cli.limits import MAX_POINTS, MAX_ROUNDS, MAX_SIMULATED
from opto_cli.protocol import Protocol, load_protocol

if TYPE_CHECKING:
    from opto_cli.simulation import fit, study_run

CALIBRATION_PARTICIPANTS = 10000
JOINT_PARTICIPANTS = 1000


def calibrate_command(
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
    engine_choice: EngineOption = EngineChoice.process,
    address: AddressOption = None,
    out: Annotated[Path | None, typer.Option("--out", help="Write calibration.csv here.")] = None,
    joint: Annotated[
        bool,
        typer.Option(
            "--joint",
            help="Fit the whole answer model (noise, threshold, lapse, recognition, the share "
            "at the centre) against every target its answers decide, at once: a stated loss, "
            "a coordinate search (opto_cli/simulation/fit.py).",
        ),
    ] = False,
    write: Annotated[
        Path | None,
        typer.Option(
            "--write",
            metavar="FILE",
            help="With --joint: write a new protocol file, the input's text with the fitted "
            "values in its \\[participant] tables and a `# fitted` line naming the command "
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
    points: Annotated[
        int,
        typer.Option(
            "--points",
            min=2,
            max=MAX_POINTS,
            help="With --joint: candidates per part and round, evenly across its current span "
            f"(at most {MAX_POINTS}).",
        ),
    ] = 9,
    start: Annotated[
        str,
        typer.Option(
            "--start",
            metavar="mid|protocol|NAME=VALUE,…",
            help="With --joint: where the search starts: the middle of every part's span, the "
            "protocol's own values, or values by part name, as the Fitted parts table names "
            "them (the parts not named: mid-span). The `# fitted` line records it (mid, or "
            "every part's value), so its command gives the same values on any file.",
        ),
    ] = "mid",
    profile: Annotated[
        bool,
        typer.Option(
            "--profile",
            help="With --joint: after the fit, the loss along each part's span with the others "
            "held at the fitted values, on the same people: how far the paper's figures pin "
            "each part down (with --out: profile.csv).",
        ),
    ] = False,
    protocol_file: ProtocolOption = None,
) -> None:
    """Fit the simulated participant to the paper's Results.

    Alone: the recognition noise per parameter at which simulated participants name their
    tuned handover as often as the paper's did (bisection); it prints the lines for the
    protocol's participant.recognition table. With --joint: the whole answer model against
    every target its answers decide, at once; it prints the fit table (paper, scale, before,
    after, each loss term) and with --write FILE writes a new protocol with the values. The
    search starts where --start says (mid-span unless told), never from the file's values
    unless told, and gives where it ended: the command in a `# fitted` line, which records
    the start, the people, the rounds and the points, gives back exactly the values it
    wrote. --profile adds the loss along each part. Each candidate runs the people in
    chunks, one process or Ray task each.

    Example: opto simulate calibrate --joint --write fitted.toml
    """
    chosen = engine(engine_choice, workers or max(1, os.cpu_count() or 1), address)
    with user_errors():
        if (write or in_place or rounds != 3 or points != 9 or start != "mid" or profile) and (
            not joint
        ):
            raise OptoError(
                "--write, --in-place, --rounds, --points, --start and --profile are for --joint",
                hint="Add --joint.",
            )
        if write and in_place:
            raise OptoError(
                "--write FILE makes a new file; --in-place rewrites the input: not both",
                hint="Choose one.",
            )
        protocol = load_protocol(protocol_file)
    if joint:
        from opto_cli.simulation import fit

        with user_errors():
            origin = fit.parse_start(start, protocol)
        n = participants or JOINT_PARTICIPANTS
        with user_errors(), progress() as bar:
            task = bar.add_task("fitting", total=None)

            def on_candidate(part: str, value: float, loss: float) -> None:
                bar.update(task, description=f"{part} = {value:g} → loss {loss:.3g}", advance=1)

            fitted = fit.joint_fit(
                protocol,
                n,
                seed,
                rounds,
                chosen,
                points=points,
                start=origin,
                profile=profile,
                out=out,
                write=write,
                in_place=in_place,
                progress=on_candidate,
                on_start=bar.start,
            )
        _show_fit(fitted, protocol, n, seed)
        return
    from opto_cli.simulation import study_run

    n = participants or CALIBRATION_PARTICIPANTS
    with user_errors(), progress() as bar:
        task = bar.add_task("calibrating", total=None)

        def on_step(name: str, sigma: float, share: float) -> None:
            bar.update(task, description=f"{name}: sigma {sigma:.3f} → {share:.3f}", advance=1)

        calibration = study_run.calibration(protocol, n, seed, chosen, out, on_step, bar.start)
    _show_calibration(calibration, n, seed)


def _show_calibration(calibration: study_run.Calibration, participants: int, seed: int) -> None:
    table = Table(
        title=f"Noise calibration: evaluation scores, {participants} simulated participants, "
        f"seed {seed}",
        caption="target: the paper's share of trials where participants named their own "
        "handover (V-C); n: evaluation trials simulated.",
    )
    for col in ("parameter", "target", "simulated", "n", "sigma (steps)", "protocol now"):
        table.add_column(col, justify="left" if col == "parameter" else "right")
    for r in calibration.rows:
        now = calibration.now[r.parameter]
        table.add_row(
            r.parameter,
            f"{r.target:.2f}",
            f"{r.simulated:.3f}",
            str(r.n),
            f"{r.sigma:.2f}",
            f"{now.sigma:.2f} → {now.simulated:.3f}",
        )
    console.print(table)
    console.print("For the protocol (y and z are never moved in the evaluation: x's noise):")
    console.print("[participant.recognition]")
    for name, value in calibration.noise.items():
        console.print(f"{name} = {value:g}")
    unwritten(calibration.unwritten)
    if calibration.written is not None:
        console.print(f"Wrote {calibration.written}")


def _show_fit(fitted: fit.JointFit, protocol: Protocol, participants: int, seed: int) -> None:
    from opto_cli.simulation import fit

    result, before, after = fitted.result, fitted.before, fitted.after
    table = Table(
        title=f"Joint fit: {participants} simulated participants, seed {seed}, "
        f"reading {protocol.reading}",
        caption="term: ((simulated − paper) / scale)², below 1 inside the paper's mean ± SD; "
        f"loss: their sum. {result.evaluations} candidates in {fitted.seconds:.0f} s.",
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
    origin = fit.start_text(result)
    console.print(
        f"The search started from {'the middle of every span' if origin == 'mid' else origin}, "
        f"on people 0–{result.people - 1} of seed {result.seed}, {result.rounds} rounds of "
        f"{result.points} points: its end is the values above (before: the protocol's own), "
        f"and this command with --start {origin} gives them again on any file.",
        markup=False,
    )
    if fitted.profiles is not None:
        _show_profiles(fitted.profiles, result.loss)
    if fitted.written is not None:
        console.print(f"Wrote {fitted.written}")
    unwritten(fitted.unwritten)
    target = fitted.target
    if target is None:
        console.print(
            "To keep them: the same command with --write FILE (a new protocol file) or "
            f"--in-place (rewrites {protocol.path}).",
            markup=False,
        )
    elif target.in_place:
        console.print(f"Rewrote {protocol.path} with the fitted values.", markup=False)
    else:
        console.print(
            f"Wrote {target.path}: {protocol.path} with the fitted values; "
            f"{protocol.path} is unchanged. Use it with --protocol {target.path}.",
            markup=False,
        )


def _show_profiles(profiles: list[fit.Profile], fitted_loss: float) -> None:
    from opto_cli.simulation import fit

    table = Table(
        title="Identifiability: the loss along each part, the others at the fitted values",
        caption=f"region: the values next to the fitted one with loss within "
        f"{fit.PROFILE_RISE:g} of the fitted loss ({fitted_loss:.3f}), on a grid of "
        f"{fit.PROFILE_POINTS} across the span; pinned: a region of at most "
        f"{fit.PINNED_SHARE:.0%} of the span.",
    )
    table.add_column("part", no_wrap=True)
    for col in ("fitted", "region", "of span", "grid min", "pinned"):
        table.add_column(col, justify="right")
    for p in profiles:
        part = fit.PARTS[p.part]
        low = min(range(len(p.losses)), key=p.losses.__getitem__)
        table.add_row(
            p.part,
            f"{p.fitted:g}",
            f"{p.low:g}–{p.high:g}",
            f"{p.share:.0%} of {part.low:g}–{part.high:g}",
            f"{p.values[low]:g}: {p.losses[low]:.3f}",
            "yes" if p.pinned else "no",
        )
    console.print(table)
    console.print("The targets whose terms change most along each part (their range):")
    for p in profiles:
        moved = ", ".join(f"{name} {r:.2g}" for name, r in p.movers()) or "none"
        console.print(f"  {p.part}: {moved}", markup=False)
    loose = [p.part for p in profiles if not p.pinned]
    console.print(
        "Pinned down by the paper's figures: "
        + (", ".join(p.part for p in profiles if p.pinned) or "none")
        + ". Not pinned (the loss stays within "
        + f"{fit.PROFILE_RISE:g} over more than {fit.PINNED_SHARE:.0%} of the span): "
        + (", ".join(loose) or "none")
        + ".",
        markup=False,
    )
