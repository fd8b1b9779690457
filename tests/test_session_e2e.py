"""The real thing: `opto run` on the simulated Sawyer, driven through a pseudo-terminal as an
experimenter would, and killed with SIGKILL in the middle of tuning; the sessions run the paper's
protocol at a coarser physics step and a faster pull (`tests.brisk`), which they do not judge."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from decimal import Decimal
from pathlib import Path

import pexpect
import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from tests.brisk import brisk_protocol
from tests.test_session import rows

OPTO = str(Path(sys.executable).with_name("opto"))
ENV = {k: v for k, v in os.environ.items() if k != "MAKELEVEL"}  # as typed, not via make
ENV |= {"COLUMNS": "140", "TERM": "dumb", "NO_COLOR": "1"}

pytestmark = pytest.mark.slow


PAIR = re.compile(r"comparison (\d+): 1 = (-?[\d.]+) [^,]+, 2 = (-?[\d.]+)")


def words(text: str) -> str:
    """A pattern for `text` whose words may be apart by any white space: at a terminal a line
    wraps between words at its width."""
    return r"\s+".join(re.escape(word) for word in text.split())


PROMPTS = [
    words("Which did the participant prefer? [1/2, 0: no preference]"),
    words("Which handover was the participant's own? [1/2]"),
    words("Session complete"),
    words("Session paused"),
    words("Press Enter when done (n: note, p: pause)"),
    words("Enter: next trial, u: undo, p: pause"),
]


def spawn(*args: str, columns: int = 140) -> pexpect.spawn:
    child = pexpect.spawn(
        OPTO,
        list(args),
        env={**ENV, "COLUMNS": str(columns)},
        encoding="utf-8",
        timeout=60,
        dimensions=(50, columns),
    )
    return child


def seen(child: pexpect.spawn) -> str:
    """What the child printed before the last match, its lines joined (at a terminal a line
    wraps between words at its width)."""
    return " ".join(child.before.split())


def test_an_experimenter_at_the_prompt(tmp_path: Path) -> None:
    data, protocol = tmp_path / "data", str(brisk_protocol(tmp_path))
    child = spawn("run", "--participant", "P07", "--data", str(data), "-p", protocol, "--seed", "3")
    child.expect(words("Session information"))  # asked once, each question skippable
    for label, answer in (("Experimenter", "AG"), ("Age", "7"), ("Age", "28"), ("Gender", "")):
        child.expect(label)
        child.sendline(answer)
    child.expect("Handedness")
    child.sendline("left")
    child.expect("Notes")
    child.sendline("")
    child.expect(words("Practice before tuning"))
    child.expect(PROMPTS[4])  # the read-aloud gate waits for Enter
    assert "Read aloud" in child.before and "get used to it" in seen(child)  # lines may wrap
    child.sendline("n")  # a note, at any prompt
    child.expect("Note: ")
    child.sendline("participant is left-handed")
    child.expect(words("Note saved"))
    child.expect(PROMPTS[4])
    child.sendline("")
    child.expect(PROMPTS[4])
    assert "We are now tuning how fast" in seen(child)
    child.sendline("")
    child.expect(PROMPTS[0])
    assert "handover 2 of 2" in seen(child)
    for garbage in ("", "3", "yes", "\x1b[A"):
        child.sendline(garbage)
        child.expect(words("not an answer"))
        child.expect(PROMPTS[0])
    child.sendline("?")
    child.expect(words("0 no preference"))
    child.expect(words("undo the last choice"))
    child.expect(PROMPTS[0])
    # At a terminal the prompts have line editing (readline): `1`, left arrow, Delete, `2` is
    # the answer 2 (without it the line was `1\x1b[D\x1b[3~2`, not an answer).
    child.send("1\x1b[D\x1b[3~2\r")
    child.expect(PROMPTS[0])
    assert "(last choice: 2 (" in seen(child), f"the arrow keys did not edit: {seen(child)}"
    child.sendline("u")
    child.expect(words("Undid choice 2 on comparison 1"))
    child.expect(PROMPTS[0])
    child.sendline("1")
    child.expect(PROMPTS[0])
    child.sendline("0")  # no preference: recorded as 0, shown back, and undone
    child.expect(PROMPTS[0])
    assert "(last choice: 0 (no preference))" in " ".join(child.before.split())
    child.sendline("u")
    child.expect(words("Undid choice 0 on comparison 2"))
    child.expect(PROMPTS[0])
    child.sendline("r")
    child.expect(words("Showing the pair again"))
    child.expect(words("handover 1 of 2 (shown again)"))
    child.expect(PROMPTS[0])
    child.sendline("p")
    child.expect(words("Session paused"))
    child.expect(
        f"To continue:\\s+\\S*opto run --participant P07 --data {re.escape(str(data))} "
        f"--protocol {re.escape(protocol)} --resume"
    )
    child.expect(pexpect.EOF)
    session = data / "P07" / "S1"
    choices = rows(session, "choices.csv")
    assert [(r["action"], r["choice"], r["chosen"]) for r in choices] == [
        ("choose", "2", "0.8"),
        ("undo", "2", "0.8"),
        ("choose", "1", "0.1"),
        ("choose", "0", ""),
        ("undo", "0", ""),
    ]
    events = [e["event"] for e in rows(session, "events.csv")]
    assert events[-2:] == ["repeat", "pause"]
    assert '"status": "paused"' in (session / "session.json").read_text()

    # resume and finish as a participant who prefers values near these
    ideal = {
        "Speed": Decimal("0.6"),
        "Distance": Decimal("0.95"),
        "Side": Decimal("0"),
        "Height": Decimal("0.2"),
        "Grip": Decimal("13"),
    }
    resume = ["run", "--participant", "P07", "--data", str(data), "-p", protocol, "--resume"]
    child = spawn(*resume, columns=80)
    child.expect("resumed")
    answered = 0
    undone = False
    screen: list[str] = []
    while True:
        which = child.expect(PROMPTS)
        screen.append(child.before)
        if which == 3:
            raise AssertionError(child.before)
        if which == 4:
            child.sendline("")
        elif which == 5:
            child.sendline("" if undone else "u")
            if not undone:
                child.expect(words("Undid the answer to trial"))
            undone = True
        elif which == 0:
            label = re.findall(r"(Speed|Distance|Side|Height|Grip) comparison", child.before)[-1]
            _, o1, o2 = PAIR.findall(" ".join(child.before.split()))[-1]  # lines may wrap
            target = ideal[label]
            child.sendline("1" if abs(Decimal(o1) - target) <= abs(Decimal(o2) - target) else "2")
        elif which == 1:
            if answered == 0:  # Ctrl-C at the evaluation prompt pauses; resume again
                child.sendintr()
                child.expect(words("Session paused"))
                child.expect(pexpect.EOF)
                child = spawn(*resume, columns=80)
                answered = 1
                continue
            if answered == 1:  # the evaluation takes 1 or 2, not 0: said, and asked again
                child.sendline("0")
                child.expect(words("no 0: if they cannot tell, they guess"))
                child.expect(PROMPTS[1])
            child.sendline("1")
            answered += 1
        else:
            assert which == 2, child.before
            break
    child.expect(pexpect.EOF)
    end = screen[-1] + child.before
    assert '"status": "complete"' in (session / "session.json").read_text()
    assert "Evaluation: named their own handover in" in end and "Session length" in end
    assert "why it stopped" in end
    # at 80 columns the end table is whole: its lines fit, no cell is cut (…), every row there
    table = end[end.index("Tuned handover") : end.index("Evaluation: named")]
    assert max(len(line.rstrip()) for line in table.splitlines()) <= 80, table
    assert "…" not in table, table
    for label in ("Speed (v_max)", "Distance (x)", "Side (y)", "Height (z)", "Grip (f_min)"):
        assert label in " ".join(table.split()), table
    text = "".join(screen)
    evaluation_screen = text[text.index("Evaluation ·") : text.index("Tuned handover")]
    assert not [m.group(0) for m in LEAKS.finditer(evaluation_screen)], evaluation_screen
    for r in rows(session, "evaluation.csv"):  # blind: neither value of a trial is shown
        for value in (r["tuned_value"], r["moved_value"]):
            assert f" {value} m" not in evaluation_screen and f" {value} N" not in evaluation_screen
    assert "handover 1 or handover 2" in evaluation_screen
    events = rows(session, "events.csv")
    assert [e["detail"] for e in events if e["event"] == "note"] == ["participant is left-handed"]
    # the evaluation answer taken back, and each of choices.csv's two undo rows
    undos = [(e["phase"], e["answer"]) for e in events if e["event"] == "undo"]
    assert sorted(undos) == [("evaluation", ""), ("tuning", ""), ("tuning", "")]
    assert len([r for r in rows(session, "choices.csv") if r["action"] == "undo"]) == 2
    tuned = {r["parameter"]: r["value"] for r in rows(session, "tuned.csv")}
    assert list(tuned) == ["v_max", "x", "y", "z", "f_min"]
    assert len(rows(session, "evaluation.csv")) == 5
    handovers = rows(session, "handovers.csv")
    assert [int(r["handover"]) for r in handovers] == list(range(1, len(handovers) + 1))
    participant = json.loads((session.parent / "participant.json").read_text())
    assert participant == {"age": "28", "handedness": "left"}  # 7 refused, gender skipped
    assert json.loads((session / "session.json").read_text())["info"] == {"experimenter": "AG"}


LEAKS = re.compile(r"\d+(\.\d+)?\s*(s|m/s|m|N)\b|no_release|no_trajectory|drop|fault")
"""What would tell a blind evaluation's two handovers apart: a duration, a value with its
unit, a failure's cause."""


@pytest.mark.usefixtures("fake_robot")  # the tuned session: its records, not its physics
def test_a_blind_evaluation_shows_nothing_that_tells_the_handovers_apart(tmp_path: Path) -> None:
    """The evaluation is the real thing, at a terminal, on the simulated Sawyer; the tuned
    session it evaluates is run here, on the stand-in robot."""
    data, protocol = tmp_path / "data", str(brisk_protocol(tmp_path))
    args = ["run", "--participant", "P01", "--simulated", "--seed", "5", "--data", str(data)]
    tuned = CliRunner().invoke(app, [*args, "-p", protocol])
    assert tuned.exit_code == 0, tuned.output
    child = pexpect.spawn(
        OPTO,
        ["evaluate", "--participant", "P01", "--data", str(data), "-p", protocol, "--seed", "9"],
        env={**ENV, "COLUMNS": "80"},
        encoding="utf-8",
        timeout=60,
        dimensions=(50, 80),
    )
    while child.expect(["Evaluation ·", r"\S: $"]) == 1:  # the session information: skipped
        child.sendline("")
    screen = []
    while True:
        which = child.expect([PROMPTS[1], PROMPTS[5], PROMPTS[4], "Tuned handover"])
        screen.append(child.before)
        if which == 3:
            break
        child.sendline("1" if which == 0 else "")
    child.expect(pexpect.EOF)
    during = "".join(screen)  # from the evaluation's header to its summary
    assert during.count("Robot moving") >= 10, during
    leaks = [m.group(0) for m in LEAKS.finditer(during)]
    assert not leaks, f"the blind evaluation's screen shows {leaks}:\n{during}"
    session = data / "P01" / "S2"
    for r in rows(session, "evaluation.csv"):
        for value in (r["tuned_value"], r["moved_value"]):
            assert "." not in value or value not in during  # (whole numbers are trial numbers)
    after = child.before  # the summary, after the phase: every handover's duration
    assert re.search(r"trial 1: .*handovers 1: \d+\.\d s, 2: \d+\.\d s", " ".join(after.split()))


def test_sigkill_in_the_middle_of_tuning_then_resume(tmp_path: Path) -> None:
    killed, straight = tmp_path / "killed", tmp_path / "straight"
    args = ["run", "--participant", "K1", "--simulated", "--seed", "2"]
    args += ["-p", str(brisk_protocol(tmp_path))]
    proc = subprocess.Popen(
        [OPTO, *args, "--data", str(killed)],
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    choices = killed / "K1" / "S1" / "choices.csv"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        if choices.exists() and len(choices.read_text().splitlines()) > 8:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    session = killed / "K1" / "S1"
    assert '"status": "running"' in (session / "session.json").read_text()
    assert 8 <= len(rows(session, "choices.csv")) < 20
    # the kill is the real script's; what follows is judged by its records, run in-process
    assert CliRunner().invoke(app, [*args, "--data", str(killed)]).exit_code == 2  # --resume
    done = CliRunner().invoke(app, [*args, "--data", str(killed), "--resume"])
    assert done.exit_code == 0, done.output
    assert CliRunner().invoke(app, [*args, "--data", str(straight)]).exit_code == 0
    other = straight / "K1" / "S1"
    drop = {"answered_at", "started_at"}
    for table in ("choices.csv", "tuned.csv", "evaluation.csv", "handovers.csv", "activities.csv"):
        a = [{k: v for k, v in r.items() if k not in drop} for r in rows(session, table)]
        b = [{k: v for k, v in r.items() if k not in drop} for r in rows(other, table)]
        assert a == b, table
    keys = [
        (r["handover"], r["agent"], r["activity"], r["start"])
        for r in rows(session, "activities.csv")
    ]
    assert len(keys) == len(set(keys))
