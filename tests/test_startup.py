"""Start-up: the light commands import none of the heavy libraries.

Each command runs where nothing but the real entry point (`opto_cli.cli:app`) is imported, which
then reports which heavy modules ended up in sys.modules: the light commands each in a fork of
one such interpreter (`FORKED`: one start-up for twelve), every help in a fresh one. pandas,
scipy, matplotlib, pybullet and numpy belong to `opto analyze`, `opto simulate`, `opto
handover` and the session itself; they are imported inside those commands only
(bench/bench_startup.py gives the times); pydantic, which typer would import to coerce option
values, is not imported at all (`quick_params`).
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

FORKED = f"""
import json, os, sys
from opto_cli.cli import app

def run(argv):
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the command, in a copy of this interpreter as it stands: opto_cli.cli only
        os.close(read)
        try:
            app(argv, prog_name="opto")
            code = 0
        except SystemExit as exc:
            code = exc.code or 0
        sys.stdout.flush()
        sys.stderr.flush()
        loaded = [m for m in {HEAVY + ("rich",)!r} if m in sys.modules]
        os.write(write, json.dumps({{"exit": code, "loaded": loaded}}).encode())
        os._exit(0)
    os.close(write)
    with os.fdopen(read, "rb") as said:
        report = json.loads(said.read())
    os.waitpid(pid, 0)
    return report

reports = [run(argv) for argv in json.loads(sys.argv[1])]
print()
print(json.dumps(reports))
"""
"""Each command of `sys.argv[1]` (a JSON list of argument lists) run in a fork of one
interpreter that has imported `opto_cli.cli` and nothing else, as a fresh `opto` process has when
its command starts: what each loaded of HEAVY and rich, one interpreter's start-up for them all."""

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


def in_fresh_process(code: str, *args: str) -> Any:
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
    return json.loads(done.stdout.strip().splitlines()[-1])


LIGHT = [
    ["--help"],
    ["--version"],
    ["protocol", "show"],
    ["protocol", "validate"],
    ["protocol", "trace", "v_max", "--ideal", "0.2"],
    ["sessions", "{data}"],
]
WITHOUT_RICH = [
    ["protocol", "show"],
    ["protocol", "validate"],
    ["protocol", "trace", "v_max", "--ideal", "0.2"],
    ["protocol", "show", "{missing}"],
    ["sessions", "{study}"],
    ["sessions", "{empty}"],
]


@pytest.fixture(scope="module")
def light_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    """What each command of LIGHT and WITHOUT_RICH loaded and its exit (`FORKED`), by its
    words as the tests write them; `{data}` and `{empty}` are an empty folder."""
    empty = tmp_path_factory.mktemp("startup")
    names = {"data": empty, "empty": empty, "missing": empty / "missing.toml"}
    names["study"] = ROOT / "tests" / "fixtures" / "study"
    cases = list(dict.fromkeys(" ".join(args) for args in [*LIGHT, *WITHOUT_RICH]))
    argvs = [[word.format(**names) for word in case.split(" ")] for case in cases]
    reports: list[dict[str, Any]] = in_fresh_process(FORKED, json.dumps(argvs))
    assert len(reports) == len(cases)
    return dict(zip(cases, reports, strict=True))


@pytest.mark.parametrize("args", LIGHT, ids=" ".join)
def test_light_commands_import_no_heavy_library(
    args: list[str], light_runs: dict[str, dict[str, Any]]
) -> None:
    report = light_runs[" ".join(args)]
    assert report["exit"] == 0
    loaded = [m for m in report["loaded"] if m in HEAVY]
    assert loaded == [], f"opto {' '.join(args)} imported {loaded}"


@pytest.mark.parametrize("args", WITHOUT_RICH, ids=" ".join)
def test_the_light_commands_import_no_rich(
    args: list[str], light_runs: dict[str, dict[str, Any]]
) -> None:
    """`protocol show`, `trace` and `sessions` draw their tables with `boxes` (rich's import
    and layout were more than half of what show spent above a minimal typer app); only an
    error, on stderr, brings rich in."""
    report = light_runs[" ".join(args)]
    loaded = [m for m in report["loaded"] if m == "rich"]
    assert loaded == ([] if report["exit"] == 0 else ["rich"]), args
    assert report["exit"] == (2 if "{missing}" in args else 0)


def test_every_help_imports_no_heavy_library() -> None:
    report = in_fresh_process(EVERY_HELP)
    assert len(report["codes"]) > 10
    assert set(report["codes"].values()) == {0}, report["codes"]
    assert report["loaded"] == [], f"--help imported {report['loaded']}"
