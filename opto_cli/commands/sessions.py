"""`opto sessions`: the participants and sessions in a data folder, at a glance.

A module of its own so that listing a folder imports only storage and the listing, not the
session machinery `opto run` needs (nor the protocol loader: storage names it as a type only),
and no rich: the table is drawn by `boxes` (rich's SIMPLE_HEAD look, statuses in colour at a
terminal), so that the listing starts within 1.3x a minimal typer app (bench/bench_startup.py).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from opto_cli.commands import boxes
from opto_cli.commands.common import user_errors, visible
from opto_cli.session import listing


def register(app: typer.Typer) -> None:
    app.command("sessions")(list_sessions)


def list_sessions(
    data: Annotated[Path, typer.Argument(help="Data folder.")] = Path("data"),
) -> None:
    """A table of participants and sessions: status, handovers, pairs, minutes, who answered.

    The status carries an unfinished session's phase; handovers, how many failed; pairs, the
    comparisons answered so far (an evaluation session's trials); min, the minutes at the
    console over all runs (pauses left out); answers, who answered; pilot, whether the session
    is a pilot.

    Example: opto sessions data/
    """
    with user_errors():
        rows = listing.overview(data)
    if not rows:
        typer.echo(visible(f"No sessions under {data}."))
        return
    colour = boxes.wants_colour(sys.stdout)
    # the title on its own line: a long path wraps there, never widening the table
    title = visible(f"Sessions in {data} (updated: UTC)")
    typer.echo(boxes.paint(title, "italic") if colour else title, color=colour)
    # Whole headers at 80 columns: the failed count rides in the handovers cell, an unfinished
    # session's phase in its status cell, "pairs" are the comparisons answered, and a cell
    # (never a header) wraps when the terminal is narrow.
    headers = [
        *("participant", "session", "status", "handovers", "pairs", "min", "answers"),
        *("pilot", "updated"),
    ]
    numbers = ("handovers", "pairs", "min")
    whole = ("participant", "session", "min", "answers", "pilot", "updated")
    table = [
        (
            row.participant,
            row.session if row.kind == "full" else f"{row.session} {row.kind[:4]}",
            _status(row.status, row.phase) if not row.problem else ("unreadable", "red"),
            str(row.handovers) + (f" ({row.failed} failed)" if row.failed else ""),
            str(row.pairs),
            _session_minutes(row.seconds),
            row.answers,
            "yes" if row.pilot else "",
            row.updated[5:16].replace("T", " "),
        )
        for row in rows
    ]
    drawn = boxes.draw(
        headers,
        table,
        justify=[boxes.RIGHT if h in numbers else boxes.LEFT for h in headers],
        box=boxes.SIMPLE,
        keep=[i for i, h in enumerate(headers) if h in whole],
        whole_headers=True,
        colour=colour,
    )
    typer.echo(drawn, color=colour)
    for row in rows:
        if row.problem:
            typer.echo(visible(f"{row.participant}/{row.session} unreadable: {row.problem}"))


def _session_minutes(seconds: float) -> str:
    """`opto sessions`' min column: minutes at the console over all runs (`<1`, or blank)."""
    if not seconds:
        return ""
    return "<1" if seconds < 30 else str(round(seconds / 60))


def _status(status: str, phase: str = "") -> tuple[str, str]:
    """`complete`, or an unfinished session's status with its phase: `paused (tuning)`, and the
    colour the status is shown in."""
    colour = {"complete": "green", "paused": "yellow", "running": "cyan", "aborted": "red"}
    shown = status + (f" ({phase})" if phase and phase not in ("-", "done") else "")
    return shown, colour.get(status, "white")
