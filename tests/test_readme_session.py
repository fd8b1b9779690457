"""The README's session at the terminal is what `opto run` shows: the same answers typed into
the real prompt (a pseudo-terminal) give every line of the README's transcript, in order.

Durations, the minutes elapsed and left, the progress bar's glyphs and the rules' lengths depend
on the machine and the terminal's width, so they are compared without them; every other word
and value is compared as is.
"""

from __future__ import annotations

import io
import re
import shutil
from pathlib import Path

import pexpect
import pytest

from tests.test_session_e2e import ENV, OPTO

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.slow


def transcript() -> tuple[str, list[str]]:
    """The README's `$ opto run …` call and the lines it shows (a `…` line stands for more)."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = text.split("\n## A session at the terminal\n", 1)[1].split("```\n", 2)[1]
    call, *lines = block.splitlines()
    assert call.startswith("$ opto run "), call
    return call[2:], [line for line in lines if line.strip() != "…"]


def normal(line: str) -> str:
    line = re.sub(r"\((\d+\.\d) s\)", "(… s)", line)  # a handover's duration
    line = re.sub(r"(< )?\d+ min\b", "… min", line)  # time elapsed and left: the machine's pace
    line = re.sub(r"[━╸╺─]+", " ", line)  # the progress bar, a rule's length
    return " ".join(line.split())


def test_the_readme_session_is_what_the_prompt_shows(tmp_path: Path) -> None:
    call, lines = transcript()
    shutil.copytree(ROOT / "protocols", tmp_path / "protocols")
    log = io.StringIO()
    child = pexpect.spawn(
        OPTO,
        call.split()[1:],
        cwd=str(tmp_path),
        # the venv active, as the README's transcript has it (hints then say `opto run …`)
        env={**ENV, "COLUMNS": "120", "PATH": f"{Path(OPTO).parent}:/usr/bin:/bin"},
        encoding="utf-8",
        timeout=120,
        dimensions=(50, 120),
    )
    child.logfile_read = log
    typed = [  # the answers the README's transcript shows, in its order
        ("Experimenter", "AG"),
        ("Age", "28"),
        ("Gender", "female"),
        ("Handedness", "right"),
        ("Notes", ""),
        ("Press Enter when done", ""),
        ("Press Enter when done", ""),
    ]
    for prompt in ("yes", "2", "u", "1", "p"):
        typed.append(("Which did the participant prefer", prompt))
    for expected, answer in typed:
        child.expect(expected)
        child.sendline(answer)
    child.expect(pexpect.EOF)
    # one text: a line the terminal's width wrapped (the progress line) is found either way
    shown = " ".join(normal(x) for x in log.getvalue().replace("\r", "").splitlines())
    at = 0
    for line in lines:
        want = normal(line)
        if not want:
            continue
        found = shown.find(want, at)
        assert found >= 0, (
            f"the README shows {line!r}; the prompt, from there on, showed:\n{shown[at : at + 600]}"
        )
        at = found + len(want)
