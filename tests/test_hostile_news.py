"""Hostile terrain news (issue 14): the decoder raises only NewsError, the task survives."""

import asyncio

import pytest

from groundstation.mission.news import (
    SUBSCRIBE,
    NewsError,
    TerrainNews,
    decode_news,
    encode_news,
    receive_news,
)

HOSTILE = [
    b'{"type":"terrain","part":1,"time":1' + b"0" * 5000 + b"}",  # over the int digit limit
    b'{"type":"terrain","part":1,"time":1' + b"0" * 400 + b"}",  # an int no float holds
    b'{"type":"terrain","part":1,"time":1e999}',  # a float literal that overflows to inf
    b'{"type":"terrain","part":1,"time":-Infinity}',
    b'{"type":"terrain","part":1,"time":2,"nodes":[[0,0,NaN]]}',
    b'{"type":"terrain","part":1,"time":2,"nodes":[[0,0,1e999]]}',
    b'{"type":"terrain","part":' + b"9" * 4000 + b',"time":2}',
    b'{"type":"terrain","part":4096,"time":2}',
    b"[" * 60_000,  # nesting deeper than the parser recurses
    b"\xc3\x28",  # not UTF-8
]


@pytest.mark.parametrize("data", HOSTILE)
def test_hostile_news_raises_only_news_error(data):
    with pytest.raises(NewsError):
        decode_news(data)


class _Server(asyncio.DatagramProtocol):
    """Answers a subscription with every hostile datagram, then one good part."""

    def __init__(self, good: bytes) -> None:
        self.good = good

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr) -> None:
        if data == SUBSCRIBE:
            for datagram in (*HOSTILE, self.good):
                self.transport.sendto(datagram, addr)


def test_the_news_task_survives_every_hostile_datagram_and_delivers_the_next_good_one():
    good = TerrainNews(3, 4.25)

    async def scenario():
        loop = asyncio.get_running_loop()
        transport, _ = await loop.create_datagram_endpoint(
            lambda: _Server(encode_news(good)), local_addr=("127.0.0.1", 0)
        )
        received: list[TerrainNews] = []
        bad: list[NewsError] = []
        arrived = asyncio.Event()

        def on_news(news: TerrainNews) -> None:
            received.append(news)
            arrived.set()

        address = transport.get_extra_info("sockname")[:2]
        task = asyncio.create_task(receive_news(address, on_news, bad.append))
        try:
            async with asyncio.timeout(20):
                await arrived.wait()
        finally:
            task.cancel()
            transport.close()
        return received, bad, task

    received, bad, task = asyncio.run(scenario())
    assert received[0] == good
    assert len(bad) == len(HOSTILE)
    assert task.cancelled()  # it was still running: no datagram ended it
