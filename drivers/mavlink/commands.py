"""MAVLink commands: ``COMMAND_LONG`` resent until its ``COMMAND_ACK``, and what the ACK says.

A command goes out with ``confirmation`` 0, 1, … up to ``attempts`` times, each sending
waiting ``timeout`` [s] for its ``COMMAND_ACK``; ``MAV_RESULT_IN_PROGRESS`` keeps waiting
within that sending's timeout. One command of each id is outstanding at a time, and an ACK
addressed to another ground station (``target_system`` neither 0 nor ours) is ignored.
"""

import asyncio
import contextlib
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from drivers.errors import LinkError
from drivers.protocol.start import StartStatus

_RESULTS = {value: entry.name for value, entry in mavlink.enums["MAV_RESULT"].items()}


def result_name(result: int) -> str:
    """The ``MAV_RESULT`` name of ``result`` (its number if unknown)."""
    return _RESULTS.get(result, str(result))


def start_refusal(ack) -> tuple[str, StartStatus | None]:
    """What the ``COMMAND_ACK`` of a refused START says: the name of the refusal, and the
    :class:`StartStatus` in ``result_param2`` if the vehicle denied it with a known one."""
    known = ack.result_param2 in StartStatus._value2member_map_
    if ack.result == mavlink.MAV_RESULT_DENIED and known:
        status = StartStatus(ack.result_param2)
        return status.name, status
    return result_name(ack.result), None


class CommandChannel:
    """The ``COMMAND_LONG`` / ``COMMAND_ACK`` exchanges of one link (module docstring).

    Parameters
    ----------
    name
        Prefix of every error message (the link's URI).
    system
        Our MAVLink system id: the ACKs to it (or to 0) are ours.
    timeout, attempts
        Wait this long [s] for a ``COMMAND_ACK`` per sending, and send this many times.
    send
        Sends one MAVLink message; must not block.
    hint
        Text appended to the "no answer" error (why the vehicle may ignore us).
    """

    def __init__(
        self,
        name: str,
        system: int,
        timeout: float,
        attempts: int,
        send: Callable[[object], None],
        hint: Callable[[], str],
    ) -> None:
        self.name = name
        self.system = system
        self.timeout = timeout
        self.attempts = attempts
        self._send = send
        self._hint = hint
        self._acks: dict[int, asyncio.Future] = {}
        self._locks: dict[int, asyncio.Lock] = {}

    def on_ack(self, message) -> None:
        """Hand a received ``COMMAND_ACK`` to the command waiting for it."""
        if message.target_system not in (0, self.system):
            return  # another ground station's answer
        future = self._acks.get(message.command)
        if future is not None and not future.done():
            future.set_result(message)

    def fail_pending(self, error: LinkError) -> None:
        """End every waiting command with ``error`` (the link died)."""
        for future in self._acks.values():
            if not future.done():
                future.set_exception(error)

    async def run(self, target: tuple[int, int], command: int, params, what: str):
        """Send ``command`` with the 7 ``params`` to ``target`` (system, component) until a
        final ``COMMAND_ACK``; returns it, or raises :class:`LinkError` naming ``what``."""
        loop = asyncio.get_running_loop()
        async with self._locks.setdefault(command, asyncio.Lock()):
            try:
                for confirmation in range(self.attempts):
                    future = self._acks[command] = loop.create_future()
                    self._send(
                        mavlink.MAVLink_command_long_message(
                            *target, command, confirmation, *params
                        )
                    )
                    with contextlib.suppress(TimeoutError):
                        async with asyncio.timeout(self.timeout):
                            ack = await future
                            while ack.result == mavlink.MAV_RESULT_IN_PROGRESS:
                                future = self._acks[command] = loop.create_future()
                                ack = await future
                            return ack
            finally:
                self._acks.pop(command, None)
        raise LinkError(
            f"{self.name}: no COMMAND_ACK to {what} after {self.attempts} × {self.timeout} s"
            f"{self._hint()}"
        )

    async def accepted(self, target: tuple[int, int], command: int, params, what: str) -> None:
        """:meth:`run`, and :class:`LinkError` unless the vehicle answered ``ACCEPTED``."""
        ack = await self.run(target, command, params, what)
        if ack.result != mavlink.MAV_RESULT_ACCEPTED:
            raise LinkError(f"{self.name}: vehicle refused {what}: {result_name(ack.result)}")
