"""The sending side of the chunked transfer of :mod:`drivers.protocol.chunking`.

The sender streams every chunk once, then resends what the ACKs show lost, until the
receiver reports the blob verified:

- **lost** is a chunk that an ACK reports missing although the same ACK shows that a packet
  handed out after the chunk's last sending reached the receiver: a chunk it reports
  received for the first time (taking its earliest sending not yet shown lost, as the copy
  that arrived may be any later one), or the QUERY it answers. The carriers keep the order
  of what they deliver (the radio queues, UDP on one host, cflib's queue), so a packet
  handed out before one that arrived, and missing, was lost; a chunk still on its way
  (queued in a radio, a socket, or behind a descheduled receiver or station) is never
  taken for lost, however long its way takes. For carriers that reorder a little, the
  later packet must have been handed out a reordering window after the chunk (a quarter of
  the least round trip, as RFC 8985's RACK). No time in flight plays a part: on a clean
  link nothing is resent, whatever the CPU load;
- an ACK answers the oldest QUERY (or BEGIN) not yet answered if it cannot be an
  unprompted one: those follow ``ack_every`` new chunks or the last chunk, so an ACK that
  shows fewer chunks new, the last not among them, was prompted by a QUERY, a BEGIN or a
  duplicate (a duplicate comes only from resends, not on a clean link);
- a lost chunk is resent at once (behind the first sendings still queued), and again every
  resend timeout until an ACK reports it received: no round of resends waits for an ACK
  that was itself lost;
- each round sends a lost chunk :attr:`ChunkSender.copies` times, the mean number of
  sendings per delivered chunk so far (1 on a clean carrier, 3 where two thirds of the
  packets are lost), interleaved with the round's other chunks; a copy that arrives as a
  duplicate prompts an ACK;
- a QUERY follows each round of resends (resent chunks that arrive new prompt no ACK of
  their own), and any silence of one resend timeout.

The **resend timeout** follows the round trip as TCP's does (RFC 6298, §2): each BEGIN or
QUERY answered by an ACK (above), when it was the only one unanswered (Karn's rule), is a
sample R of the round trip; the smoothed round trip is SRTT ← 7/8 SRTT + 1/8 R and its
variation RTTVAR ← 3/4 RTTVAR + 1/4 |SRTT − R| (the first sample sets SRTT = R,
RTTVAR = R / 2); the timeout is SRTT + 4 RTTVAR, at most ``resend_after``, which it is until
the first sample, and at least :attr:`RoundTrip.FLOOR` of it (as RFC 6298's one-second
floor: the timeout paces the QUERYs and the resends of chunks already lost, and a busy
receiver or station must not make those come faster than it answers). It never makes a
chunk lost (above).

Where most packets are lost (a MAVLink radio that does not resend, at a bit-error rate of
10⁻³, loses 1 − (1 − 10⁻³)^1160 = 69 % of its 145-byte ``TUNNEL`` frames) the chunks left
after the first pass need several sendings each; sending them round after round at the
round trip, with copies, keeps the air busy until the end instead of idling one
``resend_after`` per round. It is pure: it takes packets and the time and returns packets;
no sockets.
"""

import enum
import zlib
from collections import deque
from dataclasses import dataclass

import numpy as np

from drivers.errors import InputError, ProtocolError
from drivers.protocol.chunking import (
    SLOTS,
    Ack,
    Begin,
    Data,
    Framing,
    Query,
    Status,
    decode_packet,
    encode_packet,
)


@dataclass
class RoundTrip:
    """The smoothed round trip and the resend timeout (module docstring, RFC 6298 §2)."""

    ceiling: float
    """Largest (and initial) resend timeout [s]; the least is :data:`FLOOR` of it."""
    smoothed: float | None = None
    """SRTT [s]; None before the first sample."""
    variation: float = 0.0
    """RTTVAR [s]."""
    least: float = np.inf
    """The least sample [s]."""

    FLOOR = 0.5
    """The least resend timeout as a fraction of :attr:`ceiling`."""

    def add(self, sample: float) -> None:
        """Take one round-trip sample [s]."""
        self.least = min(self.least, sample)
        if self.smoothed is None:
            self.smoothed, self.variation = sample, sample / 2
            return
        self.variation = 0.75 * self.variation + 0.25 * abs(self.smoothed - sample)
        self.smoothed = 0.875 * self.smoothed + 0.125 * sample

    @property
    def reordering(self) -> float:
        """How much later [s] a sending must have gone than a missing chunk's last one for
        its arrival to show that chunk lost: a quarter of the least round trip (RFC 8985's
        reordering window), of the ceiling before the first sample."""
        return min(self.least, self.ceiling) / 4

    @property
    def timeout(self) -> float:
        """The resend timeout [s]: SRTT + 4 RTTVAR, within [FLOOR·ceiling, ceiling]."""
        if self.smoothed is None:
            return self.ceiling
        estimate = self.smoothed + 4 * self.variation
        return min(self.ceiling, max(self.FLOOR * self.ceiling, estimate))


class SenderState(enum.Enum):
    """Where a :class:`ChunkSender` is."""

    BEGINNING = "beginning"
    """BEGIN sent, waiting for its ACK."""
    SENDING = "sending"
    """Streaming and resending chunks."""
    VERIFIED = "verified"
    """The receiver confirmed every chunk and the CRC."""
    FAILED = "failed"
    """The receiver refused the transfer or found a CRC mismatch; see ``failure``."""


class ChunkSender:
    """The sending side (station, driver): what to send next, given the time and the ACKs.

    Parameters
    ----------
    data
        The blob (an encoded bundle), 1 … ``framing.max_length`` bytes.
    slot
        Receive slot, 0 or 1.
    tag
        Transfer tag (uint8); use a new one for each new upload into a slot.
    framing
        The carrier's packet size.
    resend_after
        The resend timeout [s] until the round trip is measured, and its ceiling after
        (module docstring); set it above the link's round trip.
    ack_every
        The receiver's ``ack_every`` (:class:`~drivers.protocol.chunking.ChunkReceiver`,
        the firmware's ``HG_ACK_EVERY``): new chunks between two of its unprompted ACKs.
        A receiver that ACKs more often may have its ACKs taken for a QUERY's answer, which
        costs spurious resends, never a wrong blob.
    """

    MAX_COPIES = 4
    """Most sendings of one lost chunk per round of resends."""

    def __init__(
        self,
        data: bytes,
        *,
        slot: int,
        tag: int,
        framing: Framing,
        resend_after: float = 0.05,
        ack_every: int = 8,
    ) -> None:
        data = bytes(data)
        if not 1 <= len(data) <= framing.max_length:
            raise InputError(f"data: {len(data)} bytes, expected 1 … {framing.max_length}")
        if slot not in SLOTS or type(tag) is not int or not 0 <= tag <= 255:
            raise InputError(f"slot {slot!r} must be 0 or 1 and tag {tag!r} a uint8")
        if not resend_after > 0:
            raise InputError(f"resend_after: must be > 0 s, got {resend_after}")
        if type(ack_every) is not int or ack_every < 1:
            raise InputError(f"ack_every: expected an int ≥ 1, got {ack_every!r}")
        self.ack_every = ack_every
        self.framing = framing
        self.slot = slot
        self.tag = tag
        self.round_trip = RoundTrip(float(resend_after))
        """The measured round trip and the resend timeout it gives."""
        self.crc = zlib.crc32(data)
        """CRC-32 of the blob, as announced."""
        self.state = SenderState.BEGINNING
        self.failure: Status | None = None
        """The receiver's status that failed the transfer."""
        self.packets_sent = 0
        """Packets handed out by :meth:`poll`."""
        self.chunks_resent = 0
        """DATA packets beyond the first sending of each chunk."""
        self.malformed = 0
        """Incoming packets dropped as malformed."""
        self._data = data
        self._count = framing.chunk_count(len(data))
        self._begin = encode_packet(
            Begin(slot, tag, len(data), self.crc, framing.chunk_size), framing
        )
        self._query = encode_packet(Query(slot, tag), framing)
        self._order = 0
        """Packets handed out so far: the order of the last one (the carriers keep it)."""
        self._reset()

    def _reset(self) -> None:
        self._received = np.zeros(self._count, dtype=bool)
        self._lost = np.zeros(self._count, dtype=bool)
        self._last_sent = np.full(self._count, -np.inf)
        self._last_order = np.full(self._count, -1, dtype=np.int64)
        """Per chunk, the order of its last sending; −1 before the first."""
        self._pending = np.full(self._count, -1, dtype=np.int64)
        """Per chunk, the order of its earliest sending not shown lost; −1 if none."""
        self._pending_sent = np.full(self._count, -np.inf)
        """Per chunk, the time of that sending [s]."""
        self._shown_lost = np.zeros(self._count, dtype=bool)
        """Shown lost since its last sending: resent at once."""
        self._queued = np.zeros(self._count, dtype=np.int32)
        self._sendings = np.zeros(self._count, dtype=np.int64)
        self._queue: deque[int] = deque()
        self._control_sent = -np.inf
        self._unanswered: deque[tuple[int, float]] = deque()
        """Order and time [s] of each BEGIN and QUERY that may still be answered."""
        self._resent_since_query = False

    @property
    def done(self) -> bool:
        """True once the receiver has verified the transfer."""
        return self.state is SenderState.VERIFIED

    @property
    def chunk_count(self) -> int:
        """Number of DATA chunks of the blob."""
        return self._count

    def data_packet(self, seq: int) -> bytes:
        """The DATA packet of chunk ``seq``."""
        if not 0 <= seq < self._count:
            raise InputError(f"seq: expected 0 … {self._count - 1}, got {seq}")
        size = self.framing.chunk_size
        chunk = self._data[seq * size : (seq + 1) * size]
        return encode_packet(Data(self.slot, self.tag, seq, chunk), self.framing)

    def poll(self, now: float, budget: int = 1) -> list[bytes]:
        """Up to ``budget`` packets to transmit at time ``now`` [s, any monotonic clock]."""
        out: list[bytes] = []
        timeout = self.round_trip.timeout
        if self.state is SenderState.BEGINNING:
            if budget > 0 and now - self._control_sent >= timeout:
                out.append(self._control(self._begin, now))
        elif self.state is SenderState.SENDING:
            waiting = self._lost & ~self._received & (self._queued == 0)
            again = self._shown_lost | (now - self._last_sent >= timeout)
            due = np.flatnonzero(waiting & again)
            for _ in range(self.copies if due.size else 0):
                self._enqueue(due)
            while self._queue and len(out) < budget:
                seq = self._queue.popleft()
                self._queued[seq] -= 1
                if self._received[seq]:
                    continue
                if self._sendings[seq]:
                    self.chunks_resent += 1
                    self._resent_since_query = True
                out.append(self.data_packet(seq))
                self._order += 1
                self._last_sent[seq], self._last_order[seq] = now, self._order
                if self._pending[seq] < 0:
                    self._pending[seq], self._pending_sent[seq] = self._order, now
                self._shown_lost[seq] = False
                self._sendings[seq] += 1
            quiet = now - max(self._control_sent, self._last_sent.max()) >= timeout
            if (
                not self._queue
                and len(out) < budget
                and (self._resent_since_query or quiet)
                and now - self._control_sent >= timeout
            ):
                out.append(self._control(self._query, now))
                self._resent_since_query = False
        self.packets_sent += len(out)
        return out

    def _control(self, packet: bytes, now: float) -> bytes:
        """A BEGIN or QUERY sent at ``now``: noted for its answer (module docstring)."""
        self._order += 1
        self._control_sent = now
        self._unanswered.append((self._order, now))
        return packet

    def _answered(self, now: float) -> tuple[int, float]:
        """An ACK at ``now`` answers the oldest unanswered BEGIN or QUERY: its order and
        time [s]. The round trip is sampled if it was the only one (Karn's rule)."""
        order, sent = self._unanswered.popleft()
        if not self._unanswered:
            self.round_trip.add(now - sent)
        return order, sent

    def _enqueue(self, seqs) -> None:
        for seq in seqs:
            self._queue.append(int(seq))
            self._queued[seq] += 1

    @property
    def copies(self) -> int:
        """Sendings per round of resends of a lost chunk: the mean sendings per delivery so
        far, 1 / q with q = chunks received / sendings of chunks received or lost, rounded,
        1 … :attr:`MAX_COPIES` (the most while nothing was received)."""
        settled = self._sendings[self._received | self._lost].sum()
        delivered = self._received.sum()
        if delivered * self.MAX_COPIES <= settled:
            return self.MAX_COPIES
        return max(1, round(settled / delivered))

    def handle(self, raw: bytes, now: float) -> None:
        """Take one packet from the receiver at time ``now`` [s]; others' ACKs are ignored."""
        try:
            packet = decode_packet(raw, self.framing)
        except ProtocolError:
            self.malformed += 1
            return
        if not isinstance(packet, Ack):
            self.malformed += 1
            return
        if packet.slot != self.slot or packet.tag != self.tag:
            return
        if self.state in (SenderState.VERIFIED, SenderState.FAILED):
            return
        if self.state is SenderState.BEGINNING and self._unanswered:
            self._answered(now)  # nothing but BEGINs went out: the ACK answers one
            self._unanswered.clear()
        if packet.status is Status.VERIFIED:
            self.state = SenderState.VERIFIED
        elif packet.status in (Status.CRC_MISMATCH, Status.REFUSED):
            self.state, self.failure = SenderState.FAILED, packet.status
        elif packet.status is Status.UNKNOWN_TRANSFER:
            self.state = SenderState.BEGINNING
            self._reset()
        else:
            self._receiving(packet, now)

    def _receiving(self, ack: Ack, now: float) -> None:
        if self.state is SenderState.BEGINNING:
            self.state = SenderState.SENDING
            self._enqueue(range(self._count))
        state = ack.received(self._count)
        new = (state == 1) & ~self._received
        # the latest sending this ACK shows arrived: of a chunk new in it, or a QUERY
        arrived, arrived_sent = -1, -np.inf
        if new.any():
            latest = np.argmax(np.where(new, self._pending, -1))
            arrived, arrived_sent = int(self._pending[latest]), self._pending_sent[latest]
        while self._unanswered and self._unanswered[0][0] < arrived:
            self._unanswered.popleft()  # passed: its answer was sent before this ACK
        if self._unanswered and not (new.sum() >= self.ack_every or new[-1]):
            arrived, arrived_sent = max((arrived, arrived_sent), self._answered(now))
        self._received |= new
        window = self.round_trip.reordering
        lost = (
            (state == 0)
            & (self._last_order >= 0)
            & (self._last_order < arrived)
            & (self._last_sent <= arrived_sent - window)
        )
        self._lost |= lost
        self._shown_lost |= lost
        self._pending[lost], self._pending_sent[lost] = -1, -np.inf
        self._lost &= ~self._received
