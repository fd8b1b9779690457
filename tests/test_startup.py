"""Start-up: the light commands import none of the heavy libraries.

Each command runs in a fresh interpreter (the real entry point, `opto_cli.cli:app`), which then
reports which heavy modules ended up in sys.modules. pandas, scipy, matplotlib, pybullet and
numpy belong to `opto analyze`, `opto simulate`, `opto handover` and the session itself; they
are imported inside those commands only (bench/bench_startup.py gives the times); pydantic,
which typer would import to coerce option values, is not imported at all (`quick_params`).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parent.parent
HEAVY = ("pandas", "scipy", "matplotlib", "pybullet", "numpy", "pydantic")

RUN = f"""
import json, sys
from opto_cli.cli import app
try:
    app(sys.argv[1:], prog_name="opto")
    code = 0
except SystemExit as exc:
    code = exc.code or 0
print()
print(json.dumps({{"exit": code, "loaded": [m for m in {HEAVY!r} if m in sys.modules]}}))
"""

EVERY_HELP = f"""
import json, sys
import typer
from typer.testing import CliRunner
from opto_cli.cli import app

root = typer.main.get_command(app)
ctx = typer.Context(root)

def paths(cmd, path):
    yield path
    if hasattr(cmd, "list_commands"):
        for name in cmd.list_commands(ctx):
            yield from paths(cmd.get_command(ctx, name), [*path, name])

codes = {{" ".join(p): CliRunner().invoke(app, [*p, "--help"]).exit_code for p in paths(root, [])}}
print(json.dumps({{"codes": codes, "loaded": [m for m in {HEAVY!r} if m in sys.modules]}}))
"""


def in_fresh_process(code: str, *args: str) -> dict[str, Any]:
    """Run `code` in a new interpreter at the checkout; its last line of output, as JSON."""
    done = subprocess.run(
        [sys.executable, "-c", code, *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "COLUMNS": "120"},
    )
    assert done.returncode == 0, done.stderr
    report: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return report


@pytest.mark.parametrize(
    "args",
    [
        ["--help"],
        ["--version"],
        ["protocol", "show"],
        ["protocol", "validate"],
        ["protocol", "trace", "v_max", "--ideal", "0.2"],
        ["sessions", "{data}"],
    ],
    ids=" ".join,
)
def test_light_commands_import_no_heavy_library(args: list[str], tmp_path: Path) -> None:
    argv = [a.format(data=tmp_path) for a in args]
    report = in_fresh_process(RUN, *argv)
    assert report["exit"] == 0
    assert report["loaded"] == [], f"opto {' '.join(args)} imported {report['loaded']}"


@pytest.mark.parametrize(
    "args",
    [
        ["protocol", "show"],
        ["protocol", "validate"],
        ["protocol", "trace", "v_max", "--ideal", "0.2"],
        ["protocol", "show", "{missing}"],
        ["sessions", "{study}"],
        ["sessions", "{empty}"],
    ],
    ids=" ".join,
)
def test_the_light_commands_import_no_rich(args: list[str], tmp_path: Path) -> None:
    """`protocol show`, `trace` and `sessions` draw their tables with `boxes` (rich's import
    and layout were more than half of what show spent above a minimal typer app); only an
    error, on stderr, brings rich in."""
    study = ROOT / "tests" / "fixtures" / "study"
    names = {"missing": tmp_path / "missing.toml", "study": study, "empty": tmp_path}
    argv = [a.format(**names) for a in args]
    report = in_fresh_process(RUN.replace(repr(HEAVY), repr(("rich",))), *argv)
    assert report["loaded"] == ([] if report["exit"] == 0 else ["rich"]), args
    assert report["exit"] == (2 if "{missing}" in args else 0)


def test_every_help_imports_no_heavy_library() -> None:
    report = in_fresh_process(EVERY_HELP)
    assert len(report["codes"]) > 10
    assert set(report["codes"].values()) == {0}, report["codes"]
    assert report["loaded"] == [], f"--help imported {report['loaded']}"
