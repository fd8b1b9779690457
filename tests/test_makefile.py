"""`make run`: a pause is not a failure of make's; a refusal keeps its exit code."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

pytestmark = pytest.mark.skipif(
    Path(sys.executable).parent != ROOT / ".venv" / "bin" or shutil.which("make") is None,
    reason="make run drives the repository's own .venv",
)


def make_run(participant: str, args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["make", "--no-print-directory", "run", f"PARTICIPANT={participant}", f"ARGS={args}"],
        cwd=ROOT,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.mark.slow
def test_a_paused_session_ends_make_run_with_its_hint_and_exit_0(tmp_path: Path) -> None:
    done = make_run("P01", f"--data {tmp_path}")  # no input: it pauses at the first read-aloud
    assert done.returncode == 0, done.stdout + done.stderr
    assert "Session paused (end of input)" in done.stdout
    assert f'make run PARTICIPANT=P01 ARGS="--data {tmp_path} --resume"' in done.stdout
    assert "Error" not in done.stderr


@pytest.mark.slow
def test_a_refused_run_fails_make_run_with_its_own_exit_code(tmp_path: Path) -> None:
    done = make_run("../x", f"--data {tmp_path}")
    assert done.returncode == 2
    assert "the participant id '../x' is not allowed" in done.stdout + done.stderr
    assert "Error 2" in done.stderr
