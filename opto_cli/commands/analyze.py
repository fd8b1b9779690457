"""`opto analyze`: the paper's results from a folder of sessions.

The analysis (pandas, scipy, matplotlib) is imported inside the command, so that the rest of
the CLI starts without it.
"""

from __future__ import annotations

import contextlib
import textwrap
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich import box
from rich.cells import cell_len
from rich.console import Console
from rich.table import Table

from opto_cli import outfolder
from opto_cli.commands.common import (
    QuestionnairesOption,
    console,
    err_console,
    styled,
    user_errors,
)
from opto_cli.errors import OptoError
from opto_cli.questionnaire import Instruments, load_instruments

if TYPE_CHECKING:
    from opto_cli.analysis.report import Section
    from opto_cli.analysis.results import Results


class OutputFormat(StrEnum):
    table = "table"
    json = "json"


def register(app: typer.Typer) -> None:
    app.command("analyze")(analyze)


def analyze(
    data: Annotated[Path, typer.Argument(help="Folder of sessions, searched at any depth.")],
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="Write summary.csv, trials.csv, datapackage.json, stats.json, report.md and "
            "PNG figures here.",
        ),
    ] = None,
    spss: Annotated[
        bool, typer.Option("--spss", help="With --out: also trials.sav (SPSS, with labels).")
    ] = False,
    output: Annotated[
        OutputFormat,
        typer.Option("--format", help="table: rich tables; json: print stats.json to stdout."),
    ] = OutputFormat.table,
    skip_bad: Annotated[
        bool, typer.Option("--skip-bad", help="Leave malformed sessions out (and say which).")
    ] = False,
    include_pilot: Annotated[
        bool,
        typer.Option(
            "--include-pilot",
            help="Also analyse pilots (--pilot, simulated answers); a real session still wins.",
        ),
    ] = False,
    include_incomplete: Annotated[
        bool,
        typer.Option("--include-incomplete", help="Also analyse running, paused or aborted ones."),
    ] = False,
    participants: Annotated[
        str | None, typer.Option("--participants", help="Only these, comma-separated: P01,P02.")
    ] = None,
    use: Annotated[
        str | None,
        typer.Option(
            "--use",
            help="Which tuning of a participant tuned more than once: latest, first, or "
            "sessions such as P01/S1,P04/S3 (default: refuse, naming them).",
        ),
    ] = None,
    protocol: Annotated[
        Path | None,
        typer.Option(
            "--protocol", help="The protocol file the sessions ran under, if not where recorded."
        ),
    ] = None,
    participant: Annotated[
        str | None,
        typer.Option(
            "--participant",
            help="With --out: also draw this participant's tuning paths alone "
            "(tuning_paths_P07.png): both values of each comparison and the one chosen. "
            "Everyone is still analysed; --participants analyses only those.",
        ),
    ] = None,
    questionnaires: QuestionnairesOption = None,
    allow_mixed_protocols: Annotated[
        bool,
        typer.Option(
            "--allow-mixed-protocols",
            help="Analyse sessions of different protocols together if their parameters agree.",
        ),
    ] = False,
    with_pratt: Annotated[
        bool,
        typer.Option(
            "--pratt",
            help="Also give each signed-rank test under Pratt's zero method (zeros ranked), "
            "beside the report's (zeros dropped).",
        ),
    ] = False,
) -> None:
    """Compute the paper's Results section from every session under DATA.

    Success rate, comparisons and time per parameter, tuned values against the midpoint,
    evaluation scores, fluency before and after tuning, questionnaire scales and correlations.

    Example: opto analyze data/ --out results/
    """
    from opto_cli.analysis import load, report, results, select

    wanted = [p.strip() for p in participants.split(",") if p.strip()] if participants else None
    select.include_pilot.set(include_pilot)
    with user_errors():
        if out is not None:  # a user's own report.md or summary.csv there: refused, now
            extra = [f"tuning_paths_{participant}.png"] if participant is not None else []
            outfolder.check(out, [*report.output_names(spss=spss), *extra])
        instruments = _instruments(questionnaires)
        study = load.load_study(
            data,
            participants=wanted,
            include_incomplete=include_incomplete,
            skip_bad=skip_bad,
            protocol=protocol,
            allow_mixed_protocols=allow_mixed_protocols,
            instruments=instruments,
            use=select.parse_use(use),
        )
        if out is not None and study.objects:  # its figures are named by its objects
            mine = [f"tuning_paths_{participant}.png"] if participant is not None else []
            outfolder.check(out, report.object_figures(study.objects, mine))
        for s in study.skipped:
            _prose(err_console, f"Skipped {s.what}: {s.problem}")
        for entry in study.left_out:  # each with its reason
            _prose(err_console, f"Left out {entry}")
        if spss and out is None:
            raise OptoError("--spss writes into the --out folder", hint="Add --out DIR.")
        if participant is not None:
            if out is None:
                raise OptoError("--participant draws into the --out folder", hint="Add --out DIR.")
            if participant not in study.participants:
                ids = study.participants
                known = ", ".join(ids[:20]) + (f", … ({len(ids)} in all)" if len(ids) > 20 else "")
                raise OptoError(f"no participant {participant!r} in {data}; known: {known}")
        res = results.analyse(study)
        notes: list[str] = []
        written: list[Path] = []
        if out is not None:
            with outfolder.Staged(out) as stage:  # in place whole, or not at all
                files = report.write(
                    res, stage.folder, spss=spss, notes=notes, with_pratt=with_pratt
                )
                if participant is not None:
                    files += _participant_paths(res, stage.folder, participant, notes)
                written = stage.keep(files)
    if output is OutputFormat.json:
        typer.echo(report.stats_json(res.stats), nl=False)
    else:
        for section in report.report_sections(res, with_pratt):
            _print_section(section)
    if written:
        _prose(
            err_console,
            f"Wrote {len(written)} files to {out}: " + ", ".join(p.name for p in written),
        )
    for note in dict.fromkeys(notes):  # each once
        _prose(err_console, note)


def _participant_paths(
    res: Results, folder: Path, participant: str, notes: list[str]
) -> list[Path]:
    """`--participant`'s figures: one tuning path per object (each from its blocks alone), or
    one."""
    outfolder.quiet_matplotlib()
    from opto_cli.analysis import figures, report

    drawn = []
    with figures.warnings_as_notes(notes):
        for one in list(res.objects.values()) or [res]:
            name = report.figure_name(f"tuning_paths_{participant}.png", one.object)
            drawn.append(figures.tuning_paths(one, folder / name, participant=participant))
    return drawn


def _instruments(path: Path | None) -> Instruments | None:
    """The given instruments file; else the default one when installed (else none)."""
    if path is not None:
        return load_instruments(path)
    with contextlib.suppress(OptoError):
        return load_instruments()
    return None


def _prose(where: Console, text: str, style: str | None = None) -> None:
    """A note wrapped at the terminal's width between words; a word longer than a line (a path)
    stays whole on a line of its own, so it can be copied."""
    width = max(20, where.width)
    for line in text.splitlines() or [""]:
        wrapped = textwrap.fill(line, width, break_long_words=False, break_on_hyphens=False)
        where.print(wrapped, soft_wrap=True, style=style)


def _print_section(section: Section) -> None:
    if not section.columns:
        console.print(styled("[bold]{}[/]", section.title))
        for line in section.lines:
            _prose(console, line)
        console.print()
        return
    console.print(styled("[bold]{}[/]", section.title))
    for i, group in enumerate(column_groups(section, console.width)):
        if i:
            console.print()
        console.print(_table(section, group))
    for line in section.lines:
        _prose(console, line, style="dim")
    console.print()


def _table(section: Section, columns: list[int]) -> Table:
    """The section's table with these columns (its first, the row labels, always among them);
    every cell whole: a cell never wraps or is cut."""
    table = Table(
        box=box.SIMPLE_HEAD,
        pad_edge=False,
        collapse_padding=True,
        show_edge=False,
    )
    for i in columns:
        table.add_column(section.columns[i], justify="left" if i == 0 else "right", no_wrap=True)
    for row in section.rows:
        table.add_row(*(row[i] for i in columns))
    return table


def column_groups(section: Section, width: int) -> list[list[int]]:
    """The section's columns split into tables no wider than `width`, each beginning with the
    row labels (the first column): a table too wide for the terminal is split, never cut."""
    widths = _column_widths(section)
    groups: list[list[int]] = []
    current: list[int] = [0]
    natural = widths[0]  # of `current`
    for i in range(1, len(section.columns)):
        # each column before the last has a cell of padding at its right and a divider after
        if len(current) > 1 and natural + 2 + widths[i] > width:
            groups.append(current)
            current = [0, i]
            natural = widths[0] + 2 + widths[i]
        else:
            current = [*current, i]
            natural += 2 + widths[i]
    groups.append(current)
    return groups


def _column_widths(section: Section) -> list[int]:
    """Each column's widest cell (its header included) in terminal cells, as rich measures the
    text it renders from it (markup and emoji codes replaced): what `_table` gives the column
    when nothing is shrunk, without building and measuring a table per trial grouping."""
    widths = [_cell_width(title) for title in section.columns]
    for row in section.rows:
        for i, cell in enumerate(row):
            w = _cell_width(cell)
            if w > widths[i]:
                widths[i] = w
    return widths


def _cell_width(cell: str) -> int:
    """A cell's widest line as rich renders the text (only `[` starts markup, `:` an emoji)."""
    if "[" in cell or ":" in cell:
        cell = console.render_str(cell, highlight=False).plain
    return max((cell_len(line) for line in cell.splitlines()), default=0)
