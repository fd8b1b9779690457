"""A picture of one handover: keyframes of the reach and the release, side by side.

Rendered headless with pybullet's TinyRenderer (no display, no GPU) and composed with
matplotlib. The handover runs twice: once to find when its phases happen, once to take the
pictures at those moments; it is deterministic, so both runs are the same handover.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from opto_cli.errors import OptoError
from opto_cli.robot.sim import SimRobot
from opto_cli.robot.types import Controls, HandoverResult, PersonTiming, RobotConfig

WIDTH, HEIGHT = 400, 330  # pixels per keyframe
EYE = (0.62, -2.05, 0.62)  # camera: on the robot's right, looking across at the person
LOOK_AT = (0.72, 0.12, -0.12)


def _when(result: HandoverResult, agent: str, activity: str) -> tuple[float, float] | None:
    for iv in result.timeline:
        if iv.agent == agent and iv.activity == activity:
            return iv.start, iv.end
    return None


def keyframes(result: HandoverResult) -> list[tuple[float, str]]:
    """The moments to picture: the reach (start, halfway, arrival) and the release."""
    reach = _when(result, "robot", "reach")
    if reach is None:
        return []
    frames = [
        (reach[0], "reach begins"),
        ((reach[0] + reach[1]) / 2, "reaching"),
        (reach[1], "at the handover position"),
    ]
    release = _when(result, "robot", "release")
    if release is not None:
        frames.append((release[0], "pull exceeds F_min: release"))
        frames.append((min(release[1] + 0.8, result.duration), "the person takes it"))
    else:
        wait = _when(result, "robot", "wait")
        if wait is not None:
            frames.append((wait[1], "no release: time out"))
    return frames


def render_handover(
    params: Controls,
    person: PersonTiming,
    seed: int,
    out: Path,
    config: RobotConfig = RobotConfig(),
) -> HandoverResult:
    """Run one handover headless and write its keyframes to `out` (PNG). Returns its result."""
    out = Path(out)
    if out.suffix.lower() != ".png":
        raise OptoError(f"the picture is written as PNG; {out} does not end in .png")
    parent = out.resolve().parent
    if not parent.is_dir():
        raise OptoError(f"cannot write {out}: the folder {parent} does not exist")
    if not os.access(parent, os.W_OK) or (out.exists() and not os.access(out, os.W_OK)):
        raise OptoError(f"cannot write {out}: permission denied")

    with SimRobot(config, fast=False) as robot:  # pictures need every step
        result = robot.handover(params, person, seed)
        moments = keyframes(result)
        if not moments:
            raise OptoError(
                f"nothing to picture: the handover to {list(result.target)} failed before the "
                f"reach ({result.failure})"
            )
        dt = config.timestep
        frames = {max(1, round(t / dt)): label for t, label in moments}
        images: list[tuple[str, float, NDArray[np.uint8]]] = []
        p, c = robot._p, robot._c
        view = p.computeViewMatrix(EYE, LOOK_AT, (0, 0, 1), physicsClientId=c)
        proj = p.computeProjectionMatrixFOV(48, WIDTH / HEIGHT, 0.05, 6.0, physicsClientId=c)

        def grab(label: str) -> None:
            _, _, rgba, _, _ = p.getCameraImage(
                WIDTH,
                HEIGHT,
                view,
                proj,
                renderer=p.ER_TINY_RENDERER,
                shadow=1,
                lightDirection=(0.6, -0.8, 2.0),
                physicsClientId=c,
            )
            pixels = np.reshape(np.asarray(rgba, dtype=np.uint8), (HEIGHT, WIDTH, 4))[:, :, :3]
            step = next(k for k, v in frames.items() if v == label)
            images.append((label, step * dt, pixels.copy()))

        again = robot.run(params, person, seed, frames=frames, grab=grab)
        if again != result:  # the two runs must be the same handover
            raise RuntimeError("handover is not deterministic: the rendering run differed")
    _compose(images, params, result, out)
    return result


def _compose(
    images: list[tuple[str, float, NDArray[np.uint8]]],
    params: Controls,
    result: HandoverResult,
    out: Path,
) -> None:
    from opto_cli.outfolder import quiet_matplotlib

    quiet_matplotlib()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(images)
    dpi = 100
    fig, axes = plt.subplots(
        1, n, figsize=(n * WIDTH / dpi, HEIGHT / dpi + 0.75), dpi=dpi, squeeze=False
    )
    for ax, (label, t, pixels) in zip(axes[0], images, strict=True):
        ax.imshow(pixels)
        ax.set_title(f"{label}\nt = {t:.2f} s", fontsize=10)
        ax.axis("off")
    outcome = "success" if result.success else f"failed: {result.failure}"
    fig.suptitle(
        f"Handover V_max {params['v_max']:g} m/s to "
        f"({params['x']:g}, {params['y']:g}, {params['z']:g}) m, "
        f"F_min {params['f_min']:g} N: {outcome}; peak speed {result.peak_speed:.2f} m/s, "
        f"released at {result.release_force:.1f} N",
        fontsize=11,
    )
    fig.subplots_adjust(left=0.005, right=0.995, bottom=0.01, top=0.80, wspace=0.02)
    try:
        fig.savefig(out, dpi=dpi)
    except OSError as exc:
        raise OptoError(f"cannot write {out}: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)
