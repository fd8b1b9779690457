"""How long `opto analyze` takes on 1,000 synthetic sessions (about 60,000 handovers).

    .venv/bin/python bench/bench_analyze.py [--participants N]

Writes the sessions to a temporary folder (not timed), then runs the real command three ways
in a fresh process each: terminal tables, `--format json`, and `--out` (files and figures).
Aim: under 10 s for the tables.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from opto_cli.protocol import load_protocol
from opto_cli.questionnaire import load_instruments
from opto_cli.testing import synthetic
from opto_cli.vocab import ACTIVITIES, HANDOVERS


def opto(*args: str) -> float:
    """Seconds one `opto` call takes, start-up included."""
    command = [sys.executable, "-c", "from opto_cli.cli import app; app()", *args]
    start = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=1000)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="opto-bench-") as tmp:
        data = Path(tmp) / "data"
        start = time.perf_counter()
        synthetic.write_study(
            data, load_protocol(), args.participants, seed=1, instruments=load_instruments()
        )
        written = time.perf_counter() - start
        handovers = sum(len(p.read_text().splitlines()) - 1 for p in data.glob(f"*/S*/{HANDOVERS}"))
        activities = sum(
            len(p.read_text().splitlines()) - 1 for p in data.glob(f"*/S*/{ACTIVITIES}")
        )
        print(
            f"{args.participants} sessions, {handovers:,} handovers, {activities:,} activity "
            f"intervals (written in {written:.1f} s)"
        )
        table = opto("analyze", str(data))
        print(f"opto analyze DIR                  {table:6.2f} s  (aim: < 10 s)")
        as_json = opto("analyze", str(data), "--format", "json")
        print(f"opto analyze DIR --format json    {as_json:6.2f} s")
        files = opto("analyze", str(data), "--out", str(Path(tmp) / "out"))
        print(f"opto analyze DIR --out OUT        {files:6.2f} s  (CSV, JSON, Markdown, 5 PNGs)")
        start = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import opto_cli.cli"], check=True)
        print(f"  of which Python start-up and imports  {time.perf_counter() - start:.2f} s")


if __name__ == "__main__":
    main()
