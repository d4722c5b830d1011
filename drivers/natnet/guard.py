"""What the NatNet client believes: which source may send what, and which frame numbers.

Two small state machines, pure (no sockets, no clock of their own), used by
:class:`~drivers.natnet.client.NatNetClient`:

- :class:`SourceGuard`: replies (SERVERINFO, a requested MODELDEF) are read only from the
  server's command port; frames, and a MODELDEF the server pushes unasked, only from the
  port the server streams from. When that port is configured
  (:attr:`~drivers.natnet.config.NatNetConfig.stream_port`; Motive sends from its data
  port) no other port is ever the stream. Otherwise it is learnt, as it is not announced
  (SERVERINFO's data port is where frames are sent *to*): from the first frame after the
  server answered the handshake (:meth:`SourceGuard.answered`), and kept; another port of
  the server's address takes over only after the stream has been silent for
  :data:`STREAM_SILENCE_S`. So a stranger's datagrams before the handshake claim nothing and
  none interleaves with a flowing stream; but a stranger that sends frames all along may
  still be first after the handshake, which only a configured port rules out.
- :class:`FrameSequence`: frame numbers. A frame numbered just above the last is accepted
  (a gap counts as lost), a little below it is stale; one far from the last (more than
  :data:`MAX_JUMP` ahead, or more than :data:`REORDER_WINDOW` behind) is held as the start
  of a new sequence and accepted only when the next frame continues it. So one forged frame
  numbered far ahead withholds no real frame, and a server that restarts its counter, or
  comes back after a long silence, costs one frame.
"""

from dataclasses import dataclass
from enum import Enum

STREAM_SILENCE_S = 0.5
"""Silence of the stream's port after which another port of the server may take over [s]."""
MAX_JUMP = 120
"""Frames a number may lie ahead of the last and still be accepted at once."""
REORDER_WINDOW = 16
"""Frames a number may lie behind the last and count as a stale repeat, not a new sequence."""


class Source(Enum):
    """Who a datagram is from, as far as the client can tell."""

    COMMAND = "command"
    """The server's command port: replies."""
    STREAM = "stream"
    """The port the server's frames come from."""
    FOREIGN = "foreign"
    """Any other address or port: dropped unread."""


class SourceGuard:
    """Classifies datagrams by source address and port (module docstring).

    Parameters
    ----------
    server
        The server's address and command port.
    stream_port
        The server's port frames come from; None to learn it once :meth:`answered`.
    """

    def __init__(self, server: tuple[str, int], stream_port: int | None = None) -> None:
        self.server = server
        self.stream_port = stream_port
        self.learns = False
        """Whether a frame from another port of the server's address may make it the
        stream's port (after :meth:`answered`, when no stream port was given)."""
        self._configured = stream_port is not None
        self._stream_heard = -float("inf")

    def answered(self) -> None:
        """The server answered the handshake: the next frame may name the stream's port."""
        self.learns = not self._configured

    def classify(self, addr: tuple, frame: bool, now: float) -> Source:
        """The source of a datagram from ``addr``; ``frame`` if it is FRAMEOFDATA."""
        host, port = addr[0], addr[1]
        if host != self.server[0]:
            return Source.FOREIGN
        if port == self.stream_port:
            if frame:
                self._stream_heard = now
            return Source.STREAM
        if port == self.server[1]:  # frames may come from it too (unicast, as the SDK allows)
            if frame:
                self._stream_heard = now
            return Source.COMMAND
        if frame and self.learns and now - self._stream_heard > STREAM_SILENCE_S:
            self.stream_port, self._stream_heard = port, now
            return Source.STREAM
        return Source.FOREIGN


class Verdict(Enum):
    """What to do with a frame, by its number."""

    ACCEPT = "accept"
    STALE = "stale"
    HELD = "held"


@dataclass
class FrameSequence:
    """Frame-number bookkeeping (module docstring); :meth:`admit` decides on each frame."""

    last: int | None = None
    lost: int = 0
    """Frame numbers skipped within a sequence."""
    stale: int = 0
    """Frames a little below the last one (repeats, reordering)."""
    held: int = 0
    """Frames far from the last one not (yet) confirmed by a following frame."""
    restarts: int = 0
    """Times a new sequence was confirmed and taken."""
    _candidate: int | None = None

    def admit(self, number: int) -> Verdict:
        """Accept, drop as stale, or hold the frame numbered ``number``."""
        last = self.last
        if last is None or 0 < number - last <= MAX_JUMP:
            if last is not None:
                self.lost += number - last - 1
            self.last, self._candidate = number, None
            return Verdict.ACCEPT
        if 0 <= last - number <= REORDER_WINDOW:
            self.stale += 1
            return Verdict.STALE
        candidate = self._candidate
        if candidate is not None and 0 < number - candidate <= REORDER_WINDOW:
            self.last, self._candidate = number, None
            self.restarts += 1
            return Verdict.ACCEPT
        self._candidate = number
        self.held += 1
        return Verdict.HELD
