"""`opto handover` and `opto render`: one simulated handover, as numbers or as a picture."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from opto_cli.commands.common import ProtocolOption, console, styled, user_errors
from opto_cli.protocol import Protocol, load_protocol
from opto_cli.robot.controls import CONTROLS, PAPER
from opto_cli.robot.types import Controls, HandoverResult

VMaxOption = Annotated[
    float | None,
    typer.Option(
        "--v-max", help="Reach speed cap V_max, m/s (default: the protocol's practice value)."
    ),
]
XOption = Annotated[
    float | None,
    typer.Option(
        "--x", help="Handover position x (distance), m, robot base frame (default: practice)."
    ),
]
YOption = Annotated[
    float | None,
    typer.Option("--y", help="Handover position y (side), m (default: practice)."),
]
ZOption = Annotated[
    float | None,
    typer.Option("--z", help="Handover position z (height), m (default: practice)."),
]
FMinOption = Annotated[
    float | None,
    typer.Option("--f-min", help="Pull that triggers the release F_min, N (default: practice)."),
]
SetOption = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        metavar="NAME=VALUE",
        help="Set a protocol parameter or a robot control by name (repeatable); "
        "beside the flags above, which win.",
    ),
]
SeedOption = Annotated[int, typer.Option("--seed", help="Seed of the handover's small jitter.")]

FAILURE_TEXT = {
    "no_trajectory": "the target cannot be reached on a straight line from the start pose",
    "no_release": "the pull never exceeded F_min before the release timeout",
    "drop": "the object was dropped",
}


def register(app: typer.Typer) -> None:
    app.command("handover")(handover)
    app.command("render")(render)


def _params(
    protocol: Protocol,
    settings: list[str] | None,
    v_max: float | None,
    x: float | None,
    y: float | None,
    z: float | None,
    f_min: float | None,
) -> Controls:
    """The practice values, with `--set NAME=VALUE` applied, then the named flags."""
    changes = _settings(protocol, settings or [])
    flags = {"v_max": v_max, "x": x, "y": y, "z": z, "f_min": f_min}
    changes.update({name: value for name, value in flags.items() if value is not None})
    return protocol.practice_params().replace(**changes)


def _settings(protocol: Protocol, settings: list[str]) -> dict[str, float]:
    """`--set` values by control (a protocol parameter's name stands for its control)."""
    out = {}
    names = [*protocol.parameters, *(c for c in CONTROLS if c not in protocol.parameters)]
    for setting in settings:
        name, equals, text = setting.partition("=")
        name = name.strip()
        parameter = protocol.parameters.get(name)
        control = parameter.control if parameter is not None else name
        if not equals or control not in CONTROLS:
            raise typer.BadParameter(
                f"expected NAME=VALUE with NAME one of {', '.join(names)}, got {setting!r}",
                param_hint="'--set'",
            )
        try:
            value = float(text)
        except ValueError:
            value = float("nan")
        if not math.isfinite(value):
            raise typer.BadParameter(
                f"{name}: expected a number, got {text.strip()!r}", param_hint="'--set'"
            )
        out[control] = value
    return out


def shown_controls(protocol: Protocol, settings: list[str] | None) -> tuple[str, ...]:
    """The controls `--json` lists: the paper's five, and any other the protocol's parameters
    or `--set` set (the rest run at their defaults, unlisted as before they were controls)."""
    named = {p.control for p in protocol.parameters.values()} | set(
        _settings(protocol, settings or [])
    )
    return tuple(name for name in CONTROLS if name in PAPER or name in named)


def result_json(
    params: Controls, seed: int, result: HandoverResult, shown: tuple[str, ...] = PAPER
) -> dict[str, Any]:
    """The handover as one JSON-ready object (times in seconds on the sim clock); `params`
    lists the `shown` controls."""

    def r(v: float) -> float:
        return round(float(v), 6)

    return {
        "success": result.success,
        "failure": result.failure,
        "params": {name: params[name] for name in shown},
        "seed": seed,
        "target": [r(v) for v in result.target],
        "reached": [r(v) for v in result.reached],
        "peak_speed": r(result.peak_speed),
        "release_force": r(result.release_force),
        "duration": r(result.duration),
        "timeline": [
            {"agent": i.agent, "activity": i.activity, "start": r(i.start), "end": r(i.end)}
            for i in result.timeline
        ],
    }


def handover(
    v_max: VMaxOption = None,
    x: XOption = None,
    y: YOption = None,
    z: ZOption = None,
    f_min: FMinOption = None,
    settings: SetOption = None,
    protocol_file: ProtocolOption = None,
    seed: SeedOption = 0,
    gui: Annotated[
        bool, typer.Option("--gui", help="Watch it in the pybullet window, in real time.")
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Run one handover on the simulated Sawyer and show what happened.

    Parameters left out take the protocol's first-practice values; the robot's poses and the
    simulated person's timing come from the protocol's robot and person tables.

    Example: opto handover --v-max 0.6 --x 0.85 --json
    """
    from opto_cli.robot import open_robot

    with user_errors():
        protocol = load_protocol(protocol_file)
        params = _params(protocol, settings, v_max, x, y, z, f_min)
        with open_robot(protocol.robot, gui=gui) as robot:
            began = time.perf_counter()
            result = robot.handover(params, protocol.person, seed)
            wall = time.perf_counter() - began
    if as_json:
        shown = shown_controls(protocol, settings)
        typer.echo(json.dumps(result_json(params, seed, result, shown)))
        return
    _summary(params, result, wall)


def _summary(params: Controls, result: HandoverResult, wall: float) -> None:
    if result.success:
        console.print(styled("[bold green]Handover succeeded[/]"))
    else:
        reason = FAILURE_TEXT.get(result.failure or "", result.failure or "")
        console.print(styled("[bold red]Handover failed: {}[/] ({})", result.failure, reason))
    error = sum((a - b) ** 2 for a, b in zip(result.target, result.reached, strict=True)) ** 0.5
    facts = Table(show_header=False, box=None, pad_edge=False)
    facts.add_column(style="bold")
    facts.add_column()
    facts.add_row("target", _xyz(result.target))
    facts.add_row("reached", f"{_xyz(result.reached)}  ({error * 1000:.1f} mm off)")
    facts.add_row("peak speed", f"{result.peak_speed:.3f} m/s (V_max {params['v_max']:g} m/s)")
    facts.add_row(
        "release force",
        f"{result.release_force:.2f} N (F_min {params['f_min']:g} N)"
        if result.release_force > 0
        else f"not released (F_min {params['f_min']:g} N)",
    )
    rate = f", {result.duration / wall:.0f}x real time" if wall > 0 and result.duration else ""
    facts.add_row("duration", f"{result.duration:.2f} s simulated, {wall:.2f} s wall{rate}")
    console.print(facts)
    if not result.timeline:
        return
    table = Table(title="Timeline (s, sim clock)", title_justify="left")
    table.add_column("agent")
    table.add_column("activity")
    table.add_column("start", justify="right")
    table.add_column("end", justify="right")
    table.add_column("length", justify="right")
    for i in sorted(result.timeline, key=lambda i: (i.start, i.agent != "robot")):
        table.add_row(
            i.agent, i.activity, f"{i.start:.2f}", f"{i.end:.2f}", f"{i.end - i.start:.2f}"
        )
    console.print(table)


def _xyz(v: tuple[float, float, float]) -> str:
    return f"({v[0]:.3f}, {v[1]:.3f}, {v[2]:.3f}) m"


def render(
    out: Annotated[Path, typer.Option("--out", "-o", help="PNG file to write.")],
    v_max: VMaxOption = None,
    x: XOption = None,
    y: YOption = None,
    z: ZOption = None,
    f_min: FMinOption = None,
    settings: SetOption = None,
    protocol_file: ProtocolOption = None,
    seed: SeedOption = 0,
) -> None:
    """Picture one handover: keyframes of the reach and the release side by side (PNG).

    Rendered headless (no display needed). Parameters left out take the protocol's
    first-practice values.

    Example: opto render --out handover.png --v-max 0.6 --z 0.2
    """
    from opto_cli.robot.sim.render import render_handover

    with user_errors():
        protocol = load_protocol(protocol_file)
        params = _params(protocol, settings, v_max, x, y, z, f_min)
        result = render_handover(params, protocol.person, seed, out, protocol.robot)
    outcome = "succeeded" if result.success else f"failed: {result.failure}"
    console.print(f"Wrote {out} (the handover {outcome}).")
