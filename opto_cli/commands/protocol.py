"""`opto protocol`: check, summarise and walk a study protocol without a robot.

None of them imports rich: `show` and `trace` draw their tables with `boxes` (rich's look in
plain text), so that all three start within 1.3x a minimal typer app (bench/bench_startup.py);
`trace` imports the walk when it runs.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, ClassVar

import typer

from opto_cli import algorithm
from opto_cli.cli import LazyFamily
from opto_cli.commands import boxes
from opto_cli.commands.common import ProtocolOption, user_errors, visible
from opto_cli.decimals import fmt
from opto_cli.protocol import Protocol, load_protocol

Ranges = dict[str, tuple[int, int]]
"""Each tuned parameter's fewest and most comparisons (`Protocol.comparison_range`)."""


def register(app: typer.Typer) -> None:
    group = typer.Typer(
        name="protocol",
        help="Check, summarise and walk a study protocol (no robot needed).",
        no_args_is_help=True,
        cls=ProtocolFamily,
    )
    app.add_typer(group)


def validate(
    file: Annotated[
        Path | None, typer.Argument(help="Protocol file (default: protocols/handover.toml).")
    ] = None,
) -> None:
    """Check a protocol file: a one-line OK, or the error with its key (exit 2).

    Besides the paper's tables, a protocol may declare what is handed over: `\\[objects.NAME]`
    (mass in kg and size = \\[x, y, z] in m as decimal strings, the description the experimenter
    is shown, and the simulated participant's ideal_shift per parameter) and `\\[blocks]`
    (objects = the object of each block, each block the whole protocol; order = "fixed" or
    "counterbalanced" by the participant's number). `\\[oa.groups.NAME]` (parameters = a list
    of two or more, next to each other in oa.order; optional max_comparisons, max_rejections,
    scale) tunes its parameters together by the stochastic reading.

    Example: opto protocol validate protocols/objects.toml
    """
    with user_errors():
        protocol = load_protocol(file)
    typer.echo(
        visible(
            f"OK {protocol.path}: {protocol.name}, {len(protocol.order)} parameters "
            f"({', '.join(protocol.order)}), reading {protocol.reading}, "
            + "".join(
                f"group {g} ({', '.join(s.group)}) together, " for g, s in protocol.groups.items()
            )
            + f"sha256 {protocol.sha256[:12]}"
        )
    )


def show(
    file: Annotated[
        Path | None, typer.Argument(help="Protocol file (default: protocols/handover.toml).")
    ] = None,
) -> None:
    """The parameters and phases of a protocol, with how many handovers each phase takes.

    Example: opto protocol show
    """
    with user_errors():
        protocol = load_protocol(file)
    ranges = {name: protocol.comparison_range(name) for name in protocol.steps}
    width = boxes.terminal_width()
    lines = [
        visible(f"{protocol.title}  ({protocol.path}, sha256 {protocol.sha256[:12]})"),
        _parameter_table(protocol, ranges, width),
        *_controls_lines(protocol),
        "Read aloud (what the experimenter tells the participant is tuned):",
        *(
            visible(f"  {protocol.parameters[name].label}: {protocol.parameters[name].say}")
            for name in protocol.order
        ),
        _phase_table(protocol, ranges, width),
        *_object_lines(protocol),
    ]
    typer.echo("\n".join(lines))


def _object_lines(protocol: Protocol) -> list[str]:
    """The objects and the order of their blocks (nothing for a protocol without objects)."""
    if protocol.blocks is None:
        return []
    order = (
        "in this order for every participant"
        if protocol.blocks.order == "fixed"
        else "counterbalanced: the order turned by the participant's number (P01 as listed)"
    )
    return [
        visible(
            f"Blocks: the phases above once per object, {len(protocol.blocks.objects)} in all "
            f"({', '.join(protocol.blocks.objects)}), {order}"
        ),
        *(visible(f"  Object {held.describe()}") for held in protocol.objects.values()),
    ]


def trace_command(
    parameter: Annotated[str, typer.Argument(help="Parameter to walk, e.g. v_max.")],
    protocol_file: ProtocolOption = None,
    reading: Annotated[
        str | None,
        typer.Option(
            help=f"OA reading: {', '.join(algorithm.READINGS)} (default: the protocol's)."
        ),
    ] = None,
    choices: Annotated[
        str | None,
        typer.Option(help="The choices, comma-separated: 1,2,0,1,... (0: no preference)"),
    ] = None,
    ideal: Annotated[
        str | None,
        typer.Option(help="Answer as a participant who prefers the value nearer this one."),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Walk the OA for one parameter: each pair shown, the choice, the tuned value, the stop reason.

    Give either --choices or --ideal (ties go to the option shown first).

    Example: opto protocol trace v_max --ideal 0.2 --reading printed
    """
    from opto_cli.algorithm import trace

    with user_errors():
        protocol = load_protocol(protocol_file)
        walk = trace.trace(protocol, parameter, reading=reading, choices=choices, ideal=ideal)
    if as_json:
        import json

        typer.echo(json.dumps(walk.to_json()))
        return
    p = protocol.parameters[walk.parameter]
    rows = [
        (
            str(i),
            fmt(c.option_1),
            fmt(c.option_2),
            str(c.choice),
            "no preference" if c.chosen is None else fmt(c.chosen),
        )
        for i, c in enumerate(walk.state.history, start=1)
    ]
    state = walk.state
    typer.echo(
        boxes.draw(
            ("#", "option 1", "option 2", "choice", "chosen"),
            rows,
            justify=(boxes.RIGHT, boxes.RIGHT, boxes.RIGHT, boxes.CENTER, boxes.RIGHT),
            title=f"{p.label} ({walk.parameter}, {p.describe()}), reading {walk.reading}",
        )
    )
    typer.echo(
        visible(
            f"tuned {walk.parameter} = {fmt(state.result)} {p.unit} after {state.comparisons} "
            f"comparisons ({state.stop_reason})"
        )
    )


class ProtocolFamily(LazyFamily):
    """`opto protocol`: its subcommands, each built when it is asked for."""

    members: ClassVar[dict[str, Callable[..., Any]]] = {
        "validate": validate,
        "show": show,
        "trace": trace_command,
    }


def _controls_lines(protocol: Protocol) -> list[str]:
    """Which robot control each parameter sets and which run at the robot's defaults; nothing
    when every parameter is the control of its name and every such control is set (the
    paper's). A control whose default is a `[robot]` setting (`release_delay`, `retract_speed`
    at move_speed) is not listed: it runs at that setting, as before it was a control."""
    from opto_cli.robot.controls import CONTROLS

    bound = [f"{n} sets {p.control}" for n, p in protocol.parameters.items() if p.control != n]
    unset = [
        f"{name} {c.default:g} {c.unit}"
        for name, c in CONTROLS.items()
        if not c.setting and protocol.parameter_of(name) is None
    ]
    lines = []
    if bound:
        lines.append(visible("Robot controls: " + ", ".join(bound)))
    if unset:
        lines.append(
            visible("At the robot's defaults (no parameter sets them): " + ", ".join(unset))
        )
    return lines


def _parameter_table(protocol: Protocol, ranges: Ranges, width: int) -> str:
    names = list(protocol.order) + [n for n in protocol.parameters if n not in protocol.order]
    rows = []
    for name in names:
        p = protocol.parameters[name]
        group = protocol.group_of(name)
        lo, hi = ranges.get(group or name, (0, 0))
        tuned = span(lo, hi) + (f" ({group}, together)" if group else "")
        rows.append(
            (
                name,
                p.label,
                fmt(p.minimum),
                fmt(p.step),
                fmt(p.maximum),
                p.unit,
                fmt(p.practice),
                tuned if name in protocol.order else "not tuned",
            )
        )
    right, left = boxes.RIGHT, boxes.LEFT
    return boxes.draw(
        ("parameter", "label", "min", "step", "max", "unit", "practice", "comparisons"),
        rows,
        justify=(left, left, right, right, right, left, left, left),
        title="Parameters, in tuning order",
        width=width,
    )


def span(low: int, high: int) -> str:
    """`4` or `3–5`: a count that can vary, shown as a range only when it does."""
    return str(low) if low == high else f"{low}–{high}"


def _phase_table(protocol: Protocol, ranges: Ranges, width: int) -> str:
    lo = sum(ranges[n][0] for n in protocol.steps)
    hi = sum(ranges[n][1] for n in protocol.steps)
    tuned = ", ".join(
        f"{n} ({'+'.join(protocol.groups[n].group)}, stochastic)" if n in protocol.groups else n
        for n in protocol.steps
    )
    trials = len(protocol.evaluation.trials)
    moves = ", ".join(f"{t.parameter} {fmt(t.steps)} steps" for t in protocol.evaluation.trials)
    rows = [
        ("practice", "before tuning, at the fixed practice values", str(protocol.practice_before)),
        (
            "tuning",
            f"OA ({protocol.reading}), {tuned}; 2 per comparison, {span(lo, hi)} comparisons",
            span(2 * lo, 2 * hi),
        ),
        ("practice", "after tuning, at the tuned values", str(protocol.practice_after)),
        (
            "evaluation",
            f"{trials} trials: tuned vs one parameter moved ({moves})",
            str(2 * trials),
        ),
    ]
    fixed = protocol.practice_before + protocol.practice_after + 2 * trials
    return boxes.draw(
        ("phase", "what", "handovers"),
        rows,
        justify=(boxes.LEFT, boxes.LEFT, boxes.RIGHT),
        title=(
            f"Phases: {span(fixed + 2 * lo, fixed + 2 * hi)} handovers in all, for a participant "
            "who answers consistently (failed handovers are repeated on top)"
        ),
        width=width,
    )
