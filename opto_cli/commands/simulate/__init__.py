"""`opto simulate cohort | algorithm | calibrate | replicate | power`: simulated participants,
with or without a robot.

One module a subcommand, each of which parses its options, calls one library function
(`cohort.simulate`, `study_run.algorithm_study`, `study_run.calibration` or `fit.joint_fit`,
`replicate.run`, `power.run`) and draws what it returns; `shared` holds their common options.
The study code (with pandas) and the figures (matplotlib) are imported inside the commands that
use them, so that the rest of the CLI, and --help, start without them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import typer

from opto_cli.cli import LazyFamily
from opto_cli.commands.simulate.algorithm import algorithm_command
from opto_cli.commands.simulate.calibrate import calibrate_command
from opto_cli.commands.simulate.cohort import cohort_command
from opto_cli.commands.simulate.power import power_command
from opto_cli.commands.simulate.replicate import replicate_command


def register(app: typer.Typer) -> None:
    group = typer.Typer(
        name="simulate",
        help="Simulated participants: a cohort on the simulated Sawyer, the OA alone, or the "
        "noise calibration.",
        no_args_is_help=True,
        cls=SimulateFamily,
    )
    app.add_typer(group)


class SimulateFamily(LazyFamily):
    """`opto simulate`: its subcommands, each built when it is asked for."""

    members: ClassVar[dict[str, Callable[..., Any]]] = {
        "cohort": cohort_command,
        "algorithm": algorithm_command,
        "calibrate": calibrate_command,
        "replicate": replicate_command,
        "power": power_command,
    }
