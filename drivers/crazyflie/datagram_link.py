"""A Crazyflie link without cflib: CRTP packets over an asyncio datagram endpoint.

``crtp-udp://host:port`` reaches a drone that speaks CRTP in UDP datagrams (one header byte
and up to 30 payload bytes, as cflib's ``udp://`` driver sends them), such as the fake
Crazyflie of ``sim_bridge``. Everything runs on the event loop (no threads), so the link also
runs on the lockstep mission's simulated clock (:mod:`groundstation.campaign`). The commands,
poses, upload and start are :class:`~drivers.crazyflie.app_link.CrtpAppLink`'s, the same code
the cflib link flies with; what cflib adds on hardware (the radio dongle, its TOC and log
blocks, so telemetry) this link does not have: :meth:`telemetry` yields nothing. As cflib
does, it pings the drone (LINKCTRL echo) every ``ping_interval`` [s]: the answers keep the
link alive while nothing else comes back and measure the round trip. With no telemetry
stream the pings are nearly all the drone sends, so the link is declared lost only after a
second of silence (ten round trips): on a radio that loses 10 % of the packets each way
(19 % of round trips), half a second (five in a row) ended about one mission in twenty by
chance. Pinging faster instead costs air time the upload and the poses need (at 50 Hz the
class campaign lost 14 of 100 missions more).
"""

import asyncio
import logging

from cflib.crtp.crtpstack import CRTPPacket, CRTPPort

from drivers.clock import keep_synchronised, station_time
from drivers.crazyflie.app_link import UPLOAD_RATE, CrtpAppLink
from drivers.errors import InputError, LinkError
from drivers.link import PoseName

logger = logging.getLogger(__name__)

APP_CHANNEL = 2
LINKCTRL_ECHO = 0


class _Endpoint(asyncio.DatagramProtocol):
    def __init__(self, link: "DatagramCrtpLink") -> None:
        self._link = link

    def datagram_received(self, data: bytes, addr) -> None:
        self._link._on_datagram(data)

    def error_received(self, exc: Exception) -> None:
        logger.debug("%s: %s", self._link.uri, exc)


def parse_uri(uri: str) -> tuple[str, int]:
    """(host, port) of ``crtp-udp://host:port``, or :class:`InputError`."""
    scheme, _, rest = uri.partition("://")
    host, _, port = rest.partition(":")
    if scheme != "crtp-udp" or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise InputError(f"link URI {uri!r}: expected crtp-udp://HOST:PORT")
    return host, int(port)


class DatagramCrtpLink(CrtpAppLink):
    """A connected drone over CRTP datagrams; make one with :meth:`connect`."""

    def __init__(self, uri: str, options: dict) -> None:
        super().__init__(uri, options)
        self._transport: asyncio.DatagramTransport | None = None
        self._packets_sent = 0
        self._poses_sent = 0
        self._pings: dict[int, float] = {}
        """Echo number → when it was sent [s], the last 50."""

    @classmethod
    async def connect(
        cls,
        uri: str,
        *,
        loss_timeout: float = 1.0,
        upload_rate: float = UPLOAD_RATE,
        resend_after: float = 0.1,
        command_timeout: float = 2.0,
        upload_timeout: float = 30.0,
        clock_interval: float = 2.0,
        ping_interval: float = 0.1,
    ) -> "DatagramCrtpLink":
        """Open the endpoint, then map the drone clock (which is also the proof of a drone).

        Parameters as for :meth:`drivers.crazyflie.link.CrazyflieLink.connect`; a drone that
        does not answer the clock exchange raises :class:`LinkError`.
        """
        if not upload_rate > 0:
            raise InputError(f"upload_rate: expected > 0, got {upload_rate!r}")
        address = parse_uri(uri)
        options = dict(
            upload_rate=upload_rate,
            resend_after=resend_after,
            command_timeout=command_timeout,
            upload_timeout=upload_timeout,
        )
        link = cls(uri, options)
        loop = asyncio.get_running_loop()
        link._transport, _ = await loop.create_datagram_endpoint(
            lambda: _Endpoint(link), remote_addr=address
        )
        link._connected = True
        link._last_rx = station_time()
        watch = link._loss.run(lambda: link._last_rx, loss_timeout, uri, "nothing heard", logger)
        link._tasks.append(asyncio.create_task(watch))
        link._tasks.append(asyncio.create_task(link._ping(ping_interval)))
        try:
            await link._sync_clock(6)
        except BaseException:
            await link.close()
            raise
        link._tasks.append(asyncio.create_task(keep_synchronised(link._sync_clock, clock_interval)))
        return link

    def _on_datagram(self, data: bytes) -> None:
        if not data:
            return
        self._last_rx = station_time()
        self._received += 1
        port, channel = data[0] >> 4, data[0] & 0x03
        if port == CRTPPort.PLATFORM and channel == APP_CHANNEL:
            self._on_app(bytes(data[1:]), self._last_rx)
        elif port == CRTPPort.LINKCTRL and channel == LINKCTRL_ECHO and len(data) == 5:
            sent = self._pings.pop(int.from_bytes(data[1:5], "little"), None)
            if sent is not None:
                self._latency = 1e3 * (self._last_rx - sent)

    async def _ping(self, interval: float) -> None:
        """An echo request every ``interval`` [s], numbered; an answer gives the round trip."""
        number = 0
        while True:
            number += 1
            self._pings = {n: t for n, t in self._pings.items() if n > number - 50}
            self._pings[number] = station_time()
            packet = CRTPPacket(0, number.to_bytes(4, "little"))
            packet.set_header(CRTPPort.LINKCTRL, LINKCTRL_ECHO)
            self._put(packet)
            await asyncio.sleep(interval)

    def _put(self, packet: CRTPPacket) -> None:
        if self._transport is None or self._transport.is_closing():
            raise LinkError(f"{self.uri}: link is closed")
        self._transport.sendto(bytes([packet.header]) + bytes(packet.data))
        self._packets_sent += 1

    def _put_pose(self, name: PoseName, packet: CRTPPacket) -> None:
        self._put(packet)  # nothing queues on a datagram socket: the newest is the one sent
        self._poses_sent += 1

    def _room(self) -> int:
        return 64

    def _sent(self) -> tuple[int, int, int]:
        return self._packets_sent, self._poses_sent, 0

    async def _release(self) -> None:
        if self._transport is not None:
            self._transport.close()
