"""Shared fixtures: the paper's protocol, a throwaway data folder, the fake robot."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from opto_cli.protocol import Protocol, load_protocol

ROOT = Path(__file__).resolve().parent.parent
PROTOCOL = ROOT / "protocols" / "handover.toml"


@pytest.fixture(scope="session")
def protocol() -> Protocol:
    return load_protocol(PROTOCOL)


@pytest.fixture
def data_dir(tmp_path: Path) -> Path:
    return tmp_path / "data"
