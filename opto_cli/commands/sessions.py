"""`opto sessions`: the participants and sessions in a data folder, at a glance.

A module of its own so that listing a folder imports only storage and the listing, not the
session machinery `opto run` needs (nor the protocol loader: storage names it as a type only);
rich's tables are imported once there is a session to list.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from opto_cli import sessions
from opto_cli.commands import common
from opto_cli.commands.common import as_text, cells, styled, user_errors

if TYPE_CHECKING:
    from rich.text import Text


def register(app: typer.Typer) -> None:
    app.command("sessions")(list_sessions)


def list_sessions(
    data: Annotated[Path, typer.Argument(help="Data folder.")] = Path("data"),
) -> None:
    """A table of participants and sessions: status, handovers, pairs, minutes, who answered.

    The status carries an unfinished session's phase; handovers, how many failed; pairs, the
    comparisons answered so far; min, the minutes at the console over all runs (pauses left
    out); answers, who answered; pilot, whether the session is a pilot.

    Example: opto sessions data/
    """

    with user_errors():
        rows = sessions.overview(data)
    console = common.console
    if not rows:
        console.print(as_text(f"No sessions under {data}."))
        return
    from rich import box
    from rich.table import Table

    # the title on its own line: a long path wraps there, never widening the table
    console.print(as_text(f"Sessions in {data} (updated: UTC)", style="italic"), soft_wrap=True)
    table = Table(
        box=box.SIMPLE_HEAD,
        show_edge=False,
        pad_edge=False,
        padding=0,
    )
    # Whole headers at 80 columns: the failed count rides in the handovers cell, an unfinished
    # session's phase in its status cell, "pairs" are the comparisons answered, and a cell
    # (never a header) wraps when the terminal is narrow.
    numbers = ("handovers", "pairs", "min")
    for col in (
        "participant",
        "session",
        "status",
        *numbers,
        "answers",
        "pilot",
        "updated",
    ):
        table.add_column(
            col,
            justify="right" if col in numbers else "left",
            no_wrap=col in ("participant", "session", "min", "answers", "pilot", "updated"),
            min_width=len(col),
        )
    for row in rows:
        handovers = str(row.handovers) + (f" ({row.failed} failed)" if row.failed else "")
        table.add_row(
            *cells(
                row.participant,
                row.session if row.kind == "full" else f"{row.session} {row.kind[:4]}",
                _status(row.status, row.phase) if not row.problem else styled("[red]unreadable[/]"),
                handovers,
                str(row.comparisons),
                _session_minutes(row.seconds),
                row.answers,
                "yes" if row.pilot else "",
                row.updated[5:16].replace("T", " "),
            )
        )
    console.print(table)
    for row in rows:
        if row.problem:
            console.print(as_text(f"{row.participant}/{row.session} unreadable: {row.problem}"))


def _session_minutes(seconds: float) -> str:
    """`opto sessions`' min column: minutes at the console over all runs (`<1`, or blank)."""
    if not seconds:
        return ""
    return "<1" if seconds < 30 else str(round(seconds / 60))


def _status(status: str, phase: str = "") -> Text:
    """`complete`, or an unfinished session's status with its phase: `paused (tuning)`."""

    colour = {"complete": "green", "paused": "yellow", "running": "cyan", "aborted": "red"}
    text = as_text(status, style=colour.get(status, "white"))
    if phase and phase not in ("-", "done"):
        text.append(f" ({phase})")
    return text
