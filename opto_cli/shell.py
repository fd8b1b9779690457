"""How the user types `opto` in this shell, for every hint that names a command.

After the README's set-up `opto` is `.venv/bin/opto`, on PATH only once the venv is activated:
a hint that says `opto run …` would fail as typed (`opto: command not found`). `opto_command`
is the name that works here, and `as_typed` puts it into a hint's text.
"""

from __future__ import annotations

import re
import shutil
import sys
from pathlib import Path

COMMAND_WORDS = (
    "run",
    "evaluate",
    "sessions",
    "protocol",
    "handover",
    "render",
    "analyze",
    "questionnaire",
    "simulate",
    "robot",
)
_NAMED = re.compile(rf"(?<![\w./-])opto (?=(?:{'|'.join(COMMAND_WORDS)})\b)")


def opto_command() -> str:
    """`opto` when that is this opto on PATH, else the path of the running one."""
    if not sys.argv or Path(sys.argv[0]).name != "opto":
        return "opto"  # not run as the opto script (a test, python -m): the plain name
    here = Path(sys.argv[0])
    found = shutil.which("opto")
    if found and Path(found).resolve() == here.resolve():
        return "opto"
    return str(here)


def as_typed(text: str) -> str:
    """`text` with each `opto <command>` it names as the command works in this shell."""
    command = opto_command()
    if command == "opto":
        return text
    return _NAMED.sub(lambda _: f"{command} ", text)
