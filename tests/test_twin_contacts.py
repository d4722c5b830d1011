"""The world's contact record (twin.contacts): what the hook touched, when, for how long.

The kinematic hook head (``probe/``) is swept along the payload's x axis at the grasp speed,
through the loop, onto the ring's rim, and beside it.
"""

import mujoco
import numpy as np
import pytest

from groundstation.twin.contacts import ContactRecorder
from groundstation.twin.world import LOAD, PROBE, World, WorldConfig

SPEED = 1.3
"""Probe speed along the payload's x axis [m/s]."""
START_BEHIND = 0.3
"""The probe starts this far behind the ring centre [m]."""


def _sweep(side: float, up: float, duration: float = 0.6):
    """Sweep the probe's cup past the ring centre at (side, up) in the payload frame [m];
    return the recorder, and the time the cup crosses the ring's plane [s, world]."""
    world = World(WorldConfig(car_position=(0.0, 0.0), car_yaw=0.3, hook_probe=True))
    yaw = world.config.probe_yaw()
    forward = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    aside = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    world.set_probe(np.zeros(3), np.zeros(3))
    mujoco.mj_forward(world.model, world.data)
    ring = world.data.site(LOAD + "ring_centre").xpos.copy()
    cup = world.data.site(PROBE + "hook_cup").xpos - world.data.body(PROBE + "probe").xpos
    position = ring - START_BEHIND * forward + side * aside + [0, 0, up] - cup
    world.set_probe(position, np.zeros(3))
    world.step(300)  # the payload settles on the plate, the probe held still
    recorder = ContactRecorder(world, part=PROBE)
    crossing = world.time + START_BEHIND / SPEED
    dt = world.model.opt.timestep
    for _ in range(round(duration / dt)):
        position = position + SPEED * forward * dt
        world.set_probe(position, SPEED * forward)
        world.step()
        recorder.update()
    return recorder, crossing


def test_a_pass_beside_the_loop_touches_nothing():
    recorder, _ = _sweep(side=0.06, up=0.0)
    assert [e for e in recorder.episodes if e.on_payload] == []


@pytest.mark.parametrize("side", [0.02, -0.02])
def test_a_strike_on_the_rim_is_recorded_before_the_cup_reaches_the_loop(side):
    """2 cm aside, the J's tip (ahead of the cup) meets the ring's tube before the cup is in
    the ring's plane: the first payload contact is a ring geom, early, and shallow."""
    recorder, crossing = _sweep(side=side, up=0.0)
    touches = [e for e in recorder.episodes if e.on_payload]
    assert touches, "no contact with the payload was recorded"
    first = touches[0]
    assert first.other_geom.startswith(LOAD + "ring")
    assert first.drone_geom.startswith(PROBE)
    assert crossing - 0.05 < first.first_s < crossing
    assert first.first_s <= first.last_s
    assert 0 <= first.depth_m < 0.01


def test_episodes_end_when_the_geoms_part():
    """A rim strike at 1.3 m/s lasts milliseconds: the episode is closed well before the
    sweep's end, and every episode is ordered by its start."""
    recorder, _ = _sweep(side=0.02, up=0.0, duration=0.8)
    episodes = recorder.episodes
    firsts = [e.first_s for e in episodes]
    assert firsts == sorted(firsts)
    strike = next(e for e in episodes if e.on_payload)
    assert strike.last_s < recorder.world.time - recorder.merge_gap_s
