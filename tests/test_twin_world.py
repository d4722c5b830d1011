"""Tests of the composed world: named parts, masses, and long-run stability (twin.world)."""

import time

import mujoco
import numpy as np
import pytest

from groundstation.errors import ConfigError
from groundstation.model.params import HookRod, Quadrotor
from groundstation.twin.bodies import Car, Payload, Trailer
from groundstation.twin.path import paperclip
from groundstation.twin.terrain import Terrain
from groundstation.twin.ugv_controller import UgvController
from groundstation.twin.world import TerrainRevealer, World, WorldConfig


def test_parts_are_addressed_by_prefixed_names():
    world = World(WorldConfig(drone_position=(0.0, 0.0, 1.0), hook_probe=True))
    model = world.model
    for name in (
        "ugv/chassis",
        "ugv/trailer",
        "ugv/dolly",
        "load/body",
        "drone/body",
        "drone/rod",
        "probe/probe",
    ):
        model.body(name)
    for name in ("ugv/throttle", "ugv/steer_left", "drone/thrust_fl", "drone/thrust_rl"):
        model.actuator(name)
    for name in ("ugv/payload_seat", "load/ring_centre", "drone/rod_end", "drone/hook_cup"):
        model.site(name)
    model.hfield("terrain")
    assert model.neq == 0


def test_masses_add_up():
    """Car, trailer, payload and drone masses are the parameter dataclasses' values."""
    world = World(WorldConfig(drone_position=(0.0, 0.0, 1.0)))
    model = world.model
    car, trailer, payload = Car(), Trailer(), Payload()
    ugv_bodies = [i for i in range(model.nbody) if model.body(i).name.startswith("ugv/")]
    ugv_mass = model.body_mass[ugv_bodies].sum()
    expected = (
        car.chassis_mass
        + 4 * car.wheel_mass
        + 2 * 0.01  # 0.01 kg steering knuckles
        + trailer.drawbar_mass
        + trailer.front_mass
        + trailer.rear_mass
        + 4 * trailer.wheel_mass
    )
    assert ugv_mass == pytest.approx(expected)
    assert model.body("load/body").mass[0] == pytest.approx(
        payload.mass + (payload.ring_segments + 2) * payload.part_mass
    )
    drone = model.body("drone/body").mass[0] + model.body("drone/rod").mass[0]
    assert drone == pytest.approx(Quadrotor().mass + HookRod().hook_mass)


def test_payload_starts_on_the_seat():
    world = World(WorldConfig(payload_yaw=np.radians(135)))
    world.step(500)
    seat = world.data.site("ugv/payload_seat").xpos
    load = world.body_pose("load/body")[0]
    np.testing.assert_allclose(load, seat, atol=2e-3)
    assert world.payload_tilt_on_plate() < np.radians(1)


def test_bad_world_config():
    with pytest.raises(ConfigError):
        WorldConfig(timestep=0.02)
    with pytest.raises(ConfigError):
        WorldConfig(drone_position=(0.0, 1.0))
    with pytest.raises(ConfigError):
        World().set_probe([0, 0, 1], [0, 0, 0])


@pytest.mark.parametrize("timestep", [0.001, 0.002])
def test_sixty_seconds_of_laps_on_rough_terrain(timestep):
    """60 s of paperclip laps at 0.5 m/s over the six parts as they appear: no NaN, no
    MuJoCo instability warning, no body faster than 4 m/s, the car on the path."""
    path = paperclip()
    terrain = Terrain(seed=2)
    world = World(
        WorldConfig(car_position=(0.8, 0.0), car_yaw=np.pi / 2, timestep=timestep), terrain
    )
    controller = UgvController(path, 0.5)
    revealer = TerrainRevealer(interval=1.4)
    steps = round(controller.period / timestep)
    worst_e = worst_speed = 0.0
    s_start = path.project(world.car_state().position).s
    start = time.perf_counter()
    while world.time < 60.0:
        revealer(world)
        cmd = controller.update(world.car_state())
        world.set_ugv_command(cmd.steer, cmd.duty)
        world.step(steps)
        worst_e = max(worst_e, abs(cmd.lateral_error))
        speeds = [
            np.linalg.norm(world.body_velocity(world.model.body(b).name)[0])
            for b in range(1, world.model.nbody)
        ]
        worst_speed = max(worst_speed, max(speeds))
        assert np.all(np.isfinite(world.data.qpos)) and np.all(np.isfinite(world.data.qvel))
    wall = time.perf_counter() - start
    laps = (controller.reference_arc_length - s_start) / path.length
    print(
        f"\n60 s at {1000 * timestep:.0f} ms: real-time factor {60.0 / wall:.1f}, "
        f"{laps:.1f} laps, max |e| {100 * worst_e:.1f} cm, max body speed {worst_speed:.2f} m/s, "
        f"payload tilt on plate {np.degrees(world.payload_tilt_on_plate()):.1f} deg"
    )
    assert world.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0
    assert len(terrain.revealed) == terrain.n_parts
    assert worst_speed < 4.0
    assert worst_e < 0.10
