"""Take-off and land are sent again while the mocap shows the drone has not heard them (the
high-level commander's packets get no reply): a take-off only to a drone still on the
ground, a land only to one neither descending nor down."""

import asyncio
from types import SimpleNamespace

import numpy as np

from groundstation.campaign.simulated_loop import SimulatedClockLoop
from groundstation.config.mocap_axes import BodyNames
from groundstation.estimate.tracks import BodyTrack
from groundstation.mission import state_machine as sm
from groundstation.mission.commands import COMMAND_RETRY_S, StationCommands

HEIGHT = 1.0  # [m] the take-off's height
LANDED_HOOK_M = 0.25  # [m] the hook's height the landed check takes for down
ROD_M = 0.4  # [m] the hook below the drone


def flown(phase: sm.Phase, height_at) -> tuple[list[float], list[str]]:
    """Take off (or land) a station whose drone is at ``height_at(t)`` [m]; the machine
    leaves ``phase`` 3.5 retry periods later. Returns when the command was sent [s], and the
    notes."""
    loop = SimulatedClockLoop()
    sent, notes = [], []

    async def send(*_args):
        sent.append(loop.time())

    async def arm():
        pass

    def track():
        position = np.array([0.0, 0.0, height_at(loop.time())])
        return BodyTrack(loop.time(), position, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]),
                         np.zeros(3))  # fmt: skip

    start = SimpleNamespace(position_m=np.array([0.0, 0.0, HEIGHT]))
    options = SimpleNamespace(bodies=BodyNames(), mission=SimpleNamespace(drone_start=start),
                              landed_height_m=LANDED_HOOK_M)  # fmt: skip
    station = SimpleNamespace(
        link=SimpleNamespace(land=send, takeoff=send, arm=arm),
        machine=SimpleNamespace(phase=phase), options=options, clock=loop.time,
        tracks={"drone": track()}, rod=object(),
        log=SimpleNamespace(note=lambda t, text, level="info": notes.append(text)),
    )  # fmt: skip
    station.hook = lambda: station.tracks["drone"].position - [0.0, 0.0, ROD_M]
    station._until_heard = StationCommands._until_heard.__get__(station)

    async def mocap():
        while station.machine.phase is phase:
            await asyncio.sleep(0.01)
            station.tracks["drone"] = track()

    async def phase_ends():
        await asyncio.sleep(3.5 * COMMAND_RETRY_S)
        station.machine.phase = sm.Phase.DONE

    command = StationCommands._land if phase is sm.Phase.LAND else StationCommands._takeoff
    args = () if phase is sm.Phase.LAND else (SimpleNamespace(duration_s=2.0),)

    async def main():
        await asyncio.gather(command(station, *args), mocap(), phase_ends())

    try:
        loop.run_until_complete(main())
    finally:
        loop.close()
    return sent, notes


def test_a_land_that_brings_no_descent_is_sent_again():
    sent, notes = flown(sm.Phase.LAND, lambda t: 0.9)
    assert len(sent) == 4  # at 0, then after each retry period without a descent
    assert np.allclose(np.diff(sent), COMMAND_RETRY_S, atol=0.02)
    assert len(notes) == 3 and all("land command" in text for text in notes)


def test_a_descending_or_landed_drone_gets_the_land_once():
    assert flown(sm.Phase.LAND, lambda t: 0.9 - 0.2 * t) == ([0.0], [])
    resting = ROD_M + LANDED_HOOK_M - 0.05  # down, still: waiting for the landed check
    assert flown(sm.Phase.LAND, lambda t: resting) == ([0.0], [])


def test_a_take_off_is_sent_again_only_to_a_drone_still_on_the_ground():
    sent, notes = flown(sm.Phase.TAKEOFF, lambda t: 0.0)
    assert len(sent) == 4 and all("takeoff command" in text for text in notes)
    assert flown(sm.Phase.TAKEOFF, lambda t: 0.5 * t) == ([0.0], [])  # climbing
    assert flown(sm.Phase.TAKEOFF, lambda t: HEIGHT - 0.05) == ([0.0], [])  # there, settling
    stalled = lambda t: min(0.3, 0.5 * t)  # noqa: E731 (rose, then hangs: no second climb)
    assert flown(sm.Phase.TAKEOFF, stalled) == ([0.0], [])
