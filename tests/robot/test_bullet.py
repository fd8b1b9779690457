"""The pybullet window's own output goes to a log file; opto's console keeps the terminal."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from opto_cli.robot.sim import bullet

SCRIPT = """
import os, sys
from pathlib import Path
from rich.console import Console
from opto_cli.robot.sim import bullet
console = Console()
log = Path(sys.argv[1])
with bullet.c_output_to(log):
    os.write(1, b"b3Printf: C on stdout\\n")  # as the window's C code writes
    os.write(2, b"X11 functions dynamically loaded\\n")
    console.print("Robot moving · handover 1 of 2")  # opto's own console
    print("python stdout", flush=True)
    print("python stderr", file=sys.stderr, flush=True)
print("after the window", flush=True)
os.write(1, b"C after the window\\n")
"""


def test_the_windows_c_output_goes_to_the_log_and_the_console_stays(tmp_path: Path) -> None:
    log = tmp_path / "state" / "opto" / "window.log"
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(log)], capture_output=True, text=True, check=True
    )
    assert done.stdout.splitlines() == [
        "Robot moving · handover 1 of 2",
        "python stdout",
        "after the window",
        "C after the window",
    ]
    assert done.stderr == "python stderr\n"
    text = log.read_text()
    assert "b3Printf: C on stdout" in text and "X11 functions dynamically loaded" in text
    assert "Robot moving" not in text and text.startswith("--- opto: a pybullet window opened")


def test_the_log_lives_in_a_private_temporary_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    log = bullet.window_log()
    assert log == tmp_path / f"opto-{os.getuid()}" / "pybullet-window.log"
    assert log.parent.stat().st_mode & 0o777 == 0o700
    log.parent.chmod(0o777)  # another user could write there: not used
    other = bullet.window_log()
    assert other.parent != log.parent and other.parent.stat().st_mode & 0o777 == 0o700
