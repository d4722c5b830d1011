"""The UGV's controller run on the station from the tracked car (mission.ugv_shadow)."""

import numpy as np
import pytest

from groundstation.estimate.tracks import BodyTrack, track_body
from groundstation.mission.options import UGV_TRACKING
from groundstation.mission.ugv_shadow import UgvShadow, car_state
from groundstation.twin.path import paperclip
from groundstation.twin.ugv_controller import UgvController
from groundstation.twin.world import UGV, World, WorldConfig

MOCAP_RATE = 120.0


def test_the_controllers_input_from_a_track():
    yaw = 0.7
    half = yaw / 2
    track = BodyTrack(
        time=1.0,
        position=np.array([0.3, -0.2, 0.05]),
        velocity=np.array([0.5 * np.cos(yaw), 0.5 * np.sin(yaw), 0.0]),
        quaternion_xyzw=np.array([0.0, 0.0, np.sin(half), np.cos(half)]),
        angular_velocity=np.array([0.0, 0.0, 0.4]),
    )
    state = car_state(track)
    assert state.yaw == pytest.approx(yaw)
    assert state.speed == pytest.approx(0.5)
    assert state.lateral_speed == pytest.approx(0.0, abs=1e-12)
    assert state.yaw_rate == pytest.approx(0.4)


def test_the_shadow_commands_the_ugvs_steering():
    """On the paperclip at 0.8 m/s, through the UGV's trackers at 120 Hz, the shadow's
    steering is the UGV controller's within 0.01 rad in 95 % of the frames once it runs;
    the rest lie within a control period of a step in the command (where the curves begin),
    the shadow running at its own phase (measured: median 0.0008 rad, 1.7 % of frames over
    0.03 rad). Before the car moves it says nothing."""
    path = paperclip()
    world = World(WorldConfig(car_position=(0.8, 0.0), car_yaw=np.pi / 2, timestep=0.002))
    controller = UgvController(path, 0.8)
    shadow = UgvShadow(path, 0.8)
    track, errors, next_ugv, next_frame = None, [], 0.0, 0.0
    assert shadow.steer is None
    while world.time < 8.0:
        if world.time + 1e-9 >= next_ugv:
            command = controller.update(world.car_state())
            world.set_ugv_command(command.steer, command.duty)
            next_ugv += controller.period
        world.step()
        if world.time + 1e-9 >= next_frame:
            next_frame += 1.0 / MOCAP_RATE
            position, (w, x, y, z) = world.body_pose(UGV + "chassis")
            track = track_body(track, position, np.array([x, y, z, w]), world.time, UGV_TRACKING)
            shadow.update(track)
            if world.time > 2.0:
                errors.append(shadow.steer - controller.steer)
    errors = np.abs(errors)
    late = np.mean(errors > 0.03)
    print(
        f"\nsteering error: median {np.median(errors):.4f} rad, 95th percentile "
        f"{np.percentile(errors, 95):.4f} rad, over 0.03 rad {100 * late:.1f} % of frames"
    )
    assert np.percentile(errors, 95) < 0.01
    assert late < 0.03  # within one control period of a step in the command
