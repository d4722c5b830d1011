"""Where a listening MAVLink UDP end sends: the peer's address, moved only by its frames.

A UDP end that listens (the station on ``udpin://``, the fake vehicle) learns where to send
from the datagrams it receives. pymavlink's ``mavutil.mavudp`` takes that from the bare
datagram, before any frame in it is parsed or its signature checked: a listening ``mavudp``
adds the sender of every datagram to the addresses it writes to (in some versions it sends
to the last sender alone), so one forged datagram, even garbage, from another host or port draws
the station's commands, poses and uploads to its sender. pymavlink has no hook to choose the
address by the frames, so :class:`PeerAddress` does it by hand, from the messages the codec
parsed out of each datagram (:func:`parse_datagram`):

- the peer's system id is learnt from the first accepted message that ``introduces`` it
  (the station: the first vehicle ``HEARTBEAT``, as :class:`~drivers.mavlink.link.MavlinkLink`
  picks its target);
- with a signing key, a datagram moves the address to its sender only if it holds a
  correctly signed frame from that system; until a first address is proven, an accepted
  unsigned frame from it will do (the codec refuses those unless ``accept_unsigned``);
- without a key, any frame the codec decodes from that system moves it. Garbage and frames
  of other systems never do, but anyone can forge a frame with the peer's system id: that
  is what signing is for.

Once there is an address, datagrams from another one that leave it where it is are counted in
:attr:`PeerAddress.ignored` and logged once, as a warning; never a log line per datagram.
Before there is one, such datagrams (the vehicle's telemetry before its first ``HEARTBEAT``,
say) only wait.
"""

import logging

from pymavlink.dialects.v20 import common as mavlink

logger = logging.getLogger(__name__)


def is_vehicle_heartbeat(message) -> bool:
    """True for a ``HEARTBEAT`` of anything but a ground station."""
    return message.get_type() == "HEARTBEAT" and message.type != mavlink.MAV_TYPE_GCS


def parse_datagram(mav: mavlink.MAVLink, data: bytes) -> list:
    """The messages ``mav`` parses out of one datagram, each refused frame as a ``BAD_DATA``.

    A datagram holds whole frames, so a partial frame left at its end is junk: it is dropped
    rather than joined to the next datagram, which may come from another sender.
    """
    messages = mav.parse_buffer(bytes(data)) or []
    mav.buf, mav.buf_index = bytearray(), 0
    mav.expected_length = mavlink.HEADER_LEN_V1 + 2
    return messages


class PeerAddress:
    """The address a listening end sends to (module docstring).

    Parameters
    ----------
    name
        Who listens, for the log.
    signed
        True when the codec has a signing key.
    introduces
        Whether an accepted message names the peer's system while none is known.
    address
        A first address, taken as proven (a vehicle told where its station listens).
    answer_first
        Until an address is proven, send to the sender of the first datagram, whatever it
        held (the fake vehicle, so that a station whose frames it refuses still hears it).
    """

    def __init__(
        self,
        name: str,
        *,
        signed: bool,
        introduces,
        address: tuple | None = None,
        answer_first: bool = False,
    ) -> None:
        self.name = name
        self.signed = signed
        self.introduces = introduces
        self.address = address
        """Where to send; None before any."""
        self.proven = address is not None
        """The address was set by the peer's frames (or given), not by ``answer_first``."""
        self.system: int | None = None
        """The peer's system id, once introduced."""
        self.answer_first = answer_first
        self.ignored = 0
        """Datagrams from other addresses that left the address where it was."""

    def offer(self, sender: tuple, messages: list) -> None:
        """Take the parsed ``messages`` of one datagram from ``sender`` into account."""
        accepted = [m for m in messages if m.get_type() != "BAD_DATA"]
        if self.system is None:
            self.system = next((m.get_srcSystem() for m in accepted if self.introduces(m)), None)
        from_peer = [m for m in accepted if m.get_srcSystem() == self.system]
        signed = any(m.get_signed() for m in from_peer)
        if signed or (from_peer and not (self.signed and self.proven)):
            if sender != self.address:
                logger.debug("%s: sending to %s from now on", self.name, sender)
            self.address, self.proven = sender, True
        elif self.address is None:
            if self.answer_first:
                self.address = sender
        elif sender != self.address:
            self.ignored += 1
            if self.ignored == 1:
                peer = "the peer" if self.system is None else f"system {self.system}"
                logger.warning(
                    "%s: a datagram from %s holds no %s frame from %s; still sending to %s "
                    "(further such datagrams are only counted)",
                    self.name,
                    sender,
                    "correctly signed" if self.signed else "decodable",
                    peer,
                    self.address,
                )
