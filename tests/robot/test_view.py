"""The robot's window looks from the participant's eyes at the robot."""

from __future__ import annotations

import numpy as np
import pybullet as p

from opto_cli.robot.sim import scene


def test_the_window_camera_sits_at_the_participants_eyes() -> None:
    distance, yaw, pitch, target = scene.participant_camera()
    view = np.array(p.computeViewMatrixFromYawPitchRoll(target, distance, yaw, pitch, 0, 2))
    camera = np.linalg.inv(view.reshape(4, 4).T)[:3, 3]
    assert np.allclose(camera, scene.EYE, atol=1e-6)
    assert scene.EYE[0] > scene.LOOK[0]  # from the person's side, toward the robot
