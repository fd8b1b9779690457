"""How a session's run ended, as `run_session` returns it."""

from __future__ import annotations

from dataclasses import dataclass, field
from decimal import Decimal

from opto_cli.session import storage


@dataclass
class Outcome:
    """How a run ended."""

    info: storage.SessionInfo
    status: str
    resumed: bool
    values: dict[str, Decimal] = field(default_factory=dict)
    message: str = ""
