"""The release at the target, against a stand-in station whose drone goes where it is told."""

import asyncio
from types import SimpleNamespace

import numpy as np
import pytest

from groundstation.campaign.simulated_loop import SimulatedClockLoop
from groundstation.mission.events import FlownPlan
from groundstation.mission.release import ReleaseError, ReleaseSettings, release_payload
from groundstation.mission.report import BodyNames
from groundstation.plan.forecast import PayloadForecast


def track(position):
    return SimpleNamespace(
        position=np.array(position, float), velocity=np.zeros(3),
        quaternion_xyzw=np.array([0.0, 0.0, 0.0, 1.0]),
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
    times = np.arange(0.0, 16.55, 0.05)
    states = np.zeros((len(times), 17))
    states[:, 3] = 0.5  # the hook moves along +x at 0.5 m/s …
    forecast = PayloadForecast(
        times, np.zeros((len(times), 3)), np.tile([0.3, 0.0, 0.0], (len(times), 1)),
        np.zeros(len(times)),
    )  # … the payload at 0.3 m/s: the hook entered the loop along +x  # fmt: skip
    station = SimpleNamespace(
        options=SimpleNamespace(bodies=BodyNames()),
        tracks={"drone": track([1.0, 1.1, 0.8]), "payload": track([1.0, 1.1, 0.2])},
        machine=SimpleNamespace(active=FlownPlan(5, 1, 0.0, 16.5, 9.0)),
        outcomes={5: SimpleNamespace(times=times, states=states, forecast=forecast)},
        clock=lambda: asyncio.get_running_loop().time(),
    )
    station.link = Drone(station, caught)
    hook_at_payload = lambda: station.tracks["payload"].position.copy()  # noqa: E731
    hook_under_drone = lambda: station.tracks["drone"].position - [0.0, 0.0, 0.4]  # noqa: E731
    station.hook = hook_at_payload if caught else hook_under_drone
    return station


def run(coroutine):
    """On the simulated clock: the release's waits cost no wall time."""
    loop = SimulatedClockLoop()
    try:
        return loop.run_until_complete(coroutine)
    finally:
        loop.close()


def test_the_payload_is_set_down_and_the_hook_backed_out_against_its_entry():
    station = stand_in(caught=False)
    settings = ReleaseSettings(descent_speed_m_s=1.0)
    run(release_payload(station, settings))
    down, hold, away = station.link.gotos
    assert down[2] == pytest.approx(0.8 - settings.max_descent_m)
    assert away[0] == pytest.approx(hold[0] - settings.back_out_m)  # back along −x
    assert away[1] == pytest.approx(hold[1]) and away[2] == pytest.approx(hold[2])
    assert station.link.shifts == [(5, True)]  # the drone no longer carries the payload


def test_a_hook_still_caught_in_the_loop_is_a_release_error():
    station = stand_in(caught=True)
    with pytest.raises(ReleaseError, match="caught"):
        run(release_payload(station, ReleaseSettings(descent_speed_m_s=1.0)))
