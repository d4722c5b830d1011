"""Terrain news: the parts of the rough terrain revealed so far, as JSON over UDP on loopback.

The world reveals its terrain part by part while it runs (paper Sec. VI); the station learns
of each reveal here, as it would from a survey in the field, and replans.

Protocol (one JSON object per datagram, UTF-8):

- a client sends ``{"type": "subscribe"}`` to the server's port; any datagram renews the
  subscription, which lapses after ``client_timeout`` seconds of silence;
  ``{"type": "unsubscribe"}`` ends it;
- on subscribing the client gets one ``terrain`` message for every part already revealed,
  then one for each new reveal, pushed to every subscriber::

      {"type": "terrain", "part": 3, "time": 4.2, "spacing": 0.25,
       "half_extent": [1.5, 2.25], "nodes": [[i, j, height], ...]}

  ``time`` is the world time of the reveal [s]; node (row i, column j) lies at
  x = −half_extent[0] + j·spacing, y = −half_extent[1] + i·spacing [m, inertial] and has
  the given height [m]; ``nodes`` lists every node of the part (the datagram is written by
  the station's own :func:`groundstation.mission.news.encode_news`, so both ends share one
  encoder);
- datagrams that are not such JSON objects are counted in ``malformed`` and ignored.
"""

import asyncio
import json
import logging
import time
from collections.abc import Callable

import numpy as np

from groundstation.mission.news import PartGrid, TerrainNews, encode_news
from groundstation.twin.terrain import Terrain

logger = logging.getLogger(__name__)


def part_message(terrain: Terrain, part: int, reveal_time: float) -> bytes:
    """The ``terrain`` datagram of ``part`` revealed at world time ``reveal_time`` [s]."""
    spec = terrain.spec
    heights = terrain.node_heights(revealed_only=False)
    hx, hy = spec.half_extent
    nodes = [
        (i, j, heights[i, j])
        for i in range(heights.shape[0])
        for j in range(heights.shape[1])
        if terrain.part_at(-hx + j * spec.spacing, -hy + i * spec.spacing) == part
    ]
    grid = PartGrid(spec.spacing, (hx, hy), nodes)
    return encode_news(TerrainNews(int(part), float(reveal_time)), grid)


class TerrainNewsServer(asyncio.DatagramProtocol):
    """The news server (module docstring); :meth:`reveal` is a world-runner listener.

    Parameters
    ----------
    terrain
        The world's terrain.
    host, port
        Where to listen (port 0: the OS chooses; see :attr:`address`).
    client_timeout
        Silence after which a subscriber is dropped [s].
    clock
        The server clock [s] (the running loop's in :mod:`sim_bridge.hardware`).
    """

    def __init__(
        self,
        terrain: Terrain,
        host: str = "127.0.0.1",
        port: int = 19870,
        client_timeout: float = 10.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.terrain = terrain
        self.host, self.port = host, port
        self.client_timeout = client_timeout
        self.malformed = 0
        self.sent = 0
        self._clients: dict[tuple, float] = {}
        self._news: list[bytes] = []
        self._transport: asyncio.DatagramTransport | None = None
        self._clock = clock

    async def __aenter__(self) -> "TerrainNewsServer":
        loop = asyncio.get_running_loop()
        await loop.create_datagram_endpoint(lambda: self, local_addr=(self.host, self.port))
        for part in sorted(self.terrain.revealed):
            self._news.append(part_message(self.terrain, part, 0.0))
        return self

    async def __aexit__(self, *exc_info) -> None:
        if self._transport is not None:
            self._transport.close()

    @property
    def address(self) -> tuple[str, int]:
        return self._transport.get_extra_info("sockname")[:2]

    @property
    def clients(self) -> tuple[tuple, ...]:
        now = self._clock()
        return tuple(a for a, seen in self._clients.items() if now - seen < self.client_timeout)

    def connection_made(self, transport) -> None:
        self._transport = transport

    def datagram_received(self, data: bytes, addr) -> None:
        try:
            request = json.loads(data.decode())
            kind = request["type"]
        except (ValueError, TypeError, KeyError, RecursionError):
            self.malformed += 1
            return
        if kind == "unsubscribe":
            self._clients.pop(addr, None)
            return
        if kind != "subscribe":
            self.malformed += 1
            return
        new = addr not in self.clients
        self._clients[addr] = self._clock()
        if new:
            for message in self._news:
                self._send(message, addr)

    def reveal(self, part: int, reveal_time: float) -> None:
        """Publish the reveal of ``part`` at world time ``reveal_time`` [s]."""
        message = part_message(self.terrain, part, reveal_time)
        self._news.append(message)
        for addr in self.clients:
            self._send(message, addr)
        logger.info("terrain part %d revealed at %.2f s", part, reveal_time)

    def _send(self, message: bytes, addr) -> None:
        if self._transport is not None and not self._transport.is_closing():
            self._transport.sendto(message, addr)
            self.sent += 1


def nodes_to_array(message: dict, shape: tuple[int, int]) -> np.ndarray:
    """The heights of a decoded ``terrain`` message on the full grid (NaN elsewhere) [m]."""
    grid = np.full(shape, np.nan)
    for i, j, height in message["nodes"]:
        grid[int(i), int(j)] = float(height)
    return grid
