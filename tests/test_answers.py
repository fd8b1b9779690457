"""Who answers: the keyboard prompt's handling of anything a person may type, and files."""

from __future__ import annotations

from pathlib import Path

import pytest

from opto_cli.errors import OptoError
from opto_cli.session.answers import FileAnswers, KeyboardAnswers


def keyboard(typed: list[object], interactive: bool = True) -> tuple[KeyboardAnswers, list[str]]:
    said: list[str] = []
    feed = iter(typed)

    def ask(prompt: str) -> str:
        item = next(feed)
        if isinstance(item, BaseException):
            raise item
        return str(item)

    return KeyboardAnswers(ask=ask, say=said.append, interactive=interactive), said


def test_garbage_gets_a_hint_and_the_same_prompt() -> None:
    answers, said = keyboard(["", "3", "yes", "\x1b[A", " 2 "])
    answer = answers._read("Which did the participant prefer? [1/2]")
    assert answer.text == "2"
    hints = [s for s in said if "not an answer" in s]
    assert len(hints) == 4
    assert "\\x1b[A" in hints[3]  # the escape sequence is shown, not sent to the terminal


def test_help_then_answer() -> None:
    answers, said = keyboard(["?", "R"])
    assert answers._read("?").text == "r"
    assert any("undo" in s for s in said)


def test_ctrl_d_on_a_terminal_gets_a_hint() -> None:
    answers, said = keyboard([EOFError(), "1"])
    assert answers._read("?").text == "1"
    assert any("Type 1 or 2" in s for s in said)


def test_end_of_input_on_a_pipe_pauses() -> None:
    answers, _ = keyboard([EOFError()], interactive=False)
    assert answers._read("?").text == "p"


def test_ctrl_c_pauses() -> None:
    answers, _ = keyboard([KeyboardInterrupt()])
    assert answers._read("?").text == "p"


def test_file_answers_skip_comments_and_recorded_answers(tmp_path: Path) -> None:
    path = tmp_path / "a.txt"
    path.write_text("# a scripted run\n1\n\n2  # second\nr\n")
    answers = FileAnswers(path, skip=1)
    assert [answers._take("x").text, answers._take("x").text] == ["2", "r"]
    with pytest.raises(OptoError, match="ran out after 3 answers"):
        answers._take("the choice on x comparison 2")
    with pytest.raises(OptoError, match="holds 4 answers but the file has only 3"):
        FileAnswers(path, skip=4)
    with pytest.raises(OptoError, match="cannot be read"):
        FileAnswers(tmp_path / "missing.txt")


def test_no_preference_at_the_pair_prompt_but_not_the_evaluations() -> None:
    answers, said = keyboard(["0", "0", " 2"])
    assert answers.pair(None).text == "0"  # type: ignore[arg-type]
    assert answers.own(None).text == "2"  # type: ignore[arg-type]
    assert any("no 0: if they cannot tell, they guess" in s for s in said)


def test_file_answers_take_no_preference(tmp_path: Path) -> None:
    path = tmp_path / "a.txt"
    path.write_text("0\n1\n0 # felt the same\n")
    answers = FileAnswers(path)
    assert [answers._take("x").text for _ in range(3)] == ["0", "1", "0"]
    path.write_text("1\n00\n")
    with pytest.raises(OptoError, match="line 2: '00' is not an answer") as info:
        FileAnswers(path)
    assert "0 (no preference)" in (info.value.hint or "")
