"""The bridge's hold after the pull (`release_delay`) is counted on the force samples' stamps:
the gripper may open at the first sample stamped that long after the pull's, whether the
samples were heard before the bridge looked or come while it waits; never earlier."""

from __future__ import annotations

from opto_cli.robot.ros.bridge import keep_hold
from opto_cli.robot.ros.feeds import ForceHistory, Sample


def forces(stamps: list[float]) -> ForceHistory:
    history = ForceHistory()
    history.watch()
    for t in stamps:
        history.put(Sample(t, (0.0, 0.0, 0.0), 100.0))
    return history


def test_the_hold_ends_at_the_first_sample_stamped_the_delay_after_the_pull() -> None:
    stamps = [5.0 + k / 120 for k in range(120)]
    samples = forces(stamps).samples(5.0, begun=0.0, check=lambda: None)
    assert next(samples).stamp == 5.0  # the pull's sample (the trigger)
    held = keep_hold(samples, 5.0, 0.3)
    assert held == min(t for t in stamps if t >= 5.3)
    assert 5.3 <= held < 5.3 + 1 / 120


def test_no_delay_opens_at_the_pull_without_waiting_for_a_sample() -> None:
    empty = forces([]).samples(5.0, begun=0.0, check=lambda: None)
    assert keep_hold(empty, 5.0, 0.0) == 5.0
