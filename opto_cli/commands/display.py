"""What the experimenter sees during a session: the rich console behind `display.Display`."""

from __future__ import annotations

from collections.abc import Mapping
from decimal import Decimal

from rich.console import Console
from rich.markup import escape
from rich.progress_bar import ProgressBar
from rich.table import Table

from opto_cli.decimals import fmt
from opto_cli.display import SessionStart
from opto_cli.plan import AskOwn, AskPair, RunHandover
from opto_cli.protocol import Protocol
from opto_cli.robot.types import HandoverResult

PHASE_TITLES = {
    "practice_before": "Practice before tuning",
    "tuning": "Tuning",
    "practice_after": "Practice at the tuned values",
    "evaluation": "Evaluation",
    "done": "Done",
}


class RichDisplay:
    """The experimenter's console: phase, parameter in lay words, which handover, progress."""

    def __init__(self, console: Console) -> None:
        self.console = console
        self._parameter: str | None = None
        self._last_choice = "none yet"

    def start(self, start: SessionStart) -> None:
        self.console.print(
            f"opto {start.version} · participant [bold]{escape(start.participant)}[/] · session "
            f"{start.session} ({'resumed' if start.resumed else 'new'}) · protocol "
            f"{escape(start.protocol)} · answers: {start.answers} · seed {start.seed}"
        )
        if start.source_session:
            self.console.print(
                f"Evaluating the tuned values of session {start.source_session}, the "
                "participant's latest completed tuning."
            )

    def phase(self, phase: str, protocol: Protocol) -> None:
        self._parameter = None
        title = PHASE_TITLES.get(phase, phase)
        detail = {
            "practice_before": f"{protocol.practice_before} handovers at the fixed practice values",
            "tuning": f"the OA on {', '.join(protocol.order)}, two handovers per comparison",
            "practice_after": f"{protocol.practice_after} handovers at the tuned values",
            "evaluation": f"{len(protocol.evaluation.trials)} trials: which handover is their own?",
            "done": "",
        }.get(phase, "")
        self.console.rule(f"[bold]{title}[/]" + (f" · {escape(detail)}" if detail else ""))

    def handover(self, step: RunHandover, protocol: Protocol) -> None:
        key = step.key
        if key.phase == "tuning" and key.parameter != self._parameter:
            self._parameter = key.parameter
            self._last_choice = "none yet"
            p = protocol.parameters[key.parameter]
            self.console.print(
                f"[bold]{escape(p.label)}[/] ({key.parameter}, {escape(p.describe())}). "
                f'Read aloud: "We are now tuning {escape(p.say)}."'
            )
        if key.phase.startswith("practice"):
            total = (
                protocol.practice_before
                if key.phase == "practice_before"
                else protocol.practice_after
            )
            what = f"handover {key.trial} of {total}"
        else:
            what = f"handover {key.slot} of 2"
            if step.again:
                what += " (shown again)"
        if key.phase in ("tuning", "evaluation"):
            p = protocol.parameters[key.parameter]
            what += f": {p.label.lower()} {fmt(step.values[key.parameter])} {p.unit}"
        self.console.print(f"  Robot moving · {escape(what)} …", end="")

    def handover_done(self, step: RunHandover, result: HandoverResult) -> None:
        if result.success:
            self.console.print(f" [green]ok[/] ({result.duration:.1f} s)")
        else:
            self.console.print(f" [bold red]failed: {result.failure}[/] ({result.duration:.1f} s)")

    def ask_pair(self, question: AskPair, protocol: Protocol, progress: tuple[int, int]) -> None:
        p = protocol.parameters[question.parameter]
        self._progress(progress)
        unit = escape(p.unit)
        self.console.print(
            f"  {escape(p.label)} comparison {question.comparison}: "
            f"[bold]1[/] = {fmt(question.option_1)} {unit}, "
            f"[bold]2[/] = {fmt(question.option_2)} {unit}   "
            f"(last choice: {escape(self._last_choice)})"
        )

    def ask_own(self, question: AskOwn, protocol: Protocol, progress: tuple[int, int]) -> None:
        self._progress(progress)
        self.console.print(
            f"  Evaluation trial {question.trial.number} of {len(protocol.evaluation.trials)}: "
            "one of the two was the participant's own tuned handover."
        )

    def choice(self, text: str) -> None:
        self._last_choice = text

    def note(self, text: str) -> None:
        self.console.print(f"  {text}", markup=False)

    def tuned(self, parameter: str, value: Decimal, comparisons: int, reason: str) -> None:
        self.console.print(
            f"  [bold green]Tuned {parameter} = {fmt(value)}[/] after {comparisons} comparisons "
            f"({reason})"
        )

    def _progress(self, progress: tuple[int, int]) -> None:
        done, total = progress
        grid = Table.grid(padding=(0, 1))
        grid.add_row(
            "  Session",
            ProgressBar(total=max(total, done, 1), completed=done, width=30),
            f"{done}/~{max(total, done)} handovers",
        )
        self.console.print(grid)


def summary_table(values: Mapping[str, Decimal], protocol: Protocol) -> Table:
    table = Table(title="Tuned handover", title_justify="left")
    table.add_column("parameter")
    table.add_column("value", justify="right")
    table.add_column("unit")
    for name, value in values.items():
        p = protocol.parameters[name]
        table.add_row(f"{escape(p.label)} ({name})", fmt(value), escape(p.unit))
    return table
