"""The release at the target, against a stand-in station whose drone goes where it is told."""

import asyncio
from types import SimpleNamespace

import numpy as np
import pytest

from groundstation.campaign.simulated_loop import SimulatedClockLoop
from groundstation.mission.estimate import ring_centre
from groundstation.mission.events import FlownPlan
from groundstation.mission.release import (
    FREE_M,
    ReleaseError,
    ReleaseSettings,
    cup_below_centre,
    release_payload,
)
from groundstation.mission.report import BodyNames


def track(position, yaw=0.0):
    return SimpleNamespace(
        position=np.array(position, float), velocity=np.zeros(3),
        quaternion_xyzw=np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)]),
    )  # fmt: skip


class Drone:
    """A link whose go-to moves the tracked drone (and the hook under it) at once; the
    payload rests once the drone is 0.55 m above it."""

    def __init__(self, station, caught: bool):
        self.station, self.caught = station, caught
        self.gotos, self.shifts = [], []

    async def goto(self, position, yaw, duration):
        self.gotos.append(np.array(position))
        tracks = self.station.tracks
        tracks["drone"].position = np.array(position, float)
        payload = tracks["payload"].position
        payload[2] = max(position[2] - 0.6, 0.075)  # it hangs 0.6 m below, then rests

    def send_shift(self, plan_id, shift, unloaded=False):
        self.shifts.append((plan_id, unloaded))
        return True


def stand_in(caught: bool):
    """The carry ended at the target's yaw, 90°: the hook's bar points along +y, and the loop
    on it (the payload's x axis) 10° from it; the cup hangs 1 cm beside the loop's centre."""
    payload = track([1.01, 1.1, 0.2], yaw=np.pi / 2 + np.radians(10))
    station = SimpleNamespace(
        options=SimpleNamespace(bodies=BodyNames()),
        tracks={"drone": track([1.0, 1.1, 0.8], yaw=np.pi / 2), "payload": payload},
        machine=SimpleNamespace(active=FlownPlan(5, 1, 0.0, 16.5, 9.0)),
        clock=lambda: asyncio.get_running_loop().time(),
    )
    station.link = Drone(station, caught)
    hook_at_payload = lambda: station.tracks["payload"].position.copy()  # noqa: E731
    hook_under_drone = lambda: station.tracks["drone"].position - [0.0, 0.0, 0.4]  # noqa: E731
    station.hook = hook_at_payload if caught else hook_under_drone
    station.hook_cup = lambda: station.tracks["drone"].position - [0.0, 0.0, 0.4]
    return station


def run(coroutine):
    """On the simulated clock: the release's waits cost no wall time."""
    loop = SimulatedClockLoop()
    try:
        return loop.run_until_complete(coroutine)
    finally:
        loop.close()


def test_the_payload_is_set_down_and_the_hook_centred_and_backed_out_along_the_loop():
    station = stand_in(caught=False)
    settings = ReleaseSettings(descent_speed_m_s=1.0)
    run(release_payload(station, settings))
    down, _hold, centred, freed, away = station.link.gotos
    assert down[2] == pytest.approx(0.8 - settings.max_descent_m)
    payload = station.tracks["payload"]
    ring = ring_centre(payload)
    cup = centred - [0.0, 0.0, 0.4]
    axis = np.array([np.cos(np.pi / 2 + np.radians(10)), np.sin(np.pi / 2 + np.radians(10))])
    across = np.array([-axis[1], axis[0]])
    assert (cup - ring)[:2] @ across == pytest.approx(0.0, abs=1e-12)  # on the loop's axis
    assert cup[2] == pytest.approx(ring[2] - cup_below_centre())  # the J's middle on its centre
    assert cup_below_centre() == pytest.approx(0.004)
    np.testing.assert_allclose((freed - centred)[:2], -FREE_M * axis, atol=1e-12)  # tip at +y
    back = away - freed
    np.testing.assert_allclose(back[:2], -settings.back_out_m * axis, atol=1e-12)
    assert back[2] == pytest.approx(0.0)
    assert station.link.shifts == [(5, True)]  # the drone no longer carries the payload


def test_a_hook_still_caught_in_the_loop_is_a_release_error():
    station = stand_in(caught=True)
    with pytest.raises(ReleaseError, match="caught"):
        run(release_payload(station, ReleaseSettings(descent_speed_m_s=1.0)))
