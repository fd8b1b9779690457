"""How fast `opto` starts: the light commands, each in a fresh process, beside a minimal
two-command typer app run the same way.

    .venv/bin/python bench/bench_startup.py [--repeat 7]

Each command runs the real console entry point (`opto_cli.cli:app`) in a fresh interpreter,
--repeat times; the figures are the median CPU time (user + system, the children's rusage) and
the peak RSS of one more run (resource.getrusage(RUSAGE_CHILDREN) in a probe process that runs
the command once). The baseline of each is the minimal app (`MINIMAL`: two commands, one with
an argument and an option) run the same way: its `--help` for opto's help, its command with an
argument for opto's commands (typer 0.29 imports pydantic to coerce any argument, a floor every
typer CLI pays). The aim (issue 20) is within 1.3× of it; the aim of issue 9 was 1.5× `import
typer`, still shown.

Fair on a shared machine: the runs go round-robin (one run of every command, then the next
round), so a burst of load from elsewhere falls on the baseline and the commands alike, after
one untimed run of each. opto's modules are compiled to bytecode first (`compileall`, into
their `__pycache__`, which git ignores), as an installed copy or any checkout run once has
them: with PYTHONDONTWRITEBYTECODE set (as in some containers) Python would otherwise compile
opto's source again in every run, while typer's and rich's come compiled from pip.
`opto sessions` is timed on an empty folder and on the committed fixture study (ten sessions
of nine participants, every row read and checked).

    .venv/bin/python bench/bench_startup.py --instructions

counts the instructions each command executes instead (valgrind's callgrind, Debian's
`valgrind`; one run each, about a minute in all): the same figure however loaded the machine,
where the times above move by 20% between runs on a shared one.

    .venv/bin/python bench/bench_startup.py --breakdown [--repeat 11]

prints where `opto protocol show`'s time goes instead: each stage of the command, in the order
it runs, timed in a fresh process (CPU, min and median over --repeat processes), with the part
of each spent making dataclasses (their methods are compiled from generated source when the
class is made, so no bytecode cache holds them).
"""

from __future__ import annotations

import argparse
import compileall
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
AIM = 1.5

ENTRY = "from opto_cli.cli import app; app(prog_name='opto')"
AIM_MINIMAL = 1.3

MINIMAL = """
from typing import Annotated
import typer
app = typer.Typer(add_completion=False)
@app.command()
def show(name: Annotated[str, typer.Argument()] = "x", n: Annotated[int, typer.Option()] = 1):
    \"\"\"Show a thing.\"\"\"
    typer.echo(name * n)
@app.command()
def other() -> None:
    \"\"\"Another command.\"\"\"
app(prog_name="minimal")
"""


STUDY = ROOT / "tests" / "fixtures" / "study"
"""A data folder with sessions in it: the fixture study (nine participants, ten sessions)."""


def commands(data: Path) -> list[tuple[str, list[str], list[str]]]:
    """The light commands, as (label, argv after `opto`, the minimal app's counterpart)."""
    command = ["show", "abc", "--n", "2"]
    study = [("opto sessions STUDY (10 sessions)", ["sessions", str(STUDY)], command)]
    return [
        ("opto --help", ["--help"], ["--help"]),
        ("opto --version", ["--version"], ["--help"]),
        ("opto protocol show", ["protocol", "show"], command),
        ("opto protocol validate", ["protocol", "validate"], command),
        (
            "opto protocol trace v_max --ideal 0.2",
            ["protocol", "trace", "v_max", "--ideal", "0.2"],
            command,
        ),
        ("opto sessions DIR (empty)", ["sessions", str(data)], command),
        *(study if STUDY.is_dir() else []),
    ]


CPU = os.environ.get("OPTO_BENCH_CLOCK", "cpu") == "cpu"
"""Compare CPU seconds (user + system, the children's rusage; the default: a shared machine's
load barely moves them) or wall seconds (OPTO_BENCH_CLOCK=wall)."""


def instructions(argvs: Sequence[Sequence[str]]) -> list[float]:
    """Instructions each argv executes (valgrind's callgrind, one run each): the same on every
    run, however loaded the machine, so a ratio to the minimal app is exact where times are
    noisy (CPU time follows it within a few percent)."""
    counts = []
    env = {**os.environ, "COLUMNS": "120"}
    for argv in argvs:
        done = subprocess.run(
            ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null", *argv],
            check=True,
            cwd=ROOT,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        refs = [line for line in done.stderr.splitlines() if "refs:" in line]
        counts.append(float(refs[-1].split()[-1].replace(",", "")))
    return counts


def measure(argvs: Sequence[Sequence[str]], repeat: int) -> list[float]:
    """Median seconds of each argv (CPU or wall, see CPU), each run `repeat` times, round-robin
    after one untimed run of each."""
    times: list[list[float]] = [[] for _ in argvs]
    env = {**os.environ, "COLUMNS": "120"}
    for round_ in range(repeat + 1):
        for argv, runs in zip(argvs, times, strict=True):
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            start = time.perf_counter()
            subprocess.run(
                list(argv), check=True, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=None
            )
            wall = time.perf_counter() - start
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
            if round_:
                runs.append(cpu if CPU else wall)
    return [statistics.median(runs) for runs in times]


BREAKDOWN = r"""
import dataclasses, io, json, sys, time

made = [0.0]
make_class = dataclasses._process_class

def timed(*args, **kwargs):
    start = time.process_time()
    try:
        return make_class(*args, **kwargs)
    finally:
        made[0] += time.process_time() - start

dataclasses._process_class = timed
marks = [(time.process_time(), 0.0)]

def mark():
    marks.append((time.process_time(), made[0]))

import typer, typer._adapters
mark()
import opto_cli.cli
mark()
import opto_cli.protocol
mark()
opto_cli.cli.module_commands("protocol")["protocol"].get_command(None, "show")
mark()
protocol = opto_cli.protocol.load_protocol()
mark()
ranges = {name: protocol.comparison_range(name) for name in protocol.order}
mark()
from opto_cli.commands import protocol as command
io.StringIO().write(command._parameter_table(protocol, ranges, 120))
io.StringIO().write(command._phase_table(protocol, ranges, 120))
mark()
print(json.dumps(marks))
"""
STAGES = (
    "interpreter start",
    "import typer + its pydantic coercion",
    "opto's root (opto_cli.cli)",
    "the protocol model (opto_cli.protocol …)",
    "the protocol group and show built (typer)",
    "load_protocol: read, TOML, validate",
    "comparison ranges (the OA walked)",
    "the two tables drawn (boxes)",
)
"""`BREAKDOWN`'s stages, in order: what `opto protocol show` does."""


def breakdown(repeat: int) -> None:
    """Print the CPU time of each stage of `opto protocol show` (`STAGES`)."""
    env = {**os.environ, "COLUMNS": "120"}
    runs = []
    for _ in range(repeat + 1):
        out = subprocess.run(
            [sys.executable, "-c", BREAKDOWN],
            check=True,
            cwd=ROOT,
            env=env,
            capture_output=True,
            text=True,
        )
        runs.append(json.loads(out.stdout))
    runs = runs[1:]  # the first warms the file cache
    print(f"{'opto protocol show, stage':42} {'min':>8} {'median':>9} {'dataclasses':>12}")
    for index, label in enumerate(STAGES):
        took = [r[index][0] - (r[index - 1][0] if index else 0.0) for r in runs]
        classes = [r[index][1] - (r[index - 1][1] if index else 0.0) for r in runs]
        print(
            f"{label:42} {min(took) * 1000:5.1f} ms {statistics.median(took) * 1000:6.1f} ms "
            f"{statistics.median(classes) * 1000:9.1f} ms"
        )
    total = [r[-1][0] for r in runs]
    print(f"{'in all':42} {min(total) * 1000:5.1f} ms {statistics.median(total) * 1000:6.1f} ms")


def peak_rss(argv: Sequence[str]) -> float:
    """Peak RSS (MB) of one run of `argv`.

    RUSAGE_CHILDREN's ru_maxrss is the largest child so far, so this process's figure only
    grows; a probe interpreter runs `argv` as its only child and reports that child's peak.
    """
    probe = (
        "import resource, subprocess, sys; "
        "subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL); "
        "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe, *argv],
        check=True,
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    return int(out.stdout.split()[-1]) / 1024


def main() -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument(
        "--breakdown", action="store_true", help="where `opto protocol show`'s time goes"
    )
    parser.add_argument(
        "--instructions",
        action="store_true",
        help="count instructions (valgrind) instead of timing: exact on a loaded machine",
    )
    args = parser.parse_args()
    clock = "CPU (user + system)" if CPU else "wall"
    if args.instructions and shutil.which("valgrind") is None:
        print("--instructions needs valgrind (Debian: apt-get install valgrind)", file=sys.stderr)
        return 2
    compileall.compile_dir(ROOT / "opto_cli", quiet=1)
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    if args.breakdown:
        print(f"machine: {os.cpu_count()} cores (load average {load}), CPU time per stage")
        breakdown(args.repeat)
        return 0
    print(
        f"machine: {os.cpu_count()} cores (load average {load}), Python "
        f"{sys.version.split()[0]}, "
        + (
            "instructions of one run each (valgrind)"
            if args.instructions
            else f"{args.repeat} runs round-robin, median {clock} time"
        )
        + "; "
        "opto's bytecode compiled"
    )
    minimal_rests = (["--help"], ["show", "abc", "--n", "2"])
    with tempfile.TemporaryDirectory(prefix="opto-bench-") as tmp:
        data = Path(tmp) / "data"
        data.mkdir()
        rows = commands(data)
        argvs = [
            [sys.executable, "-c", "import typer"],
            # typer (0.29) coerces every non-flag parameter through pydantic, imported on first
            # use: a floor for any command with an argument or option.
            [sys.executable, "-c", "import typer, typer._adapters"],
            *([sys.executable, "-c", MINIMAL, *rest] for rest in minimal_rests),
            *([sys.executable, "-c", ENTRY, *rest] for _, rest, _ in rows),
        ]
        medians = instructions(argvs) if args.instructions else measure(argvs, args.repeat)
        rss = [peak_rss(argv) for argv in argvs]
    base, floor = medians[0], medians[1]
    minimal = dict(zip((tuple(r) for r in minimal_rests), medians[2:4], strict=True))
    what = "instructions" if args.instructions else "time (median)"

    def amount(value: float) -> str:
        if args.instructions:
            return f"{value / 1e6:12.0f} M"
        return f"{value * 1000:11.0f} ms"

    print(f"{'command':42} {what:>14} {'× typer':>8} {'peak RSS':>10}")
    baseline = 'python -c "import typer"'
    print(f"{baseline:42} {amount(base)} {1:8.2f} {rss[0]:7.0f} MB")
    label = "import typer + its pydantic coercion"
    print(f"{label:42} {amount(floor)} {floor / base:8.2f} {rss[1]:7.0f} MB")
    for rest in minimal_rests:
        label = f"minimal typer app {' '.join(rest)}"
        took = minimal[tuple(rest)]
        print(f"{label:42} {amount(took)} {took / base:8.2f}")
    print()
    print(f"{'command':42} {what:>14} {'× typer':>8} {'× minimal':>10} {'peak RSS':>10}")
    worst, worst_minimal = 1.0, 1.0
    for (label, _, counterpart), took, peak in zip(rows, medians[4:], rss[4:], strict=True):
        ratio = took / base
        versus = took / minimal[tuple(counterpart)]
        worst = max(worst, ratio)
        worst_minimal = max(worst_minimal, versus)
        print(f"{label:42} {amount(took)} {ratio:8.2f} {versus:10.2f} {peak:7.0f} MB")
    verdict = "within" if worst_minimal <= AIM_MINIMAL else "over"
    print(
        f"slowest: {worst_minimal:.2f}× the minimal typer app ({verdict} the aim of "
        f"{AIM_MINIMAL}×); {worst:.2f}× import typer (aim {AIM}×)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
