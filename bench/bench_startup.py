"""How fast `opto` starts: the light commands, each in a fresh process, beside `import typer`.

    .venv/bin/python bench/bench_startup.py [--repeat 7]

Each command runs the real console entry point (`opto_cli.cli:app`) in a fresh interpreter,
--repeat times; the figures are the median wall time and the peak RSS of one more run
(resource.getrusage(RUSAGE_CHILDREN) in a probe process that runs the command once). The
baseline is `python -c "import typer"`; the aim (issue 9) is within 1.5× of it. A second line
shows typer's own floor for a command that takes any option (see main()).
"""

from __future__ import annotations

import argparse
import os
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


def commands(data: Path) -> list[tuple[str, list[str]]]:
    """The light commands, as (label, argv after `opto`)."""
    return [
        ("opto --help", ["--help"]),
        ("opto --version", ["--version"]),
        ("opto protocol show", ["protocol", "show"]),
        ("opto protocol validate", ["protocol", "validate"]),
        ("opto protocol trace v_max --ideal 0.2", ["protocol", "trace", "v_max", "--ideal", "0.2"]),
        ("opto sessions DIR", ["sessions", str(data)]),
    ]


def measure(argv: Sequence[str], repeat: int) -> float:
    """Median wall seconds of `argv`, run `repeat` times."""
    walls: list[float] = []
    env = {**os.environ, "COLUMNS": "120"}
    for _ in range(repeat):
        start = time.perf_counter()
        subprocess.run(
            list(argv), check=True, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=None
        )
        walls.append(time.perf_counter() - start)
    return statistics.median(walls)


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
    args = parser.parse_args()
    print(f"machine: {os.cpu_count()} cores, Python {sys.version.split()[0]}, {args.repeat} runs")
    baseline_argv = [sys.executable, "-c", "import typer"]
    base_wall = measure(baseline_argv, args.repeat)
    base_rss = peak_rss(baseline_argv)
    print(f"{'command':42} {'wall (median)':>14} {'× typer':>8} {'peak RSS':>10}")
    baseline = 'python -c "import typer"'
    print(f"{baseline:42} {base_wall * 1000:11.0f} ms {1:8.2f} {base_rss:7.0f} MB")
    # typer (0.29) coerces every non-flag parameter through pydantic, imported on first use: a
    # floor for any command with an argument or option, whatever the command imports itself.
    floor_argv = [sys.executable, "-c", "import typer, typer._adapters"]
    floor_wall = measure(floor_argv, args.repeat)
    floor = "import typer + its pydantic coercion"
    print(
        f"{floor:42} {floor_wall * 1000:11.0f} ms {floor_wall / base_wall:8.2f} "
        f"{peak_rss(floor_argv):7.0f} MB"
    )
    worst = 1.0
    with tempfile.TemporaryDirectory(prefix="opto-bench-") as tmp:
        data = Path(tmp) / "data"
        data.mkdir()
        for label, rest in commands(data):
            argv = [sys.executable, "-c", ENTRY, *rest]
            wall = measure(argv, args.repeat)
            rss = peak_rss(argv)
            ratio = wall / base_wall
            worst = max(worst, ratio)
            print(f"{label:42} {wall * 1000:11.0f} ms {ratio:8.2f} {rss:7.0f} MB")
    verdict = "within" if worst <= AIM else "over"
    print(f"slowest: {worst:.2f}× the typer baseline ({verdict} the aim of {AIM}×)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
