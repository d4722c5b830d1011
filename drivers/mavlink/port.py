"""pymavlink's connection in a thread of its own: the only code that touches the socket.

pymavlink is synchronous (protocols §2.1), and its codec keeps state that sending and
receiving share (sequence number, signing timestamp), so one thread owns both: it waits in
``select`` on the socket and on a wake-up pipe, parses what arrived with a MAVLink 2 codec
and hands every batch of messages to ``deliver``, then sends what was queued: a FIFO of
messages, and a one-slot-per-key mailbox (newest wins) for streamed poses. Nothing here
blocks its caller: :meth:`Port.send` and :meth:`Port.send_latest` only queue and wake.

The codec is ``pymavlink.dialects.v20.common`` made explicitly (as
:class:`~drivers.mavlink.signing.SigningCodec`, whose signature check holds where
pymavlink's does not), never mavutil's global
dialect (MAVLink 1 unless ``MAVLINK20`` is set, and it switches codecs on the first byte,
losing the signing set-up); mavutil provides only the transports (``udpin``, ``udpout``,
``tcp`` and a serial device). A listening UDP socket (``udpin``) is read and written here
rather than by mavutil, which would send to the sender of any datagram: each datagram is
parsed on its own and only the vehicle's frames choose where we send
(:class:`~drivers.mavlink.peer.PeerAddress`).
"""

import contextlib
import itertools
import logging
import os
import select
import threading
import time
from collections import deque
from collections.abc import Callable

from pymavlink import mavutil

from drivers.mavlink.peer import PeerAddress, is_vehicle_heartbeat, parse_datagram
from drivers.mavlink.protocol import signing_timestamp
from drivers.mavlink.signing import SigningCodec

logger = logging.getLogger(__name__)

_LINK_IDS = itertools.count(1)
"""Signing link ids, one per port of this process (protocols §2.1)."""

Deliver = Callable[[list, float], None]
"""Called on the port's thread with the messages parsed from one wake-up and the time [s]."""


class _Listening:
    """The socket of a listening ``mavutil.mavudp``, read and written by hand.

    ``mavudp.recv`` adds every datagram's sender to the addresses ``mavudp.write`` sends to
    (:mod:`drivers.mavlink.peer`), and pymavlink offers no other way to choose them; so this
    reads with ``recvfrom`` and writes (as the codec's file) with ``sendto`` to ``peer``.
    """

    def __init__(self, connection: mavutil.mavudp, peer: PeerAddress) -> None:
        self.socket = connection.port
        self.peer = peer

    def receive(self) -> tuple[bytes, tuple] | None:
        """One datagram and its sender; None when none is waiting."""
        try:
            return self.socket.recvfrom(mavutil.UDP_MAX_PACKET_LEN)
        except (BlockingIOError, ConnectionRefusedError):  # as mavudp.recv
            return None

    def write(self, frame: bytes) -> None:
        """Send ``frame`` to the peer; nothing before one is known. Errors are ignored, as
        by ``mavudp.write``."""
        if self.peer.address is not None:
            with contextlib.suppress(OSError):
                self.socket.sendto(frame, self.peer.address)


class Port(threading.Thread):
    """One MAVLink connection served by its own daemon thread.

    Parameters
    ----------
    device, connection_options
        pymavlink's connection string (``udpout:127.0.0.1:14550``, ``/dev/ttyACM0`` …) and
        further arguments of ``mavlink_connection`` (a serial device's ``baud``), as
        :meth:`drivers.mavlink.address.MavlinkAddress.connection` gives them.
    system, component
        Our MAVLink system and component ids.
    deliver
        Receives parsed messages (including ``BAD_DATA``) on this thread.
    on_dead
        Called once on this thread with a reason if the socket fails.
    signing_key
        32-byte MAVLink 2 signing secret: outgoing messages are signed and incoming ones must
        carry a valid signature; None for no signing.
    accept_unsigned
        With a key, still accept unsigned incoming messages.

    Blocks while connecting (TCP); make it in ``asyncio.to_thread``.
    """

    def __init__(
        self,
        device: str,
        connection_options: dict | None = None,
        *,
        system: int,
        component: int,
        deliver: Deliver,
        on_dead: Callable[[str], None],
        signing_key: bytes | None = None,
        accept_unsigned: bool = False,
    ) -> None:
        super().__init__(name=f"mavlink {device}", daemon=True)
        self.connection = mavutil.mavlink_connection(
            device,
            source_system=system,
            source_component=component,
            autoreconnect=False,
            **(connection_options or {}),
        )
        connection = self.connection
        self.peer: PeerAddress | None = None
        """Where a listening UDP port sends (None for other transports)."""
        self._listening: _Listening | None = None
        if isinstance(connection, mavutil.mavudp) and connection.udp_server:
            signed = signing_key is not None
            self.peer = PeerAddress(self.name, signed=signed, introduces=is_vehicle_heartbeat)
            self._listening = _Listening(connection, self.peer)
        self.mav = SigningCodec(
            self._listening or connection, srcSystem=system, srcComponent=component
        )
        self.mav.robust_parsing = True
        self.connection.mav = self.mav
        if signing_key is not None:
            signing = self.mav.signing
            signing.secret_key = bytes(signing_key)
            signing.sign_outgoing = True
            signing.link_id = next(_LINK_IDS) % 256
            signing.timestamp = signing_timestamp(time.time())
            if accept_unsigned:
                signing.allow_unsigned_callback = lambda mav, message_id: True
        self._deliver = deliver
        self._on_dead = on_dead
        self._queue: deque = deque()
        self._latest: dict[str, object] = {}
        self._lock = threading.Lock()
        self._wake_read, self._wake_write = os.pipe()
        os.set_blocking(self._wake_read, False)
        os.set_blocking(self._wake_write, False)
        self._stopping = False
        self.sent = 0
        """Messages written to the socket."""
        self.latest_sent = 0
        """Mailbox messages written (poses)."""
        self.superseded = 0
        """Mailbox messages replaced by a newer one before they went out."""

    def send(self, message) -> None:
        """Queue ``message`` (a pymavlink message object) for sending; never blocks."""
        self._queue.append(message)
        self._wake()

    def send_latest(self, key: str, message) -> None:
        """Queue ``message`` under ``key``, replacing one not yet sent (newest wins)."""
        with self._lock:
            if key in self._latest:
                self.superseded += 1
            self._latest[key] = message
        self._wake()

    def pending(self) -> int:
        """Messages queued in the FIFO."""
        return len(self._queue)

    def _wake(self) -> None:
        with contextlib.suppress(OSError):  # pipe full (a wake-up is pending) or closed
            os.write(self._wake_write, b"\0")

    def close(self) -> None:
        """Stop the thread (join it afterwards), then the socket closes."""
        self._stopping = True
        self._wake()

    def run(self) -> None:
        fd = self.connection.fd
        try:
            while not self._stopping:
                readable, _, _ = select.select([fd, self._wake_read], [], [], 0.1)
                if self._wake_read in readable:
                    os.read(self._wake_read, 4096)
                if fd in readable:
                    self._receive()
                self._flush()
        except (OSError, ValueError) as error:
            if not self._stopping:
                logger.error("%s: socket failed: %s", self.name, error)
                self._on_dead(f"socket failed: {error}")
        finally:
            self.connection.close()
            os.close(self._wake_read)
            os.close(self._wake_write)

    def _receive(self) -> None:
        batch = self._stream() if self._listening is None else self._datagrams()
        if batch:
            self._deliver(batch, time.monotonic())

    def _stream(self) -> list:
        """The messages in what mavutil's transport received (a byte stream, or the
        datagrams of a ``udpout`` socket, which sends to its fixed address)."""
        batch: list = []
        while True:
            data = self.connection.recv()
            if not data:
                break
            batch.extend(self.mav.parse_buffer(data) or ())
        while (message := self.mav.parse_char(b"")) is not None:
            batch.append(message)
        return batch

    def _datagrams(self) -> list:
        """The waiting datagrams of a listening socket, each parsed on its own and offered
        to :attr:`peer` with its sender."""
        batch: list = []
        while (datagram := self._listening.receive()) is not None:
            messages = parse_datagram(self.mav, datagram[0])
            self.peer.offer(datagram[1], messages)
            batch.extend(messages)
        return batch

    def _flush(self) -> None:
        while self._queue:
            self.mav.send(self._queue.popleft())
            self.sent += 1
        with self._lock:
            latest, self._latest = self._latest, {}
        for message in latest.values():
            self.mav.send(message)
            self.sent += 1
            self.latest_sent += 1
