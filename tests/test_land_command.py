"""The land command is sent again while the mocap shows no descent (lost on the radio)."""

import asyncio
from types import SimpleNamespace

import numpy as np

from groundstation.campaign.simulated_loop import SimulatedClockLoop
from groundstation.mission import state_machine as sm
from groundstation.mission.commands import LAND_RETRY_S, StationCommands
from groundstation.mission.estimate import BodyTrack
from groundstation.mission.mocap_axes import BodyNames


def landing(descent_m_s: float, until_s: float) -> tuple[list[float], list[str]]:
    """Land a station whose drone descends at ``descent_m_s`` and which is told it landed
    ``until_s`` after the command; returns when the land was sent, and the notes."""
    loop = SimulatedClockLoop()
    sent, notes = [], []

    async def land():
        sent.append(loop.time())

    station = SimpleNamespace(
        link=SimpleNamespace(land=land), options=SimpleNamespace(bodies=BodyNames()),
        machine=SimpleNamespace(phase=sm.Phase.LAND), clock=loop.time,
        log=SimpleNamespace(note=lambda t, text, level="info": notes.append(text)),
    )  # fmt: skip

    def track():
        z = 1.0 - descent_m_s * loop.time()
        return BodyTrack(loop.time(), np.array([0.0, 0.0, z]), np.zeros(3),
                         np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3))  # fmt: skip

    station.tracks = {"drone": track()}

    async def mocap():
        while station.machine.phase is sm.Phase.LAND:
            await asyncio.sleep(0.01)
            station.tracks["drone"] = track()

    async def told_landed():
        await asyncio.sleep(until_s)
        station.machine.phase = sm.Phase.DONE

    async def main():
        await asyncio.gather(StationCommands._land(station), mocap(), told_landed())

    try:
        loop.run_until_complete(main())
    finally:
        loop.close()
    return sent, notes


def test_a_land_that_brings_no_descent_is_sent_again():
    sent, notes = landing(descent_m_s=0.0, until_s=3.5 * LAND_RETRY_S)
    assert len(sent) == 4  # at 0, then after each retry period without a descent
    assert np.allclose(np.diff(sent), LAND_RETRY_S, atol=0.02)
    assert all("sending it again" in text for text in notes) and len(notes) == 3


def test_a_descending_drone_gets_the_land_once():
    sent, notes = landing(descent_m_s=0.2, until_s=3.5 * LAND_RETRY_S)
    assert sent == [0.0] and notes == []
