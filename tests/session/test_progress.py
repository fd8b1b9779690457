"""The progress line's time left (`session.progress.Pace`): from the typical handover and the
typical answer, so one long wait at a prompt does not swing it (issue 31.8: 61 minutes became
10 after one long prompt)."""

from __future__ import annotations

import pytest

from opto_cli.protocol import load_protocol
from opto_cli.session.plan import Design, Records
from opto_cli.session.progress import Pace


def _pace() -> Pace:
    return Pace(load_protocol(), Design(seed=1), Records(), 0.0)


def test_the_time_left_is_the_typical_pair_times_the_pairs_left() -> None:
    pace = _pace()
    assert pace.progress().left is None  # no pace before a handover
    for _ in range(6):
        pace.took(True, 14.0)
    for _ in range(3):
        pace.took(False, 4.0)
    progress = pace.progress()
    low, high = pace.remaining()
    assert progress.left == pytest.approx(14.0 * (low + high) / 2 + 4.0 * (low + high) / 4)


def test_one_long_wait_at_a_prompt_does_not_swing_it() -> None:
    pace = _pace()
    for n in range(10):
        pace.took(True, 14.0)
        if n % 2:
            pace.took(False, 4.0)
    before = pace.progress().left
    pace.took(False, 900.0)  # the participant went out for a quarter of an hour
    assert pace.progress().left == before
    pace.took(True, 60.0)  # one slow handover (a reset)
    assert pace.progress().left == before
