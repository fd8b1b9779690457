"""The trapezoidal profile every motion is timed with: speed and acceleration caps hold."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from opto_cli.robot.sim import motion

DT = 1.0 / 240.0


@given(
    distance=st.floats(0.001, 2.0),
    v_max=st.floats(0.05, 1.5),
    a_max=st.floats(0.5, 5.0),
)
def test_profile_ends_at_rest_at_the_end_within_its_caps(
    distance: float, v_max: float, a_max: float
) -> None:
    s = motion.trapezoid(distance, v_max, a_max, DT)
    assert s[-1] == distance
    path = np.concatenate([[0.0], s])
    v = np.diff(path) / DT
    assert np.all(v >= -1e-12)
    assert v.max() <= v_max * (1 + 1e-9)
    # Acceleration between steps stays within the bound (the last step may stop a little
    # harder, rounding the profile's end onto a whole step).
    a = np.abs(np.diff(v[:-1])) / DT
    assert a.size == 0 or a.max() <= a_max * (1 + 1e-6)
    assert len(s) * DT == pytest.approx(motion.profile_duration(distance, v_max, a_max), abs=DT)


def test_a_long_line_cruises_at_the_cap_and_a_short_one_never_reaches_it() -> None:
    long = np.diff(np.concatenate([[0.0], motion.trapezoid(0.5, 0.8, 2.0, DT)])) / DT
    assert long.max() == pytest.approx(0.8)
    short = np.diff(np.concatenate([[0.0], motion.trapezoid(0.1, 0.8, 2.0, DT)])) / DT
    assert short.max() < 0.8 * 0.6
    assert motion.profile_peak(0.1, 0.8, 2.0) == pytest.approx(np.sqrt(0.2))


def test_timed_joint_targets_follow_the_path() -> None:
    s = np.array([0.0, 0.1, 0.3])
    q = np.array([[0.0, 1.0], [0.5, 1.0], [1.0, 0.0]])
    targets, velocities = motion.timed(s, q, 0.2, 1.0, DT)
    assert targets[-1] == pytest.approx(q[-1])
    assert np.all(np.diff(targets[:, 0]) >= 0)
    assert velocities[0] == pytest.approx((targets[0] - q[0]) / DT)
