"""What a lab meets on its first study day (issue 11): provenance and pilots, gates, blind
evaluation with undo, progress, resumes, locks, notes."""

from __future__ import annotations

import itertools
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from rich.console import Console
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.commands.console import RichDisplay
from opto_cli.errors import OptoError
from opto_cli.protocol import Protocol
from opto_cli.session import run_session, storage
from opto_cli.session.answers import KeyboardAnswers
from opto_cli.session.start import resume_hint
from opto_cli.testing.fakes import FakeRobot
from tests.test_session import rows, scripted, simulate

runner = CliRunner()


def keyboard(lines: list[str]) -> KeyboardAnswers:
    feed = iter(lines)

    def ask(prompt: str) -> str:
        try:
            return next(feed)
        except StopIteration:
            raise EOFError from None

    return KeyboardAnswers(ask=ask, say=lambda text: None, interactive=False)


def recording() -> tuple[RichDisplay, Console]:
    console = Console(record=True, width=140, color_system=None)
    return RichDisplay(console), console


# -- 1. provenance and pilots ------------------------------------------------------------------


def test_a_simulated_session_never_replaces_the_real_one(
    protocol: Protocol, data_dir: Path
) -> None:
    real = simulate(protocol, data_dir, "P01", seed=1)
    meta_path = real.info.path / "session.json"
    meta = json.loads(meta_path.read_text())
    assert meta["answers"] == "simulated" and meta["pilot"] is True
    meta.update(answers="keyboard", answer_sources=["keyboard"], pilot=False)  # as typed
    meta_path.write_text(json.dumps(meta))
    pilot = simulate(protocol, data_dir, "P01", seed=2, new_session=True)
    assert pilot.info.session == "S2" and pilot.info.meta["pilot"] is True
    listed = runner.invoke(app, ["sessions", str(data_dir)])
    assert listed.exit_code == 0, listed.output
    assert "answers" in listed.output and "pilot" in listed.output
    assert "keyboard" in listed.output and "simulated" in listed.output
    analysed = runner.invoke(app, ["analyze", str(data_dir), "--format", "json"])
    assert analysed.exit_code == 0, analysed.output
    stats = json.loads(analysed.stdout)
    assert stats["data"]["sessions"] == ["P01/S1"] or "P01/S2" not in json.dumps(
        stats["data"]["sessions"]
    )
    assert "Left out P01/S2 (pilot: a simulated participant answered" in analysed.stderr


def test_answer_sources_are_kept_when_a_resume_changes_them(
    protocol: Protocol, data_dir: Path
) -> None:
    scripted(protocol, data_dir, ["2", "p"])  # paused after one choice
    run_session(
        protocol,
        data_dir,
        "P01",
        lambda skip: keyboard(["", "", "p"]),
        seed=3,
        resume=True,
        robot_factory=FakeRobot(),
    )
    meta = json.loads((data_dir / "P01" / "S1" / "session.json").read_text())
    assert meta["answers"] == "file" and meta["answer_sources"] == ["file", "keyboard"]
    assert meta["pilot"] is False


# -- 2, 3. gates, blind evaluation, undo ------------------------------------------------------


def test_gates_wait_for_the_keyboard_only_and_show_no_internal_notes(
    protocol: Protocol, data_dir: Path
) -> None:
    display, console = recording()
    out = scripted(protocol, data_dir, ["2", "p"], display=display)  # a gate takes no line
    assert out.status == "paused"
    assert len(rows(out.info.path, "choices.csv")) == 1
    text = console.export_text()
    assert text.count("Read aloud") == 2 and protocol.scripts["tuning"][:30] in text
    assert "reverse" not in text.lower()


def test_blind_evaluation_with_an_undo_before_the_next_trial(
    protocol: Protocol, data_dir: Path
) -> None:
    simulate(protocol, data_dir)
    display, console = recording()
    typed = ["", "1", "u", "2", ""] + ["1", ""] * 4
    out = run_session(
        protocol,
        data_dir,
        "P01",
        lambda skip: keyboard(typed),
        seed=5,
        kind="evaluation",
        robot_factory=FakeRobot(),
        display=display,
    )
    assert out.status == "complete"
    evaluation = rows(out.info.path, "evaluation.csv")
    assert [r["trial"] for r in evaluation] == ["1", "2", "3", "4", "5"]
    assert evaluation[0]["answer"] == "2"
    undo = [e for e in rows(out.info.path, "events.csv") if e["event"] == "undo"]
    assert len(undo) == 1 and undo[0]["trial"] == "1" and undo[0]["answer"] == ""
    text = console.export_text()
    for row in evaluation:  # blind: neither value shows during the evaluation
        assert f"{row['parameter']} {row['moved_value']}" not in text
    assert "handover 1 or handover 2" in text and "Undid the answer to trial 1" in text


def test_progress_of_an_evaluation_session_counts_its_own_handovers(
    protocol: Protocol, data_dir: Path
) -> None:
    simulate(protocol, data_dir)
    display, console = recording()
    run_session(
        protocol,
        data_dir,
        "P01",
        lambda skip: keyboard(["", "p"]),
        seed=5,
        kind="evaluation",
        robot_factory=FakeRobot(),
        display=display,
    )
    assert "2 of 10 handovers" in console.export_text()


def test_progress_never_fills_early(protocol: Protocol, data_dir: Path) -> None:
    display, console = recording()
    simulate(protocol, data_dir, display=display)
    seen = []
    for line in console.export_text().splitlines():
        if " handovers · " in line and "Session" in line:
            done, _, span = line.split("Session", 1)[1].split(" handovers")[0].split()[-3:]
            high = int(span.split("–")[-1])
            seen.append((int(done), high))
    assert seen and all(done < high for done, high in seen[:-1])
    assert seen[-1][0] == seen[-1][1]  # full only at the last prompt, when all have run
    assert all(b[0] > a[0] for a, b in itertools.pairwise(seen))


# -- 5. corrections and resumes ---------------------------------------------------------------


def test_after_a_resume_the_last_choice_is_shown(protocol: Protocol, data_dir: Path) -> None:
    scripted(protocol, data_dir, ["2", "p"])  # paused after one choice
    display, console = recording()
    run_session(
        protocol,
        data_dir,
        "P01",
        lambda skip: keyboard(["", "", "p"]),
        seed=3,
        resume=True,
        robot_factory=FakeRobot(),
        display=display,
    )
    text = console.export_text()
    assert "last choice: 2 (0.8 m/s)" in text and "none yet" not in text


def test_after_an_undo_the_choice_that_stands_is_the_last_choice(
    protocol: Protocol, data_dir: Path
) -> None:
    display, console = recording()
    answers = keyboard(["", "", "2", "1", "u", "p"])  # comparison 2's choice undone
    run_session(
        protocol, data_dir, "P01", lambda skip: answers, seed=3, robot_factory=FakeRobot(),
        display=display,
    )  # fmt: skip
    text = console.export_text()
    after = text[text.index("Undid choice 1 on comparison 2") :]
    assert "(last choice: 2 (0.8 m/s))" in after and "undone" not in after


def test_values_carry_their_units_and_the_side_is_left_or_right(
    protocol: Protocol, data_dir: Path
) -> None:
    from opto_cli.session.answers import SimulatedAnswers
    from opto_cli.simulation import participant

    display, console = recording()
    person = participant.draw(protocol, 5)
    run_session(
        protocol, data_dir, "P01", lambda skip: SimulatedAnswers(person), seed=5,
        robot_factory=FakeRobot(), display=display,
    )  # fmt: skip
    text = console.export_text()
    for name in protocol.order:
        unit = protocol.parameters[name].unit
        line = next(x for x in text.splitlines() if f"Tuned {name} = " in x)
        assert f" {unit}" in line, line
    side = [x for x in text.splitlines() if "Side comparison" in x]
    assert side and all("participant's" in x or "(centre)" in x for x in side), side
    assert any("m (participant's left)" in x for x in side), side
    # the last side choice is read the same way, never as a bare signed value
    last = [x.split("(last choice: ", 1)[1] for x in side if "(last choice: " in x]
    chosen = [x for x in last if x[:1] in "12"]
    assert chosen, side
    assert all(re.match(r"[12] \(-?[\d.]+ m \((participant's (left|right)|centre)\)\)", x)
               for x in chosen), chosen  # fmt: skip


def test_the_continue_instruction_as_typed_in_this_shell(
    data_dir: Path, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv("MAKELEVEL", "1")
    assert resume_hint(Path("data") / "P07", "full") == "make run PARTICIPANT=P07 ARGS=--resume"
    assert resume_hint(data_dir / "P07", "full") == (
        f'make run PARTICIPANT=P07 ARGS="--data {data_dir} --resume"'
    )
    monkeypatch.delenv("MAKELEVEL")
    script = tmp_path / "bin" / "opto"
    script.parent.mkdir()
    script.write_text("")
    monkeypatch.setattr(sys, "argv", [str(script)])
    monkeypatch.setenv("PATH", "/nonexistent")
    assert resume_hint(Path("data") / "P07", "full") == f"{script} run --participant P07 --resume"


def test_run_on_a_participant_with_a_paused_evaluation_says_how_to_continue_it(
    protocol: Protocol, data_dir: Path
) -> None:
    simulate(protocol, data_dir)
    run_session(
        protocol,
        data_dir,
        "P01",
        lambda skip: keyboard(["", "p"]),
        seed=5,
        kind="evaluation",
        robot_factory=FakeRobot(),
    )
    with pytest.raises(OptoError) as caught:
        simulate(protocol, data_dir, seed=1)
    assert "unfinished opto evaluate session S2" in caught.value.message
    assert "opto evaluate --participant P01" in str(caught.value.hint)


def test_a_mistyped_id_in_evaluate_suggests_the_nearest_and_leaves_nothing(
    protocol: Protocol, data_dir: Path
) -> None:
    simulate(protocol, data_dir, "P07")
    result = runner.invoke(
        app,
        ["evaluate", "--participant", "P70", "--data", str(data_dir), "--simulated", "--seed", "1"],
    )
    assert result.exit_code == 2 and "Did you mean P07?" in result.output
    assert not (data_dir / "P70").exists()


def test_a_stale_lock_is_cleared_with_a_note_and_a_clean_end_removes_it(
    protocol: Protocol, data_dir: Path
) -> None:
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    folder = data_dir / "P01"
    folder.mkdir(parents=True)
    (folder / ".lock").write_text(f"{dead.pid}\n")
    display, console = recording()
    simulate(protocol, data_dir, display=display)
    assert f"a lock left by process {dead.pid} (no longer running) was cleared" in (
        console.export_text()
    )
    assert not (folder / ".lock").exists()
    assert storage.sessions(folder)[-1].status == "complete"


def test_a_note_at_the_prompt_is_timestamped_and_not_an_answer(
    protocol: Protocol, data_dir: Path
) -> None:
    out = run_session(
        protocol,
        data_dir,
        "P01",
        lambda skip: keyboard(["", "", "n", "participant sneezed", "2", "p"]),
        seed=3,
        robot_factory=FakeRobot(),
    )
    events = rows(out.info.path, "events.csv")
    notes = [e for e in events if e["event"] == "note"]
    assert len(notes) == 1 and notes[0]["detail"] == "participant sneezed"
    assert notes[0]["answer"] == "" and notes[0]["at"]
    assert len(rows(out.info.path, "choices.csv")) == 1


def test_a_keyboard_session_shows_the_robot_when_there_is_a_display(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from opto_cli.commands.run import View, _view

    monkeypatch.setenv("DISPLAY", ":0")
    assert _view(None, False, None, False, "simulated") is True
    assert _view(None, False, Path("x"), False, "simulated") is False
    assert _view(View.none, False, None, False, "simulated") is False
    monkeypatch.delenv("DISPLAY")
    assert _view(None, False, None, False, "simulated") is False
    assert _view(None, True, None, False, "simulated") is True


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="DISPLAY is an X11 matter")
def test_a_window_without_a_display_names_neither_flag_it_was_not_asked_by(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`--view window` without a display was told "--gui needs a display" (issue 31.8)."""
    from typer.testing import CliRunner

    from opto_cli.cli import app

    monkeypatch.delenv("DISPLAY", raising=False)
    runner = CliRunner()
    for args in (
        ["run", "--participant", "P01", "--data", str(tmp_path), "--simulated", "--seed", "1",
         "--view", "window"],
        ["handover", "--gui"],
    ):  # fmt: skip
        result = runner.invoke(app, args)
        assert result.exit_code == 2, result.output
        text = " ".join(result.output.split())
        assert "Error: the robot's window needs a display, and none is set" in text
        assert "Run headless (--view none, or without --gui)" in text
    assert not (tmp_path / "P01").exists()
