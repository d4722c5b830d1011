"""The release at the target, against a stand-in station whose drone goes where it is told."""

import asyncio
from types import SimpleNamespace

import numpy as np
import pytest

from groundstation.campaign.simulated_loop import SimulatedClockLoop
from groundstation.config.mocap_axes import BodyNames
from groundstation.estimate.tracks import ring_centre
from groundstation.mission.events import FlownPlan
from groundstation.mission.release import (
    FREE_M,
    RETRY_HEIGHTS_M,
    CaughtError,
    ReleaseSettings,
    cup_below_centre,
    release_payload,
)


def track(position, yaw=0.0):
    return SimpleNamespace(
        position=np.array(position, float), velocity=np.zeros(3),
        quaternion_xyzw=np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)]),
    )  # fmt: skip


class Drone:
    """A link whose go-to moves the tracked drone (and the hook under it) at once; the
    payload rests once the drone is 0.55 m above it, and follows the drone's first
    ``caught`` back-outs."""

    def __init__(self, station, caught: int, tips: bool = False):
        self.station, self.caught, self.tips = station, caught, tips
        self.gotos, self.shifts = [], []

    @property
    def backed_out(self) -> int:
        """Back-outs asked so far: the go-tos that move the drone 0.3 m or more across the
        ground (the leg away from the loop; the others go down or a few centimetres)."""
        moves = np.diff(np.array(self.gotos)[:, :2], axis=0) if len(self.gotos) > 1 else []
        return int(sum(np.linalg.norm(m) >= 0.3 for m in moves))

    async def goto(self, position, yaw, duration):
        tracks = self.station.tracks
        caught = self.backed_out < self.caught
        self.gotos.append(np.array(position))
        move = np.array(position, float) - tracks["drone"].position
        if caught and np.linalg.norm(move[:2]) >= 0.3 and self.tips:  # pulled onto its side
            side = np.cross([0.0, 0.0, 1.0], np.append(move[:2] / np.linalg.norm(move[:2]), 0))
            tracks["payload"].quaternion_xyzw = np.append(
                np.sin(np.pi / 4) * side, np.cos(np.pi / 4)
            )
        elif caught and np.linalg.norm(move[:2]) >= 0.3:  # a caught payload is dragged along
            tracks["payload"].position[:2] += move[:2]
        tracks["drone"].position = np.array(position, float)
        payload = tracks["payload"].position
        payload[2] = max(position[2] - 0.6, 0.075)  # it hangs 0.6 m below, then rests

    def send_shift(self, plan_id, shift, unloaded=False):
        self.shifts.append((plan_id, unloaded))
        return True


def stand_in(caught: int, tips: bool = False):
    """The carry ended at the target's yaw, 90°: the hook's bar points along +y, and the loop
    on it (the payload's x axis) 10° from it; the cup hangs 1 cm beside the loop's centre.
    The hook is caught in the loop for the first ``caught`` back-outs."""
    payload = track([1.01, 1.1, 0.2], yaw=np.pi / 2 + np.radians(10))
    station = SimpleNamespace(
        options=SimpleNamespace(bodies=BodyNames()),
        tracks={"drone": track([1.0, 1.1, 0.8], yaw=np.pi / 2), "payload": payload},
        machine=SimpleNamespace(active=FlownPlan(5, 1, 0.0, 16.5, 9.0)),
        clock=lambda: asyncio.get_running_loop().time(),
    )
    station.link = Drone(station, caught, tips)
    hook_under_drone = lambda: station.tracks["drone"].position - [0.0, 0.0, 0.4]  # noqa: E731
    station.hook = hook_under_drone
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
    station = stand_in(caught=0)
    settings = ReleaseSettings(descent_speed_m_s=1.0)
    assert run(release_payload(station, settings)) == 1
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


def test_a_payload_the_hook_pulls_onto_its_side_counts_as_caught():
    """Its bottom stays where it was set down; its loop follows the J (run 92 of session 14's
    class campaign landed with the ring still on the tip)."""
    station = stand_in(caught=1, tips=True)
    notes = []
    run(release_payload(station, ReleaseSettings(descent_speed_m_s=1.0), notes.append))
    assert len(notes) == 1 and "the payload's loop followed" in notes[0]


def test_a_hook_caught_once_is_set_down_again_and_backed_out_lower():
    station = stand_in(caught=1)
    notes = []
    attempts = run(release_payload(station, ReleaseSettings(descent_speed_m_s=1.0), notes.append))
    assert attempts == 2
    assert len(notes) == 1 and "caught" in notes[0] and "-0.4 cm" in notes[0]
    gotos = station.link.gotos
    away = [
        i for i in range(1, len(gotos)) if np.linalg.norm(gotos[i][:2] - gotos[i - 1][:2]) >= 0.3
    ]
    first, second = gotos[away[0] - 2], gotos[away[1] - 2]  # the centred pose of each attempt
    payload = station.tracks["payload"].position
    assert second[2] - first[2] == pytest.approx(RETRY_HEIGHTS_M[1], abs=1e-9)
    # set down again where the payload now is (it followed the leg away, not the free one)
    assert np.linalg.norm(second[:2] - payload[:2]) < FREE_M + 0.01


def test_a_hook_still_caught_after_every_attempt_is_a_release_error():
    station = stand_in(caught=len(RETRY_HEIGHTS_M))
    with pytest.raises(CaughtError, match="caught"):
        run(release_payload(station, ReleaseSettings(descent_speed_m_s=1.0)))
    assert station.link.backed_out == len(RETRY_HEIGHTS_M)
