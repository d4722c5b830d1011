"""The drone's clock as seen from the station, from request/reply clock exchanges.

Both links (Crazyflie: the TIME command of :mod:`drivers.crazyflie.commands`; MAVLink:
``TIMESYNC``) measure the drone clock the same way: a few exchanges, the one with the
shortest round trip kept (its midpoint on the station clock is paired with the drone's
reading), and a line through the last exchanges for the skew. The exchange itself is the
link's; the maths is here, once.
"""

import asyncio
import contextlib
import math
from collections import deque
from collections.abc import Awaitable, Callable

import numpy as np

from drivers.errors import LinkError


def station_time() -> float:
    """The station clock [s]: the running event loop's clock.

    That is :func:`time.monotonic` on asyncio's own loops, and the simulated clock on the
    lockstep mission's loop (:mod:`groundstation.campaign.simulated_loop`); call it on the
    loop's thread only (driver threads stamp with :func:`time.monotonic`, the same clock in
    real time).
    """
    return asyncio.get_running_loop().time()


Exchange = Callable[[], Awaitable[tuple[float, float, float] | None]]
"""One clock exchange: (sent, received) [s, station clock] and the drone's reading [s, drone
clock], or None if the drone did not answer."""


class VehicleClock:
    """The vehicle clock as a line of the station clock, from clock exchanges.

    Each exchange gives (station time at its midpoint, vehicle time) [s]; the offset comes
    from the newest, the rate from a least-squares line through the last ``keep`` once they
    span at least ``span`` seconds.
    """

    def __init__(self, keep: int = 16, span: float = 1.0) -> None:
        self._samples: deque[tuple[float, float]] = deque(maxlen=keep)
        self._span = span
        self._line = (math.nan, math.nan, 1.0)

    @property
    def known(self) -> bool:
        """True after the first exchange."""
        return bool(self._samples)

    @property
    def skew(self) -> float:
        """Vehicle clock rate minus the station's; 0 until measurable."""
        return self._line[2] - 1

    def add(self, station: float, vehicle: float) -> None:
        """One exchange: ``vehicle`` [s] read at ``station`` [s]."""
        self._samples.append((station, vehicle))
        points = np.array(self._samples)
        newest = points[-1, 0]
        if len(points) >= 3 and newest - points[0, 0] >= self._span:
            rate, intercept = np.polyfit(points[:, 0] - newest, points[:, 1], 1)
        else:
            rate, intercept = 1.0, points[-1, 1]
        self._line = (newest, float(intercept), float(rate))

    def to_vehicle(self, station: float) -> float:
        """Vehicle clock [s] at ``station`` [s]; NaN before the first exchange."""
        reference, vehicle, rate = self._line
        return vehicle + rate * (station - reference)


async def quickest_exchange(exchange: Exchange, samples: int) -> tuple[float, float, float] | None:
    """Run ``exchange`` ``samples`` times, one after the other; keep the shortest round trip.

    Returns
    -------
    tuple or None
        (round trip [s], station time at its midpoint [s], drone time [s]) of the quickest
        answered exchange; None if none was answered.
    """
    best = None
    for _ in range(samples):
        answer = await exchange()
        if answer is None:
            continue
        sent, received, drone = answer
        if best is None or received - sent < best[0]:
            best = (received - sent, (sent + received) / 2, drone)
    return best


async def keep_synchronised(synchronise: Callable[[], Awaitable[None]], interval: float) -> None:
    """Call ``synchronise`` every ``interval`` [s] forever; a :class:`LinkError` skips a turn."""
    while True:
        await asyncio.sleep(interval)
        with contextlib.suppress(LinkError):
            await synchronise()
