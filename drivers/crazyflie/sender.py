"""The one thread that calls cflib's ``send_packet``, and CRTP packet builders.

``send_packet`` can block for up to 2 s on the radio (protocols §1.2), so the event loop never
calls it: it hands packets to :class:`SendThread`, which sends external poses first from a
one-slot-per-body mailbox (newest wins), then the bounded FIFO in order.
"""

import logging
import threading
from collections import deque

from cflib.crtp.crtpstack import CRTPPacket, CRTPPort

from drivers.errors import LinkError

logger = logging.getLogger(__name__)


class SendThread(threading.Thread):
    """The one thread that calls cflib's ``send_packet``: pose mailbox first, then the FIFO."""

    def __init__(self, send, capacity: int = 64) -> None:
        super().__init__(name="crazyflie-send", daemon=True)
        self._send = send
        self._capacity = capacity
        self._wake = threading.Condition()
        self._fifo: deque[CRTPPacket] = deque()
        self._poses: dict[str, CRTPPacket] = {}
        self._closed = False
        self.sent = 0
        self.poses_sent = 0
        self.superseded = 0

    def room(self) -> int:
        """Free places in the FIFO."""
        with self._wake:
            return self._capacity - len(self._fifo)

    def put(self, packet: CRTPPacket) -> None:
        """Queue a packet; a full FIFO raises :class:`LinkError`."""
        with self._wake:
            if len(self._fifo) >= self._capacity:
                raise LinkError("crazyflie: send queue full")
            self._fifo.append(packet)
            self._wake.notify()

    def put_pose(self, name: str, packet: CRTPPacket) -> None:
        """Replace the pending pose of ``name``."""
        with self._wake:
            self.superseded += name in self._poses
            self._poses[name] = packet
            self._wake.notify()

    def close(self) -> None:
        with self._wake:
            self._closed = True
            self._wake.notify()

    def run(self) -> None:
        while True:
            with self._wake:
                self._wake.wait_for(lambda: self._closed or self._fifo or self._poses)
                if self._closed:
                    return
                poses, self._poses = list(self._poses.values()), {}
                packets = poses + ([self._fifo.popleft()] if self._fifo else [])
            for packet in packets:
                try:
                    self._send(packet)
                except Exception as error:  # cflib raises bare Exception; keep the thread alive
                    logger.warning("crazyflie: send failed: %s", error)
                    continue
                self.sent += 1
            self.poses_sent += len(poses)


APP_CHANNEL = 2
"""The app channel's channel on the PLATFORM port (cflib ``platformservice.APP_CHANNEL``)."""


def app_packet(data: bytes) -> CRTPPacket:
    """An app-channel packet carrying ``data`` (≤ 30 bytes)."""
    return crtp_packet(CRTPPort.PLATFORM, APP_CHANNEL, data)


def crtp_packet(port: int, channel: int, data: bytes) -> CRTPPacket:
    """A cflib packet on ``port`` / ``channel`` carrying ``data`` (≤ 30 bytes)."""
    packet = CRTPPacket()
    packet.set_header(port, channel)
    packet.data = data
    return packet
