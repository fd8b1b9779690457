"""Hints name the opto command that works in the user's shell (`.venv/bin/opto` when `opto` is
not on PATH: the README's set-up does not activate the venv)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from opto_cli import shell

OPTO = Path(sys.executable).parent / "opto"


def test_as_typed_names_the_running_opto_when_opto_is_not_on_path(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(sys, "argv", [".venv/bin/opto", "run"])
    monkeypatch.setattr(shell.shutil, "which", lambda name: None)
    text = "Run the study first: opto run --participant P07; then opto analyze data/"
    assert shell.as_typed(text) == (
        "Run the study first: .venv/bin/opto run --participant P07; then .venv/bin/opto "
        "analyze data/"
    )
    assert shell.as_typed("opto 0.1 speaks robot protocol 2") == (
        "opto 0.1 speaks robot protocol 2"  # not a command
    )
    monkeypatch.setattr(shell.shutil, "which", lambda name: str(Path(".venv/bin/opto")))
    assert shell.as_typed(text) == text  # on PATH: the plain name works


def test_a_hint_from_the_venv_script_works_as_typed(tmp_path: Path) -> None:
    env = {**os.environ, "PATH": "/usr/bin:/bin"}  # the venv not activated
    done = subprocess.run(
        [str(OPTO), "evaluate", "--participant", "P07", "--data", str(tmp_path)],
        capture_output=True,
        text=True,
        env=env,
        check=False,
    )
    assert done.returncode == 2, done.stderr
    assert f"run the study first ({OPTO} run)" in done.stderr
