"""Speed of one simulated handover, next to the raw stepping rate of the same scene.

Run: .venv/bin/python bench/bench_handover.py [--repeat N]: before (every step, `fast=False`)
and after (stepping only what can touch, the default). Aim (issue 3): a handover runs at
50x real time or better headless on one core, and the controller's own work costs under 20% of
the raw stepping rate. Figures are medians over --repeat runs, all from this one invocation.
"""

from __future__ import annotations

import argparse
import statistics
import time

from opto_cli.robot import open_robot
from opto_cli.robot.sim import SimRobot
from opto_cli.robot.types import Controls, PersonTiming, RobotConfig


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    for fast in (False, True):
        print(
            "before: every step at the full rate (fast=False)"
            if not fast
            else "after: stepping only what can touch (fast=True, the default)"
        )
        bench(args.repeat, fast)
    return 0


def bench(repeat: int, fast: bool) -> None:
    config = RobotConfig()
    params = Controls(v_max=0.4, x=0.9, y=0.0, z=0.25, f_min=17.0)  # the practice values
    person = PersonTiming()

    started = time.perf_counter()
    robot = open_robot(config)
    opened = time.perf_counter() - started
    assert isinstance(robot, SimRobot)
    robot.fast = fast
    with robot:
        started = time.perf_counter()
        first = robot.handover(params, person, seed=0)
        cold = time.perf_counter() - started

        # Raw stepping: stepSimulation alone, in the scene's initial state.
        p, c = robot._p, robot._c
        steps = 2400
        raw = []
        for _ in range(repeat):
            p.restoreState(robot._state, physicsClientId=c)
            t0 = time.perf_counter()
            for _ in range(steps):
                p.stepSimulation(physicsClientId=c)
            raw.append(steps / (time.perf_counter() - t0))
        raw_rate = statistics.median(raw)

        # Whole handovers (plans cached, as from the second handover to a target on), timing
        # the physics steps inside them too.
        inside = [0.0]
        plain_step = robot._step
        clock = time.perf_counter

        def timed_step() -> None:
            t = clock()
            plain_step()
            inside[0] += clock() - t

        robot._step = timed_step
        walls, in_steps = [], []
        for _ in range(repeat):
            inside[0] = 0.0
            t0 = time.perf_counter()
            result = robot.handover(params, person, seed=0)
            walls.append(time.perf_counter() - t0)
            in_steps.append(inside[0])
        robot._step = plain_step
        assert result == first
    wall = statistics.median(walls)
    share = statistics.median((w - s) / w for w, s in zip(walls, in_steps, strict=True))
    sim_rate = result.duration / wall
    step_rate = 1.0 / config.timestep
    n_steps = round(result.duration / config.timestep)

    print(f"  scene load (open_robot): {opened:.3f} s")
    print(
        f"  raw stepping, same scene: {raw_rate:,.0f} steps/s = "
        f"{raw_rate / step_rate:.0f}x real time ({config.timestep * 1000:.2f} ms steps)"
    )
    print(
        f"  handover (practice values, {result.duration:.2f} s simulated, {n_steps} steps): "
        f"{wall * 1000:.0f} ms wall = {sim_rate:.0f} simulated s per wall s "
        f"({n_steps / wall:,.0f} steps/s)"
    )
    print(f"    first handover to a new target (IK planning included): {cold * 1000:.0f} ms")
    print(f"  ratio handover / raw stepping: {sim_rate / (raw_rate / step_rate):.2f}")
    print(f"    controller's own share of the handover's wall time: {share:.0%}")


if __name__ == "__main__":
    raise SystemExit(main())
