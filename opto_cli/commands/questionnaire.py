"""`opto questionnaire`: enter questionnaire scores at the prompt, or import a survey export."""

from __future__ import annotations

from collections import Counter
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from opto_cli import storage
from opto_cli.commands.common import DataOption, QuestionnairesOption, console, user_errors
from opto_cli.errors import OptoError
from opto_cli.questionnaire import (
    Answer,
    Instrument,
    Instruments,
    load_instruments,
    parse_import,
    parse_score,
    storage_rows,
)


class When(StrEnum):
    pre = "pre"
    post = "post"


def register(app: typer.Typer) -> None:
    app.command("questionnaire")(questionnaire)


def questionnaire(
    participant: Annotated[
        str | None, typer.Option("--participant", help="Whose answers to enter, e.g. P07.")
    ] = None,
    when: Annotated[
        When | None, typer.Option("--when", help="pre: TAP, NARS; post: the others.")
    ] = None,
    import_file: Annotated[
        Path | None,
        typer.Option(
            "--import", help="A survey export (CSV: participant, instrument, item, score)."
        ),
    ] = None,
    instrument: Annotated[
        str | None, typer.Option("--instrument", help="Enter only this instrument, e.g. tam.")
    ] = None,
    data: DataOption = Path("data"),
    questionnaires: QuestionnairesOption = None,
) -> None:
    """Enter a participant's questionnaire scores item by item, or import a survey export.

    At the prompt, an answer outside the instrument's scale or not a whole number is asked
    again; each instrument is saved to DATA/<participant>/questionnaires.csv as soon as it is
    complete. `--import` checks every row first and saves nothing from a file with a mistake.
    `opto analyze` scores them.

    Example: opto questionnaire --participant P07 --when post
    """
    with user_errors():
        instruments = load_instruments(questionnaires)
        if import_file is not None:
            if participant or when or instrument:
                raise OptoError(
                    "--import takes the participants and instruments from the file",
                    hint="Drop --participant, --when and --instrument, or drop --import.",
                )
            _import(import_file, instruments, data)
            return
        if participant is None or when is None:
            raise OptoError(
                "give --participant and --when (or --import FILE.csv)",
                hint="For example: opto questionnaire --participant P07 --when post",
            )
        storage.check_participant_id(participant)
        chosen = _instruments_for(instruments, when.value, instrument)
    _prompt(chosen, participant, data)


def _instruments_for(instruments: Instruments, when: str, name: str | None) -> list[Instrument]:
    if name is None:
        found = instruments.for_when(when)
        if not found:
            raise OptoError(f"no instrument is given {when} in {instruments.path}")
        return found
    inst = instruments.get(name)
    if inst is None:
        raise OptoError(
            f"unknown instrument {name!r}; expected one of {', '.join(instruments.instruments)}"
        )
    if inst.when != when:
        raise OptoError(f"{name} is a {inst.when} questionnaire, not {when}")
    return [inst]


def _prompt(chosen: list[Instrument], participant: str, data: Path) -> None:
    folder = storage.participant_folder(data, participant)
    for inst in chosen:
        console.print(
            f"[bold]{inst.title}[/] ({len(inst.items)} items, {inst.range_text()})", soft_wrap=True
        )
        answers: list[Answer] = []
        for n, item in enumerate(inst.items, start=1):
            note = " (reverse scored)" if item.reverse else ""
            question = (
                f"  {n}/{len(inst.items)} {item.id}: {item.label}{note} [{inst.range_text()}]"
            )
            while True:
                text = typer.prompt(question, prompt_suffix=" ")
                try:
                    score = parse_score(text, inst)
                except ValueError as exc:
                    console.print(f"  [red]{exc}[/]; asked again.", soft_wrap=True)
                    continue
                break
            answers.append(Answer(participant, inst.when, inst.name, item.id, score))
        path = storage.append_questionnaire(folder, storage_rows(answers, "prompt"))
        console.print(f"Saved {len(answers)} {inst.name} answers to {path}.")


def _import(path: Path, instruments: Instruments, data: Path) -> None:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise OptoError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise OptoError(f"{path}: cannot be read ({exc})") from None
    answers = parse_import(text, instruments, str(path))
    per_participant = Counter(a.participant for a in answers)
    # all or nothing: every participant's folder is checked before any row is written
    folders = {p: storage.participant_folder(data, p) for p in sorted(per_participant)}
    for participant, folder in folders.items():
        mine = [a for a in answers if a.participant == participant]
        storage.append_questionnaire(folder, storage_rows(mine, "import"))
    console.print(
        f"Imported {len(answers)} answers for {len(per_participant)} participant(s): "
        + ", ".join(f"{p} ({n})" for p, n in sorted(per_participant.items()))
    )
