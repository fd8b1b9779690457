"""Fixtures of the analysis tests: the committed fixture study, loaded and analysed once, and
fresh synthetic studies (`make_study("P01", "P02")`).

The fixture study is tests/fixtures/study/ (made by tests/fixtures/make_study.py): format-1
sessions that record tests/fixtures/protocol.toml.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from opto_cli.analysis import load, report, results
from opto_cli.protocol import Protocol, load_protocol
from opto_cli.questionnaire import Instruments, load_instruments
from opto_cli.testing import synthetic

FIXTURES = Path(__file__).resolve().parent.parent / "fixtures"
STUDY = FIXTURES / "study"
STUDY_PROTOCOL = FIXTURES / "protocol.toml"


@pytest.fixture(scope="session")
def instruments() -> Instruments:
    return load_instruments()


@pytest.fixture(scope="session")
def study_protocol() -> Protocol:
    return load_protocol(STUDY_PROTOCOL)


@pytest.fixture(scope="session")
def fixture_study(instruments: Instruments) -> load.Study:
    """The committed fixture study, loaded once per test run."""
    return load.load_study(STUDY, protocol=STUDY_PROTOCOL, instruments=instruments)


@pytest.fixture(scope="session")
def fixture_results(fixture_study: load.Study) -> results.Results:
    return results.analyse(fixture_study)


@pytest.fixture(scope="session")
def fixture_stats(fixture_results: results.Results) -> dict[str, Any]:
    """The fixture study's stats.json, as a user reads it."""
    parsed: dict[str, Any] = json.loads(report.stats_json(fixture_results.stats))
    return parsed


def _make_study(
    tmp_path: Path, protocol: Protocol, *participants: str, seed: int = 1, **kwargs: Any
) -> Path:
    root = tmp_path / "data"
    for i, pid in enumerate(participants):
        synthetic.write_participant(root, protocol, pid, seed + i, **kwargs)
    return root


@pytest.fixture
def make_study(tmp_path: Path, study_protocol: Protocol) -> Callable[..., Path]:
    """make_study("P01", "P02"): synthetic participants (format 2) in `tmp_path/data`."""
    return functools.partial(_make_study, tmp_path, study_protocol)
