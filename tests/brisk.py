"""A protocol of the tests' own for whole simulated sessions run as processes to judge what the
screen, the prompt or the records show, not the physics.

The paper's protocol, every phase, parameter and trial as it is, with the simulated Sawyer's
physics stepped at 0.01 s (`[robot] timestep`, the paper's 1/240 s) and the simulated person's
pull ramping at 80 N/s (`[person] pull_rate`, 20): a pull is most of a handover's steps, and a
session costs about half the CPU (4.7 -> 2.3 s for `opto run --simulated --seed 1`).
"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
COARSE_STEP = "timestep = 0.01\n"
FAST_PULL = "pull_rate = 80.0\n"


def brisk_protocol_text() -> str:
    """protocols/handover.toml with the coarser step and the faster pull."""
    text = (ROOT / "protocols" / "handover.toml").read_text(encoding="utf-8")
    text = text.replace("\n[robot]\n", f"\n[robot]\n{COARSE_STEP}", 1)
    text = text.replace("\n[person]\n", f"\n[person]\n{FAST_PULL}", 1)
    assert f"[robot]\n{COARSE_STEP}" in text and f"[person]\n{FAST_PULL}" in text
    return text


def brisk_protocol(folder: Path) -> Path:
    """The brisk protocol written as `folder/brisk.toml`: its path, for `--protocol`."""
    path = folder / "brisk.toml"
    path.write_text(brisk_protocol_text(), encoding="utf-8")
    return path
