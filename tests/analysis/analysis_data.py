"""The committed fixture study and plain readers that do not go through opto's loader.

Plain helpers rather than a conftest.py: test modules elsewhere import `conftest` by name.
"""

from __future__ import annotations

import csv
import tomllib
from functools import cache
from pathlib import Path
from typing import Any

from opto_cli.analysis import load, results
from opto_cli.protocol import Protocol, load_protocol
from opto_cli.questionnaire import Instruments, load_instruments

FIXTURES = Path(__file__).resolve().parent.parent / "fixtures"
STUDY = FIXTURES / "study"
STUDY_PROTOCOL = FIXTURES / "protocol.toml"
USED = [(f"P{n:02d}", "S1") for n in range(1, 9)] + [("P03", "S2")]
"""The sessions `opto analyze` uses: P09's aborted session is left out."""


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8", newline="") as handle:
        return list(csv.DictReader(handle))


def table(name: str, sessions: list[tuple[str, str]] = USED) -> list[dict[str, str]]:
    """Rows of one table from the used sessions, with `participant` and `session` added."""
    out = []
    for participant, session in sessions:
        for row in read_csv(STUDY / participant / session / name):
            out.append({"participant": participant, "session": session, **row})
    return out


def protocol_table() -> dict[str, Any]:
    return tomllib.loads(STUDY_PROTOCOL.read_text(encoding="utf-8"))


@cache
def instruments() -> Instruments:
    return load_instruments()


@cache
def study_protocol() -> Protocol:
    return load_protocol(STUDY_PROTOCOL)


@cache
def fixture_study() -> load.Study:
    """The committed fixture study, loaded once per test run."""
    return load.load_study(STUDY, protocol=STUDY_PROTOCOL, instruments=instruments())


@cache
def fixture_results() -> results.Results:
    return results.analyse(fixture_study())


def make_study(tmp_path: Path, *participants: str, seed: int = 1, **kwargs: Any) -> Path:
    """Synthetic participants in `tmp_path/data` (made on first use): make_study(tmp, "P01")."""
    from opto_cli.analysis import synthetic

    root = tmp_path / "data"
    for i, pid in enumerate(participants):
        synthetic.write_participant(root, study_protocol(), pid, seed + i, **kwargs)
    return root
