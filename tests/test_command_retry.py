"""Take-off and land are sent again while the mocap shows the drone not moving towards the
command's height (the high-level commander's packets get no reply)."""

import asyncio
from types import SimpleNamespace

import numpy as np

from groundstation.campaign.simulated_loop import SimulatedClockLoop
from groundstation.estimate.tracks import BodyTrack
from groundstation.mission import state_machine as sm
from groundstation.mission.commands import COMMAND_RETRY_S, StationCommands
from groundstation.mission.mocap_axes import BodyNames

HEIGHT = 1.0  # [m] the take-off's height


def flown(phase: sm.Phase, z0: float, climb_m_s: float) -> tuple[list[float], list[str]]:
    """Take off (or land) a station whose drone starts at ``z0`` [m] and climbs at
    ``climb_m_s`` (negative: descends); the machine leaves ``phase`` 3.5 retry periods later.
    Returns when the command was sent [s], and the notes."""
    loop = SimulatedClockLoop()
    sent, notes = [], []

    async def send(*_args):
        sent.append(loop.time())

    async def arm():
        pass

    def track():
        z = z0 + climb_m_s * loop.time()
        return BodyTrack(loop.time(), np.array([0.0, 0.0, z]), np.zeros(3),
                         np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3))  # fmt: skip

    start = SimpleNamespace(position_m=np.array([0.0, 0.0, HEIGHT]))
    station = SimpleNamespace(
        link=SimpleNamespace(land=send, takeoff=send, arm=arm),
        machine=SimpleNamespace(phase=phase),
        options=SimpleNamespace(bodies=BodyNames(), mission=SimpleNamespace(drone_start=start)),
        clock=loop.time, tracks={"drone": track()},
        log=SimpleNamespace(note=lambda t, text, level="info": notes.append(text)),
    )  # fmt: skip
    station._until_it_moves = StationCommands._until_it_moves.__get__(station)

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
    sent, notes = flown(sm.Phase.LAND, 0.7, 0.0)
    assert len(sent) == 4  # at 0, then after each retry period without a descent
    assert np.allclose(np.diff(sent), COMMAND_RETRY_S, atol=0.02)
    assert len(notes) == 3 and all("land command" in text for text in notes)


def test_a_descending_drone_gets_the_land_once():
    assert flown(sm.Phase.LAND, 0.7, -0.2) == ([0.0], [])


def test_a_take_off_that_brings_no_climb_is_sent_again_until_the_drone_is_up():
    sent, notes = flown(sm.Phase.TAKEOFF, 0.0, 0.0)
    assert len(sent) == 4 and all("takeoff command" in text for text in notes)
    assert flown(sm.Phase.TAKEOFF, 0.0, 0.5) == ([0.0], [])  # climbing
    assert flown(sm.Phase.TAKEOFF, HEIGHT - 0.05, 0.0) == ([0.0], [])  # there, settling
