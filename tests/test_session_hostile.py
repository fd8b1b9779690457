"""Scripted runs killed at any moment and resumed end with the files of an uninterrupted run;
every line of an answers file is on record, whatever it did."""

from __future__ import annotations

import csv
import os
import shutil
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from opto_cli.errors import OptoError
from opto_cli.protocol import Protocol
from opto_cli.session import run_session, storage
from opto_cli.session.answers import FileAnswers
from opto_cli.testing.fakes import FakeRobot
from opto_cli.vocab import CHOICES, EVALUATION, EVENTS_TABLE, HANDOVERS, TUNED

WALL_CLOCK = {"started_at", "answered_at", "at"}
TAIL = ["1", "2"] * 60  # enough answers after the drawn ones to finish any session


class Killed(BaseException):
    """Stands for SIGKILL: nothing after it runs, not even the runner's pause."""


def flaky(params, seed: int) -> bool:
    return seed % 7 == 0  # some handovers fail, so repeats and gave_up happen too


def run_until_done(protocol: Protocol, data: Path, answers: Path, kill_at: int | None) -> None:
    """Run the script to the end, resuming after every pause and after the one kill."""
    original, original_json = storage.SessionWriter._write, storage._atomic_write
    writes = 0
    dead = False

    def dying_write(self, table: str, text: str) -> None:
        nonlocal writes, dead
        writes += 1
        if dead:
            raise Killed  # a killed process writes nothing more
        if kill_at is not None and writes == kill_at:
            dead = True
            os.write(self._fds[table], text[: len(text) // 2].encode())  # a torn line
            raise Killed
        original(self, table, text)

    def dying_json(path: Path, text: str, sync: bool = True) -> None:
        if dead:
            raise Killed
        original_json(path, text, sync)

    storage.SessionWriter._write = dying_write  # type: ignore[method-assign]
    storage._atomic_write = dying_json
    try:
        for _ in range(200):
            pending = [s for s in storage.sessions(data / "P01") if s.status != "complete"]
            started = bool(storage.sessions(data / "P01"))
            if started and not pending:
                return
            try:
                run_session(
                    protocol,
                    data,
                    "P01",
                    lambda skip: FileAnswers(answers, skip),
                    seed=5,
                    resume=bool(pending),
                    robot_factory=FakeRobot(flaky),
                )
            except Killed:
                dead = False  # the next run is a new process
                continue
        raise AssertionError("the session never completed")
    finally:
        storage.SessionWriter._write = original  # type: ignore[method-assign]
        storage._atomic_write = original_json


def recorded(data: Path) -> dict[str, list[dict[str, str]]]:
    """Every table but wall-clock columns; events reduced to what answers and failures left."""
    (session,) = storage.sessions(data / "P01")
    out: dict[str, list[dict[str, str]]] = {}
    for table in (HANDOVERS, CHOICES, TUNED, EVALUATION, EVENTS_TABLE):
        with (session.path / table).open(newline="") as handle:
            rows = [
                {k: v for k, v in r.items() if k not in WALL_CLOCK} for r in csv.DictReader(handle)
            ]
        if table == EVENTS_TABLE:
            rows = [r for r in rows if r["answer"] or r["event"] in ("failed", "gave_up")]
        out[table] = rows
    return out


script_lines = st.lists(
    st.sampled_from(["1", "2", "1", "2", "r", "u", "p", "", "# a comment", "  2  # spaced"]),
    max_size=40,
)
tuning_lines = st.lists(st.sampled_from(["0", "1", "2", "0", "u", "r"]), max_size=15)
"""Lines that all fall in the tuning (it takes at least 18 choices), so they may say 0."""


@pytest.mark.slow
@settings(
    max_examples=int(os.environ.get("OPTO_KILL_EXAMPLES", "25")),  # a longer hunt on demand
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(first=tuning_lines, lines=script_lines, kill=st.integers(1, 400))
def test_a_scripted_run_killed_anywhere_resumes_to_the_same_files(
    protocol: Protocol,
    tmp_path_factory: pytest.TempPathFactory,
    first: list[str],
    lines: list[str],
    kill: int,
) -> None:
    root = tmp_path_factory.mktemp("kill")
    answers = root / "answers.txt"
    answers.write_text("\n".join([*first, *lines, *TAIL]) + "\n")
    run_until_done(protocol, root / "whole", answers, kill_at=None)
    run_until_done(protocol, root / "killed", answers, kill_at=kill)
    assert recorded(root / "killed") == recorded(root / "whole")
    shutil.rmtree(root)


def test_a_u_with_nothing_to_undo_is_on_record(protocol: Protocol, data_dir: Path) -> None:
    answers = data_dir.parent / "a.txt"
    answers.write_text("u\np\n")
    run = lambda skip: FileAnswers(answers, skip)
    outcome = run_session(protocol, data_dir, "P01", run, seed=1, robot_factory=FakeRobot())
    assert outcome.status == "paused"
    events = [r for r in storage.read_rows(outcome.info.path, EVENTS_TABLE) if r["answer"]]
    assert [(e["event"], e["answer"]) for e in events] == [("ignored", "u"), ("pause", "p")]
    # resumed with a longer file, the two lines are skipped, not replayed
    answers.write_text("u\np\n2\n")
    with pytest.raises(OptoError, match="ran out after 3 answers"):
        run_session(protocol, data_dir, "P01", run, resume=True, robot_factory=FakeRobot())
    choices = storage.read_rows(outcome.info.path, CHOICES)
    assert [c["choice"] for c in choices] == ["2"]


def test_a_pause_nobody_typed_is_not_an_answer(protocol: Protocol, data_dir: Path) -> None:
    from opto_cli.session.answers import KeyboardAnswers

    def ctrl_c(prompt: str) -> str:
        raise KeyboardInterrupt

    keyboard = KeyboardAnswers(ask=ctrl_c, say=lambda text: None, interactive=True)
    outcome = run_session(
        protocol, data_dir, "P01", lambda skip: keyboard, seed=1, robot_factory=FakeRobot()
    )
    assert outcome.status == "paused"
    assert "Ctrl-C" in outcome.message
    pauses = [
        r for r in storage.read_rows(outcome.info.path, EVENTS_TABLE) if r["event"] == "pause"
    ]
    assert [(p["answer"], p["detail"]) for p in pauses] == [("", "Ctrl-C at the prompt")]


def test_an_answers_file_with_a_bom_is_read_and_one_not_utf8_is_refused(tmp_path: Path) -> None:
    good = tmp_path / "bom.txt"
    good.write_bytes("\ufeff1\n2\n".encode())
    assert len(FileAnswers(good)._answers) == 2
    bad = tmp_path / "latin1.txt"
    bad.write_bytes(b"1\n2\n# caf\xe9\n")
    with pytest.raises(OptoError, match=r"line 3: not UTF-8"):
        FileAnswers(bad)


def test_resuming_a_session_with_a_damaged_middle_row_names_it(
    protocol: Protocol, data_dir: Path
) -> None:
    answers = data_dir.parent / "a.txt"
    answers.write_text("1\n2\n1\np\n")
    run = lambda skip: FileAnswers(answers, skip)
    outcome = run_session(protocol, data_dir, "P01", run, seed=1, robot_factory=FakeRobot())
    choices = outcome.info.path / CHOICES
    lines = choices.read_text().splitlines()
    lines[2] = lines[2].replace(",choose,", ",chose,").replace(",2,", ",two,", 1)
    choices.write_text("\n".join(lines) + "\n")
    with pytest.raises(OptoError, match=r"choices.csv: row 2 \(line 3\): \w+ 'two' is not int"):
        run_session(protocol, data_dir, "P01", run, resume=True, robot_factory=FakeRobot())
