"""The bridge reads the pull from the force samples' own stamps, not from when it looked: a
bridge running behind the robot's clock (a loaded machine) still sees a pull that began before
it started watching, and samples of a robot heard before this handover (a restarted robot, whose
clock starts again) never count."""

from __future__ import annotations

from opto_cli.robot.ros.feeds import ForceHistory, Sample


def history(heard: list[Sample], coming: list[Sample]) -> ForceHistory:
    """The samples heard before the bridge looked, and those that come while it watches."""
    forces = ForceHistory()
    forces.recent.extend(heard)
    for s in coming:
        forces.coming.put(s)
    return forces


def take(forces: ForceHistory, t_from: float, begun: float, n: int) -> list[float]:
    samples = forces.samples(t_from, begun, lambda: None)
    return [next(samples).stamp for _ in range(n)]


def test_samples_heard_before_the_bridge_looked_count_in_stamp_order() -> None:
    heard = [Sample(t, (0.0, 0.0, 0.0), 100.0 + t) for t in (5.2, 5.0, 5.1, 4.9)]
    fake = history(heard, [Sample(5.3, (0.0, 0.0, 0.0), 106.0), Sample(5.1, (0, 0, 0), 106.1)])
    # from the reach's end at 5.0: the heard ones in order, then the new one; 5.1 never twice
    assert take(fake, 5.0, begun=50.0, n=4) == [5.0, 5.1, 5.2, 5.3]


def test_a_restarted_robots_old_samples_never_count() -> None:
    old = [Sample(t, (0.0, 0.0, 40.0), 10.0) for t in (30.0, 31.0)]  # the robot before
    new = [Sample(t, (0.0, 0.0, 0.0), 60.0 + t) for t in (2.0, 2.1)]
    fake = history(old + new, [Sample(2.2, (0.0, 0.0, 0.0), 63.0)])
    assert take(fake, 2.0, begun=50.0, n=3) == [2.0, 2.1, 2.2]
