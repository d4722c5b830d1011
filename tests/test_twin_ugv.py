"""Tests of the UGV part and its path-following controller (twin.parts_ugv, twin.ugv_controller).

Measured figures are printed (``pytest -s``) so that the note can quote them.
"""

import numpy as np
import pytest

from groundstation.errors import ConfigError
from groundstation.twin.bodies import Car
from groundstation.twin.parts_ugv import ackermann
from groundstation.twin.path import paperclip
from groundstation.twin.terrain import Terrain
from groundstation.twin.ugv_controller import UgvController, drive
from groundstation.twin.world import TerrainRevealer, World, WorldConfig

SETTLE = 3.0
"""Time allowed for the start from rest before the lateral error is measured [s]."""


def _payload_on_seat(world: World) -> np.ndarray:
    """Payload origin relative to the trailer's seat, in the trailer frame [m]."""
    seat = world.data.site("ugv/payload_seat")
    rot = seat.xmat.reshape(3, 3)
    return rot.T @ (world.body_pose("load/body")[0] - seat.xpos)


def _lap(speed: float, terrain: Terrain | None = None, on_control=None):
    path = paperclip()
    world = World(WorldConfig(car_position=(0.8, 0.0), car_yaw=np.pi / 2), terrain)
    controller = UgvController(path, speed)
    log = drive(world, controller, SETTLE + path.length / speed, on_control=on_control)
    measured = log.time >= SETTLE
    return world, log, measured


def test_ackermann_wheels_share_one_turning_centre():
    car = Car()
    left, right = ackermann(0.3, car)
    assert left > 0.3 > right > 0
    W, T = car.wheelbase, car.steering_track
    assert W / np.tan(left) + T / 2 == pytest.approx(W / np.tan(right) - T / 2)
    assert W / np.tan(left) + T / 2 == pytest.approx(W / np.tan(0.3))
    assert ackermann(-0.3, car) == pytest.approx((-right, -left))
    assert ackermann(0.0, car) == (0.0, 0.0)


def test_drive_model_steady_speed():
    """Constant duty on flat ground settles where C_m1·d = C_m2·v + C_m3 (lab §4.2)."""
    world = World(WorldConfig(car_position=(0.0, -1.5), car_yaw=np.pi / 2))
    duty = 0.12
    for _ in range(120):
        world.set_ugv_command(0.0, duty)
        world.step(25)
    drive_model = world.config.car.drive
    expected = (drive_model.c_m1 * duty - drive_model.c_m3) / drive_model.c_m2
    assert world.car_state().speed == pytest.approx(expected, rel=0.03)


@pytest.mark.parametrize("speed", [0.5, 0.8, 1.0])
def test_paperclip_flat_ground(speed):
    """Flat ground: lateral error < 5 cm over a lap, speed held, payload upright and in place."""
    world, log, m = _lap(speed)
    e = log.lateral_error[m]
    max_e, rms_e = np.abs(e).max(), np.sqrt(np.mean(e**2))
    mean_v = log.speed[m].mean()
    tilt = np.degrees(log.payload_tilt.max())
    slide = np.linalg.norm(_payload_on_seat(world)[:2])
    print(
        f"\nflat {speed} m/s: max|e| {100 * max_e:.2f} cm, rms {100 * rms_e:.2f} cm, mean speed "
        f"{mean_v:.3f} m/s, payload tilt max {tilt:.2f} deg, slide {100 * slide:.2f} cm"
    )
    assert max_e < 0.05
    assert mean_v == pytest.approx(speed, rel=0.03)
    assert tilt < 5.0
    assert slide < 0.02


@pytest.mark.parametrize(("speed", "bound"), [(0.5, 0.10), (0.8, 0.10), (1.0, 0.10)])
def test_paperclip_rough_terrain(speed, bound):
    """The paper's terrain (three seeds), revealed part by part: lateral error under the
    issue's 10 cm, speed held, payload upright on the plate.

    The paper drives its rough terrain at 0.5 m/s; measured up to 2, 5 and 5 cm at 0.5, 0.8
    and 1.0 m/s (16 seeds: 2.8, 4.7 and 5.3 cm). At 1.0 m/s the front wheels skip over bumps
    in the curves and the car understeers with the steering saturated at the authors'
    0.5 rad; without the controller's speed reduction on large lateral errors
    (``LpvGains.slow_down``) one lap in a few drifted out by 10–15 cm. Outcomes are
    chaotic (a 1e-10 m change of the projection can move one lap by 10 cm). The payload
    creeps backwards on the shaken plate (a few cm per lap); it must stay upright on it."""
    worst = 0.0
    for seed in (1, 2, 3):
        terrain = Terrain(seed=seed)
        revealer = TerrainRevealer(interval=1.4)
        world, log, m = _lap(speed, terrain, on_control=revealer)
        assert len(terrain.revealed) == terrain.n_parts
        assert np.all(np.diff([t for t, _ in revealer.log]) >= 1.4 - 1e-9)
        e = log.lateral_error[m]
        max_e, rms_e = np.abs(e).max(), np.sqrt(np.mean(e**2))
        worst = max(worst, max_e)
        mean_v = log.speed[m].mean()
        rel = _payload_on_seat(world)
        print(
            f"\nrough {speed} m/s seed {seed}: max|e| {100 * max_e:.2f} cm, rms "
            f"{100 * rms_e:.2f} cm, mean speed {mean_v:.3f} m/s, payload tilt max "
            f"{np.degrees(log.payload_tilt.max()):.1f} deg, moved {np.round(100 * rel, 1)} cm"
        )
        assert mean_v == pytest.approx(speed, rel=0.1)
        assert world.payload_tilt_on_plate() < np.radians(5)
        assert log.payload_tilt.max() < np.radians(45)  # from vertical, plate slope included
        assert abs(rel[2]) < 0.01  # standing on the plate
        trailer = world.config.trailer
        assert abs(rel[0] + trailer.payload_x - trailer.plate_x) < trailer.plate_half_size[0]
        assert abs(rel[1]) < trailer.plate_half_size[1]
    assert worst < bound


def test_controller_rejects_bad_options():
    with pytest.raises(ConfigError):
        UgvController(paperclip(), speed=0.0)
    with pytest.raises(ConfigError):
        UgvController(paperclip(), speed=1.0, period=-1.0)
