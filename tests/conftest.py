"""Shared fixtures: the paper's protocol, a throwaway data folder, the fake robot."""

from __future__ import annotations

from pathlib import Path

import pytest

from opto_cli.protocol import Protocol, load_protocol

ROOT = Path(__file__).resolve().parent.parent
PROTOCOL = ROOT / "protocols" / "handover.toml"


@pytest.fixture(scope="session")
def protocol() -> Protocol:
    return load_protocol(PROTOCOL)


@pytest.fixture
def data_dir(tmp_path: Path) -> Path:
    return tmp_path / "data"


@pytest.fixture(autouse=True)
def not_under_make(monkeypatch: pytest.MonkeyPatch) -> None:
    """`make test` runs the suite under make, whose MAKELEVEL would make every printed
    continue-command read `make run …`; tests that want that set it themselves."""
    monkeypatch.delenv("MAKELEVEL", raising=False)
