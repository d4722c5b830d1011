"""Waiting for a condition in the NatNet tests over sockets, never for a fixed time.

The fake server shares the test's event loop and numbers its frames by time, so on a busy
machine nothing can be said of how many frames come in a given time: the scenarios wait for
conditions (a count of frames, a counter reached), each bounded by WAIT.
"""

import asyncio
import contextlib
from collections.abc import Callable

from link_fixtures import wait_until

from drivers.natnet import MocapFrame, NatNetClient
from sim_bridge.natnet_server import FakeNatNetServer

WAIT = 10.0
"""The longest a scenario waits for one condition [s]; a loaded machine needs far less."""


async def until(condition: Callable[[], bool], what: str | Callable[[], str]) -> None:
    """Wait for ``condition()``; fail saying ``what`` did not happen within WAIT (``what``
    may be a function, to describe the state at the failure)."""
    try:
        await wait_until(condition, WAIT)
    except TimeoutError:
        raise AssertionError(f"not within {WAIT} s: {what() if callable(what) else what}") from None


async def take(client: NatNetClient, count: int) -> list[MocapFrame]:
    """The next ``count`` frames the client delivers (those already queued are not seen)."""
    frames = []
    try:
        async with asyncio.timeout(WAIT), contextlib.aclosing(client.frames()) as stream:
            async for frame in stream:
                frames.append(frame)
                if len(frames) == count:
                    return frames
    except TimeoutError:
        pass
    raise AssertionError(f"{len(frames)} of {count} frames delivered within {WAIT} s")


def paused(server: FakeNatNetServer) -> int:
    """Make ``server`` send no more frames (it still answers commands); the number of the
    last frame it sent (it loses none: ``loss`` is 0)."""
    assert server.config.loss == 0
    server._send = lambda datagram: None
    return server.frame_number
