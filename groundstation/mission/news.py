"""Terrain news: the simulated world telling the station that a terrain part is revealed.

In the paper's rough-terrain scenario (Sec. VI-B) the terrain is discovered part by part
during the flight, each part at least 1.4 s after the last. The world's news server
(``sim_bridge.terrain_news``) speaks UTF-8 JSON objects over UDP on loopback: the station
sends ``{"type": "subscribe"}`` (and again at least every few seconds to stay subscribed),
and receives one object per revealed part, those revealed before first::

    {"type": "terrain", "part": 3, "time": 4.2, "spacing": 0.25,
     "half_extent": [1.5, 2.25], "nodes": [[i, j, height], ...]}

The station needs ``part`` (the :class:`groundstation.twin.terrain.Terrain` index) and
``time`` (world time of the reveal [s]); the node heights are the twin's own terrain's,
drawn from the mission's seed, and are checked for form only. :func:`encode_news` writes the
datagram (the world's news server uses it too), :func:`decode_news` reads it. Anything else
raises :class:`NewsError`, and nothing else escapes the decoder: not JSON's ``NaN`` or
``Infinity``, nor numbers that overflow a float, nor integers of more digits than Python
parses; the station counts and drops the datagram.
"""

import asyncio
import json
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from groundstation.errors import HookgraspError

MAX_DATAGRAM = 65_507
"""Longest UDP payload [bytes]."""
SUBSCRIBE = b'{"type":"subscribe"}'
"""What the station sends to subscribe, and to renew its subscription."""
UNSUBSCRIBE = b'{"type":"unsubscribe"}'
RENEW_PERIOD_S = 2.0
"""The subscription is renewed this often [s]."""
MAX_PART = 4095
"""Highest part index accepted: a terrain has a few dozen parts, and the station keeps a set of
the parts it was told of, which hostile news must not grow without bound."""

logger = logging.getLogger(__name__)


class NewsError(HookgraspError, ValueError):
    """A news datagram that breaks the format of the module docstring."""


@dataclass(frozen=True)
class TerrainNews:
    """Terrain part ``part`` was revealed at world time ``time_s`` [s]."""

    part: int
    time_s: float

    def __post_init__(self) -> None:
        part = self.part
        if isinstance(part, bool) or not isinstance(part, int) or not 0 <= part <= MAX_PART:
            raise NewsError(f"part: expected an index 0…{MAX_PART}, got {_show(part)}")
        if not _finite(self.time_s) or self.time_s < 0:
            raise NewsError(f"time: expected a finite time >= 0, got {_show(self.time_s)}")


def _finite(value: object) -> bool:
    """True for an int or float (not a bool) that is a finite float."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # an int beyond the range of a float
        return False


def _show(value: object) -> str:
    """A short description of ``value`` for an error message (no huge int is converted)."""
    if isinstance(value, int) and value.bit_length() > 64:
        return f"an integer of {value.bit_length()} bits"
    return f"{value!r:.40}"


def _refuse_constant(name: str) -> float:
    raise NewsError(f"not a finite number: {name}")


@dataclass(frozen=True)
class PartGrid:
    """The grid fields of a ``terrain`` datagram: where the part's nodes lie and their heights.

    Node (row i, column j) lies at x = −half_extent[0] + j·spacing,
    y = −half_extent[1] + i·spacing [m, inertial]; ``nodes`` holds (i, j, height [m]).
    """

    spacing: float
    half_extent: tuple[float, float]
    nodes: Sequence[tuple[int, int, float]]


HEIGHT_DIGITS = 5
"""Decimals of a node height on the wire (10 µm): a part's datagram stays a few KB."""


def encode_news(news: TerrainNews, grid: PartGrid | None = None) -> bytes:
    """The ``terrain`` datagram of ``news`` (module docstring), with ``grid``'s fields if given.

    ``time`` is written exactly; node heights are rounded to :data:`HEIGHT_DIGITS` decimals.
    :class:`NewsError` if a grid number is NaN or infinite (JSON has no such numbers).
    """
    message = {"type": "terrain", "part": int(news.part), "time": float(news.time_s)}
    if grid is not None:
        message["spacing"] = float(grid.spacing)
        message["half_extent"] = [float(v) for v in grid.half_extent]
        message["nodes"] = [
            [int(i), int(j), round(float(height), HEIGHT_DIGITS)] for i, j, height in grid.nodes
        ]
    try:
        text = json.dumps(message, separators=(",", ":"), allow_nan=False)
    except ValueError as error:
        raise NewsError(f"part {news.part}: {error}") from None
    return text.encode()


def _check_nodes(nodes: object) -> None:
    if not isinstance(nodes, list):
        raise NewsError("nodes: expected a list of [row, column, height]")
    for node in nodes:
        if not (isinstance(node, list) and len(node) == 3):
            raise NewsError(f"nodes: expected [row, column, height], got {node!r:.40}")
        row, column, height = node
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in (row, column)):
            raise NewsError(f"nodes: row and column must be integers, got {node!r:.40}")
        if not _finite(height):
            raise NewsError(f"nodes: height must be a finite number, got {node!r:.40}")


def decode_news(data: bytes) -> TerrainNews:
    """Parse one datagram; :class:`NewsError` if it is not terrain news."""
    if not isinstance(data, bytes | bytearray) or len(data) > MAX_DATAGRAM:
        raise NewsError(f"expected at most {MAX_DATAGRAM} bytes of JSON")
    try:
        message = json.loads(bytes(data).decode("utf-8"), parse_constant=_refuse_constant)
    except NewsError:
        raise
    except (ValueError, RecursionError) as error:  # UTF-8, JSON, and int digit limit errors
        raise NewsError(f"not UTF-8 JSON: {error}") from None
    if not isinstance(message, dict) or message.get("type") != "terrain":
        raise NewsError('expected a JSON object with "type": "terrain"')
    missing = {"part", "time"} - set(message)
    if missing:
        raise NewsError(f"missing {sorted(missing)}")
    if "nodes" in message:
        _check_nodes(message["nodes"])
    return TerrainNews(message["part"], message["time"])


class _Inbox(asyncio.DatagramProtocol):
    def __init__(self, queue: asyncio.Queue) -> None:
        self.queue = queue

    def datagram_received(self, data: bytes, addr) -> None:
        if not self.queue.full():
            self.queue.put_nowait(data)


async def receive_news(
    address: tuple[str, int],
    on_news: Callable[[TerrainNews], None],
    on_bad: Callable[[NewsError], None],
) -> None:
    """Subscribe to the news server at ``address`` and hand every datagram on, until cancelled.

    Each terrain datagram goes to ``on_news`` (repeats included: the server resends what was
    revealed before a subscription), anything else to ``on_bad``; the subscription is renewed
    every :data:`RENEW_PERIOD_S`.
    """
    loop = asyncio.get_running_loop()
    queue: asyncio.Queue = asyncio.Queue(maxsize=64)
    transport, _ = await loop.create_datagram_endpoint(lambda: _Inbox(queue), remote_addr=address)

    async def renew() -> None:
        while True:
            transport.sendto(SUBSCRIBE)
            await asyncio.sleep(RENEW_PERIOD_S)

    renewing = asyncio.create_task(renew())
    try:
        while True:
            data = await queue.get()
            try:
                news = decode_news(data)
            except NewsError as error:
                logger.debug("news dropped: %s", error)
                on_bad(error)
                continue
            on_news(news)
    finally:
        renewing.cancel()
        transport.close()
