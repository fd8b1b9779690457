"""A stand-in robot for tests of the session logic that need no physics.

It is deterministic in (params, person, seed) like the real one, and fails the handovers it is
told to, so the runner's repeat and resume paths can be driven exactly. The simulated Sawyer
itself is tested in tests/robot/ and end to end in tests/test_session_e2e.py.
"""

from __future__ import annotations

import random
from collections.abc import Callable

from opto_cli.robot import SIMULATED_SAWYER, Robot
from opto_cli.robot.controls import NAMES
from opto_cli.robot.types import (
    Controls,
    HandoverResult,
    Interval,
    PersonTiming,
    RobotConfig,
)


class FakeRobot(Robot):
    """A stand-in for the simulated Sawyer (recorded as it), each handover made up from its
    arguments; `fail(params, seed)` says which fail (no_release)."""

    name = SIMULATED_SAWYER
    backend = "simulated"
    controls = NAMES  # the simulated Sawyer's: a protocol that tunes the hold runs on it too

    def __init__(self, fail: Callable[[Controls, int], bool] | None = None) -> None:
        self.fail = fail or (lambda params, seed: False)
        self.calls: list[tuple[Controls, int]] = []
        self.closed = False

    def __call__(self, config: RobotConfig, gui: bool = False) -> FakeRobot:
        return self

    def handover(self, params: Controls, person: PersonTiming, seed: int) -> HandoverResult:
        self.calls.append((params, seed))
        rng = random.Random(seed)
        reach = 0.4 / params["v_max"]
        wait = person.reaction_time + rng.random() * 0.1
        t = 0.0
        timeline = []
        for activity, length in (
            ("pick", 1.0),
            ("move", 1.0),
            ("reach", reach),
            ("wait", wait),
            ("release", params.get("release_delay", 0.3)),  # the hold asked, as on the Sawyer
            ("retract", 1.2),
        ):
            timeline.append(Interval("robot", activity, round(t, 4), round(t + length, 4)))
            t += length
        timeline.append(
            Interval("person", "wait", 0.0, round(2.0 + reach + person.reaction_time, 4))
        )
        failed = self.fail(params, seed)
        return HandoverResult(
            success=not failed,
            failure="no_release" if failed else None,
            target=(params["x"], params["y"], params["z"]),
            reached=(params["x"], params["y"], params["z"]),
            peak_speed=params["v_max"],
            release_force=0.0 if failed else params["f_min"] + 0.2,
            duration=round(t, 4),
            timeline=tuple(timeline),
        )

    def close(self) -> None:
        self.closed = True
