"""What the simulate subcommands share: the options they have in common, the engine they name
(checked before anything runs), the progress bar, the error of a result that could not be
written, and a counted noun."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from enum import StrEnum
from typing import TYPE_CHECKING, Annotated

import typer

from opto_cli.commands.common import console, err_console, user_errors
from opto_cli.errors import OptoError
from opto_cli.limits import MAX_WORKERS
from opto_cli.simulation.engine import Engine, check_ray_address, import_ray

if TYPE_CHECKING:
    from rich.progress import Progress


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


def engine(choice: EngineChoice, workers: int, address: str | None) -> Engine:
    """The engine asked for, checked before anything runs (Ray installed, --address with it)."""
    with user_errors():
        chosen = Engine("ray" if choice is EngineChoice.ray else "process", workers, address)
        if chosen.name == "ray":
            import_ray()
            check_ray_address(chosen.address)
    return chosen


def finite(value: float) -> float:
    """An option's callback: refuse nan and infinity."""
    if not math.isfinite(value):
        raise typer.BadParameter(f"must be a finite number, got {value}")
    return value


@contextmanager
def progress() -> Iterator[Progress]:
    """The bar a long run shows while it works (gone when it ends). The run starts it (pass
    `bar.start` as its `on_start`) once its checks pass, so that a run refused before any work
    prints nothing but its error, not the blank line a stopped bar leaves in a log.

    It is drawn at a terminal only: on stdout when that is one, else on stderr when that is
    (`opto simulate algorithm -n 1000000 > log.txt` showed nothing for minutes), with stdout
    left to what the command prints; into pipes and files alone it draws nothing, not even the
    blank line a stopped bar left."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    on_stdout = console.is_terminal or not err_console.is_terminal
    bar = Progress(
        TextColumn("{task.description}", markup=False),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console if on_stdout else err_console,
        transient=True,
        redirect_stdout=on_stdout,  # on stderr: what the command prints stays on stdout
        disable=not (console.is_terminal or err_console.is_terminal),  # a stopped bar left "\n"
    )
    try:
        yield bar
    finally:
        if bar.live.is_started:
            bar.stop()


def counted(bar: Progress, description: str, total: int, then: str) -> Callable[[int], None]:
    """A task of `total` on `bar` and what advances it by k; once all are done its description
    says what the run does `then` (a million people's rows take minutes to summarise, under a
    bar that looked stuck at its end)."""
    task = bar.add_task(description, total=total)
    done = 0

    def advance(k: int) -> None:
        nonlocal done
        done += k
        bar.advance(task, k)
        if done >= total:
            bar.update(task, description=f"{description}: done, {then}")

    return advance


def unwritten(error: OptoError | OSError | None) -> None:
    """The error that kept a result from being written (the library returns it with the
    result), raised as the CLI's error (exit 2) once the result is shown."""
    if error is not None:
        with user_errors():
            raise error


def plural(n: int, word: str, plural: str | None = None) -> str:
    """`1 cohort`, `3 cohorts`."""
    return f"{n} {word if n == 1 else plural or word + 's'}"
