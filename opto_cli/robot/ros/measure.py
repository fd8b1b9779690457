"""What the bridge measures of a handover, from the arm's messages on the robot's clock: the
reach's peak tool speed (forward kinematics of every joint state during it) and the pull (the
force reading's change since the tare, along the arm file's axis), which ends the wait.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterable

from opto_cli.robot.ros.arm import ForceSource
from opto_cli.robot.ros.feeds import Sample
from opto_cli.robot.types import RobotConfig

Vec3 = tuple[float, float, float]
Outcome = tuple[str, float, float, Vec3]  # (outcome, when, release force, reached)


def peak_speed(
    samples: list[Sample], t_from: float, t_to: float, forward: Callable[[tuple[float, ...]], Vec3]
) -> float:
    """The fastest the tool moved between consecutive joint states stamped in [t_from, t_to]."""
    points = [(s.stamp, forward(s.value)) for s in samples if t_from <= s.stamp <= t_to]
    peak = 0.0
    for (ta, pa), (tb, pb) in itertools.pairwise(points):
        if tb > ta:
            peak = max(peak, math.dist(pa, pb) / (tb - ta))
    return peak


def pull(force: ForceSource, f: Vec3, tare: Vec3) -> float:
    """The pull the wrist reads: the change since the tare, its size or along one axis."""
    if force.axis == "norm":
        return math.dist(f, tare)
    k = "xyz".index(force.axis)
    return force.sign * (f[k] - tare[k])


def watch(
    samples: Iterable[Sample],
    config: RobotConfig,
    force: ForceSource,
    f_min: float,
    reach_end: float,
    where: Callable[[], Vec3],
) -> Outcome:
    """(outcome, when, release force, reached) from the force samples stamped from the reach's
    end: the tare `settle_time` after it (and where the arm stopped then, `where()`), then the
    first pull above f_min, or the release timeout."""
    t_tare = reach_end + config.settle_time
    t_timeout = reach_end + config.release_timeout
    tare: Vec3 | None = None
    reached = (math.nan, math.nan, math.nan)
    for sample in samples:
        if tare is None:
            if sample.stamp >= t_tare:
                tare = sample.value
                reached = where()
            continue
        pulled = pull(force, sample.value, tare)
        if pulled > f_min:
            return "success", sample.stamp, pulled, reached
        if sample.stamp >= t_timeout:
            return "no_release", sample.stamp, 0.0, reached
    raise AssertionError("the force samples never end")  # pragma: no cover
