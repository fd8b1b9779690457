"""`opto questionnaire`: enter questionnaire scores at the prompt, or import a survey export."""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from opto_cli.commands.common import (
    DataOption,
    QuestionnairesOption,
    console,
    styled,
    user_errors,
    whole_lines,
)
from opto_cli.errors import OptoError
from opto_cli.limits import IMPORT_BYTES, UnreadableError, read_input
from opto_cli.questionnaire import (
    Answer,
    Instrument,
    Instruments,
    Item,
    already_recorded,
    latest_scores,
    load_instruments,
    parse_score,
    read_import,
    refuse_import,
    scale_problems,
    standing_scores,
    storage_rows,
)
from opto_cli.session import storage
from opto_cli.vocab import QUESTIONNAIRE_FILE, SCALES_FILE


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
            "--import",
            help="A survey export (CSV: participant, instrument, item, score[, when]).",
        ),
    ] = None,
    instrument: Annotated[
        str | None, typer.Option("--instrument", help="Enter only this instrument, e.g. tam.")
    ] = None,
    again: Annotated[
        bool,
        typer.Option("--again", help="Ask every item, also those already answered."),
    ] = False,
    create: Annotated[
        bool,
        typer.Option(
            "--create", help="With --import: make the folders of participants not yet in DATA."
        ),
    ] = False,
    data: DataOption = Path("data"),
    questionnaires: QuestionnairesOption = None,
) -> None:
    """Enter a participant's questionnaire scores item by item, or import a survey export.

    At the prompt, each answer is saved to DATA/<participant>/questionnaires.csv as it is
    typed; an answer outside the instrument's scale or not a whole number is asked again, and
    `b` goes back one item. After Ctrl-C, the same command continues at the first unanswered
    item (items already answered are skipped; `--again` asks them all again; a re-entered item
    is a new row, the latest counts). `--import` checks every row first, saves nothing from a
    file with a mistake, refuses participants with no folder unless `--create`, and skips rows
    already recorded. `opto analyze` scores them.

    Example: opto questionnaire --participant P07 --when post
    """
    with user_errors():
        instruments = load_instruments(questionnaires)
        if import_file is not None:
            if participant or when or instrument or again:
                raise OptoError(
                    "--import takes the participants and instruments from the file",
                    hint="Drop --participant, --when, --instrument and --again, or drop --import.",
                )
            _import(import_file, instruments, data, create)
            return
        if create:
            raise OptoError(
                "--create goes with --import (entering at the prompt makes the folder)",
                hint="Drop --create.",
            )
        if participant is None or when is None:
            raise OptoError(
                "give --participant and --when (or --import FILE.csv)",
                hint="For example: opto questionnaire --participant P07 --when post",
            )
        storage.check_participant_id(participant)
        chosen = _instruments_for(instruments, when.value, instrument)
        _refuse_changed_scales(storage.participant_folder(data, participant), chosen, instruments)
        _prompt(chosen, participant, when.value, data, again)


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
        raise OptoError(f"{inst.name} is a {inst.when} questionnaire, not {when}")
    return [inst]


def _ask(question: str) -> str:
    """One typed answer (the tests replace this to interrupt at an item), as typed:
    `value_proc=str` is what typer's own coercion of a `str` gives, without the pydantic it
    imports for it (~0.1 CPU s of the command's start)."""
    return str(typer.prompt(question, prompt_suffix=" ", value_proc=str))


def _prompt(chosen: list[Instrument], participant: str, when: str, data: Path, again: bool) -> None:
    """Ask every unanswered item, saving each answer as it is typed."""
    folder = storage.participant_folder(data, participant)
    done = {} if again else latest_scores(storage.read_questionnaire(folder), when)
    positions = [(inst, item) for inst in chosen for item in inst.items]
    for inst in chosen:
        answered = [i for i in inst.items if (inst.name, i.id) in done]
        if len(answered) == len(inst.items):
            console.print(f"{inst.name}: all {len(inst.items)} items already answered, skipped")
        elif answered:
            console.print(
                f"{inst.name}: {len(answered)} of {len(inst.items)} items already answered, "
                f"skipped ({', '.join(i.id for i in answered)})",
                soft_wrap=whole_lines(console),
            )

    def first_open(start: int = 0) -> int:
        return next(
            (n for n in range(start, len(positions)) if _key(positions[n]) not in done),
            len(positions),
        )

    at = first_open()
    if at == len(positions):
        console.print(f"Nothing left to ask {participant} ({when}); --again asks every item again.")
        return
    furthest, shown = at, None
    this_run: dict[tuple[str, str], int] = {}  # per item: answers saved in this run
    path = folder / QUESTIONNAIRE_FILE
    while at < len(positions):
        inst, item = positions[at]
        if inst is not shown:
            console.print(
                styled(
                    "[bold]{}[/] ({} items, {}; b = back one item)",
                    inst.title,
                    len(inst.items),
                    inst.range_text(),
                ),
                soft_wrap=whole_lines(console),
            )
            shown = inst
        number = inst.items.index(item) + 1
        was = done.get(_key(positions[at]))
        question = "  " + inst.question(number, item) + (f" (was {was})" if was else "")
        try:
            text = _ask(question)
        except (KeyboardInterrupt, EOFError, typer.Abort):
            rest = first_open()
            left_inst, left_item = positions[rest] if rest < len(positions) else (inst, item)
            console.print(
                f"\nStopped. {_saved(this_run)}; rerun to continue at item "
                f"{left_inst.items.index(left_item) + 1} of {left_inst.name} ({left_item.id}).",
                soft_wrap=whole_lines(console),
            )
            raise typer.Exit(130) from None
        if text.strip().casefold() == "b":
            if at == 0:
                console.print(styled("  [yellow]this is the first item[/]; asked again."))
            else:
                at -= 1
            continue
        try:
            score = parse_score(text, inst)
        except ValueError as exc:
            console.print(styled("  [red]{}[/]; asked again.", exc), soft_wrap=whole_lines(console))
            continue
        answer = Answer(participant, inst.when, inst.name, item.id, score)
        storage.record_scales(folder, {inst.name: inst.scale()})  # first: what it is given on
        path = storage.append_questionnaire(folder, storage_rows([answer], "prompt"))
        this_run[_key(positions[at])] = this_run.get(_key(positions[at]), 0) + 1
        done[_key(positions[at])] = str(score)
        at += 1
        if at > furthest:  # moving on: skip what was answered before this run
            at = first_open(at)
            furthest = at
    console.print(f"{_saved(this_run)}, to {path}.")


def _refuse_changed_scales(
    folder: Path, chosen: list[Instrument], instruments: Instruments
) -> None:
    """OptoError, before anything is asked, when one of these instruments' scores were given
    on another scale than its file has now (new scores would mix two scales)."""
    names = {i.name for i in chosen}
    recorded = {n: s for n, s in storage.read_scales(folder).items() if n in names}
    problems = scale_problems(folder / SCALES_FILE, recorded, instruments)
    if problems:
        raise OptoError("; ".join(problems), hint=SCALE_HINT)


SCALE_HINT = (
    "Pass --questionnaires with the instruments file those scores were given on, or give "
    "this scale another instrument name."
)


def _saved(answered: Mapping[tuple[str, str], int]) -> str:
    """`Saved 10 answers` (one per item), and how many items were answered again after `b`:
    every answer is a row of the file; the item's last one counts."""
    again = sum(n - 1 for n in answered.values())
    items = len(answered)
    text = f"Saved {items} answer{'s' * (items != 1)}"
    if again:
        text += f" ({again} changed after going back: each kept in the file, the last counts)"
    return text


def _key(position: tuple[Instrument, Item]) -> tuple[str, str]:
    return position[0].name, position[1].id


def _import(path: Path, instruments: Instruments, data: Path, create: bool) -> None:
    try:
        text = read_input(path, IMPORT_BYTES).decode("utf-8-sig")
    except UnreadableError as exc:
        raise OptoError(f"{path}: {exc.reason}") from None
    except UnicodeDecodeError:
        raise OptoError(
            f"{path}: is not UTF-8 text", hint="Export the survey as UTF-8 CSV."
        ) from None
    read = read_import(text, instruments, str(path))
    answers, problems = read.answers, read.problems
    per_participant = Counter(a.participant for a in answers)
    # all or nothing: every participant's folder is checked before any row is written, and
    # every problem of the file and the folders is told at once (not one round at a time)
    folders: dict[str, Path] = {}
    for p in sorted(per_participant):
        try:
            folders[p] = storage.participant_folder(data, p)
        except OptoError as exc:
            problems.append(f"{path}: {exc.message}")
    unknown = [p for p, folder in folders.items() if not folder.is_dir()]
    if unknown and not create:
        problems.append(
            f"{path}: no participant folder in {data} for {', '.join(unknown)} (check the ids "
            "and --data, or pass --create to make their folders)"
        )
    refuse_import(problems, read.hint(instruments))
    if not answers:
        raise OptoError(f"{path}: no rows to import")
    new: dict[str, list[Answer]] = {}
    skipped = changed = 0
    # what is recorded is read and what is new appended under one lock: concurrent imports
    # of one file record it once
    for participant, folder in folders.items():  # told with the file's other problems
        names = {a.instrument for a in answers if a.participant == participant}
        try:
            given = {n: s for n, s in storage.read_scales(folder).items() if n in names}
        except OptoError as exc:
            problems.append(exc.message)
            continue
        problems += scale_problems(folder / SCALES_FILE, given, instruments)
    refuse_import(problems, read.hint(instruments))
    with storage.import_lock(data):
        for participant, folder in folders.items():
            mine = [a for a in answers if a.participant == participant]
            rows = storage.read_questionnaire(folder)
            seen = already_recorded(mine, rows)
            new[participant] = [a for a, old in zip(mine, seen, strict=True) if not old]
            standing = standing_scores(rows)
            changed += sum((a.when, a.instrument, a.item) in standing for a in new[participant])
            skipped += sum(seen)
        storage.append_questionnaires(
            {
                folders[p]: storage_rows(rows_new, "import")
                for p, rows_new in new.items()
                if rows_new
            },
            {  # what the scores are given on, recorded first
                folders[p]: {
                    a.instrument: instruments.instruments[a.instrument].scale() for a in rows_new
                }
                for p, rows_new in new.items()
            },
        )
    recorded = {p: len(rows) for p, rows in new.items() if rows}
    if recorded:
        console.print(
            f"Imported {sum(recorded.values())} answers for {len(recorded)} participant(s): "
            + ", ".join(f"{p} ({n})" for p, n in recorded.items()),
            soft_wrap=whole_lines(console),
        )
    else:
        console.print("Nothing new to import.")
    if changed:
        console.print(
            f"{changed} of them change a score recorded before: the new one counts (the old "
            "stays in questionnaires.csv)."
        )
    if skipped:
        console.print(f"{skipped} rows already recorded, skipped.")
