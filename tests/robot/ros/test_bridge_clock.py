"""The bridge reads the pull from the force samples' own stamps, not from when it looked: a
bridge running behind the robot's clock (a loaded machine) still sees a pull that began before
it started watching, and samples of a robot heard before this handover (a restarted robot, whose
clock starts again) never count."""

from __future__ import annotations

import queue
from collections import deque
from types import SimpleNamespace

from opto_cli.robot.ros.bridge import FORCE_HISTORY, RosArm, _Sample


def bridge(history: list[_Sample], coming: list[_Sample]) -> SimpleNamespace:
    later: queue.Queue[_Sample] = queue.Queue()
    for s in coming:
        later.put(s)
    return SimpleNamespace(
        _recent_forces=deque(history, maxlen=FORCE_HISTORY),
        _forces=later,
        _check=lambda: None,
    )


def take(fake: SimpleNamespace, t_from: float, begun: float, n: int) -> list[float]:
    samples = RosArm._force_samples(fake, t_from, begun)  # type: ignore[arg-type]
    return [next(samples).stamp for _ in range(n)]


def test_samples_heard_before_the_bridge_looked_count_in_stamp_order() -> None:
    heard = [_Sample(t, (0.0, 0.0, 0.0), 100.0 + t) for t in (5.2, 5.0, 5.1, 4.9)]
    fake = bridge(heard, [_Sample(5.3, (0.0, 0.0, 0.0), 106.0), _Sample(5.1, (0, 0, 0), 106.1)])
    # from the reach's end at 5.0: the heard ones in order, then the new one; 5.1 never twice
    assert take(fake, 5.0, begun=50.0, n=4) == [5.0, 5.1, 5.2, 5.3]


def test_a_restarted_robots_old_samples_never_count() -> None:
    old = [_Sample(t, (0.0, 0.0, 40.0), 10.0) for t in (30.0, 31.0)]  # the robot before
    new = [_Sample(t, (0.0, 0.0, 0.0), 60.0 + t) for t in (2.0, 2.1)]
    fake = bridge(old + new, [_Sample(2.2, (0.0, 0.0, 0.0), 63.0)])
    assert take(fake, 2.0, begun=50.0, n=3) == [2.0, 2.1, 2.2]
