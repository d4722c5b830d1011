"""The paced, acknowledged bundle upload that every link runs, and its per-slot bookkeeping.

A link only says how a chunking packet goes out (``transmit``: the Crazyflie puts it in an
app-channel CRTP packet, MAVLink in a ``TUNNEL`` message) and hands the drone's answers to
:meth:`SlotUploads.handle`; the pacing, the checks and the errors are here, once:

- every ``period`` [s] the transfer gains ``rate · period`` packets of credit (at most two
  periods' worth), spends it on :meth:`~drivers.protocol.chunk_sender.ChunkSender.poll`, and the
  loop sleeps to the next deadline (no drift, no catching up after a stall);
- a refusal by the drone (``REFUSED``, ``CRC_MISMATCH``), a closed link, a drone that does not
  answer the BEGIN within ``answer_within``, or no verification within ``timeout`` raise
  :class:`~drivers.errors.LinkError` with the reason.
"""

import asyncio
import math
from collections.abc import Callable

from drivers.clock import station_time
from drivers.errors import InputError, LinkError
from drivers.link import UploadReport
from drivers.protocol.chunk_sender import ChunkSender, SenderState
from drivers.protocol.chunking import Framing


def _no_hint() -> str:
    return ""


class SlotUploads:
    """A link's uploads: a tag counter and a CRC per slot, the running transfer, the last report.

    Parameters
    ----------
    name
        Prefix of every error message (the link's URI).
    peer
        What the errors call the other end ("drone", "vehicle").
    framing
        The carrier's chunking framing.
    rate
        Upload packets per second [1/s], > 0.
    timeout
        Give an upload up after this long [s].
    resend_after
        Resend timeout of upload packets [s] until the round trip is measured, and its
        ceiling after (:mod:`drivers.protocol.chunk_sender`); above the round trip.
    answer_within
        Give up after this long [s] while the BEGIN is unanswered; infinite: only ``timeout``.
    period
        Pacing period [s].
    """

    def __init__(
        self,
        name: str,
        peer: str,
        framing: Framing,
        *,
        rate: float,
        timeout: float,
        resend_after: float,
        answer_within: float = math.inf,
        period: float = 0.01,
    ) -> None:
        self.name = name
        self.peer = peer
        self.framing = framing
        self.rate = rate
        self.timeout = timeout
        self.resend_after = resend_after
        self.answer_within = answer_within
        self.period = period
        self.crc: dict[int, int] = {}
        """Slot → CRC-32 of the blob last sent to it (verified or not)."""
        self.last: UploadReport | None = None
        """The report of the last verified upload."""
        self._tags = [0, 0]
        self._running: ChunkSender | None = None

    @property
    def running(self) -> bool:
        """True while an upload is under way."""
        return self._running is not None

    def handle(self, raw: bytes, received: float) -> None:
        """Hand a chunking packet from the drone, received at ``received`` [s], to the upload."""
        if self._running is not None:
            self._running.handle(raw, received)

    async def upload(
        self,
        bundle: bytes,
        slot: int,
        transmit: Callable[[bytes], None],
        *,
        check_open: Callable[[], None],
        room: Callable[[], int] | None = None,
        hint: Callable[[], str] = _no_hint,
    ) -> UploadReport:
        """Send ``bundle`` into ``slot`` (0 or 1) until the drone has verified its CRC.

        Parameters
        ----------
        transmit
            Sends one chunking packet; must not block.
        check_open
            Raises :class:`LinkError` if the link is closed; called before and on every tick.
        room
            How many more packets the link's send queue takes now; None: no limit.
        hint
            Text appended to the "no answer" errors (why the drone may ignore us).
        """
        check_open()
        if slot not in (0, 1):
            raise InputError(f"slot: expected 0 or 1, got {slot!r}")
        if self._running is not None:
            raise LinkError(f"{self.name}: an upload is already running")
        self._tags[slot] = (self._tags[slot] + 1) % 256
        sender = ChunkSender(
            bundle,
            slot=slot,
            tag=self._tags[slot],
            framing=self.framing,
            resend_after=self.resend_after,
        )
        self._running, self.crc[slot] = sender, sender.crc
        loop = asyncio.get_running_loop()
        period = self.period
        allowance = self.rate * period
        credit, started = 0.0, station_time()
        deadline = loop.time()
        try:
            async with asyncio.timeout(self.timeout):
                while not sender.done:
                    check_open()
                    if sender.state is SenderState.FAILED:
                        raise LinkError(
                            f"{self.name}: {self.peer} refused the upload to slot {slot}: "
                            f"{sender.failure.name}"
                        )
                    waited = station_time() - started
                    if sender.state is SenderState.BEGINNING and waited > self.answer_within:
                        raise LinkError(
                            f"{self.name}: {self.peer} did not answer the upload to slot {slot} "
                            f"within {self.answer_within:.2f} s{hint()}"
                        )
                    credit = min(credit + allowance, 2 * allowance)
                    budget = int(credit) if room is None else min(int(credit), room())
                    for raw in sender.poll(station_time(), budget):
                        transmit(raw)
                        credit -= 1
                    deadline = max(deadline + period, loop.time())
                    await asyncio.sleep(deadline - loop.time())
        except TimeoutError:
            raise LinkError(
                f"{self.name}: upload of {len(bundle)} bytes to slot {slot} not verified after "
                f"{self.timeout} s ({sender.state.value}){hint()}"
            ) from None
        finally:
            self._running = None
        report = UploadReport(
            slot,
            sender.tag,
            len(bundle),
            sender.crc,
            sender.packets_sent,
            sender.chunks_resent,
            station_time() - started,
        )
        self.last = report
        return report
