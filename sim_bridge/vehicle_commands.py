"""What the fake MAVLink vehicle does with a ``COMMAND_LONG``, and its ``COMMAND_ACK``.

- ``MAV_CMD_COMPONENT_ARM_DISARM``: arm (param1 1), disarm (0), force disarm (0 with
  param2 :data:`~drivers.mavlink.protocol.FORCE_DISARM`: the stop, which also forgets every
  START); any other param1 fails;
- ``MAV_CMD_NAV_TAKEOFF`` to param7 [m, world z] over param3 [s] (3 s if unreadable), yaw
  from the NED heading param4 if finite; ``MAV_CMD_NAV_LAND`` over param3;
- the private START_PLAN: the onboard app's START (:meth:`Firmware.on_app`, the app
  channel's command of :mod:`drivers.crazyflie.commands`), whose C mission layer gives the
  verdict: refused (``MAV_RESULT_DENIED``, ``result_param2`` a
  :class:`~drivers.protocol.start.StartStatus`, preceded by a ``STATUSTEXT`` with the
  reason) unless its slot holds a verified upload with the named CRC that decodes as a
  bundle whose plan is flyable; a resent START is answered again but starts only once;
- a command whose parameters cannot be read (NaN, infinite, out of range) is refused
  (``MAV_RESULT_DENIED``, ``result_param2`` :data:`UNREADABLE_COMMAND`); any other command
  gets ``MAV_RESULT_UNSUPPORTED``.
"""

import logging
import math
from collections import Counter
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from drivers.crazyflie.commands import StartReply, StartRequest, decode_command, encode_command
from drivers.errors import ProtocolError
from drivers.mavlink.protocol import FORCE_DISARM, START_PLAN, decode_start, start_refusal_text
from drivers.protocol.start import StartStatus, StartVerdict
from sim_bridge.firmware_interface import DroneCommand, Firmware

logger = logging.getLogger(__name__)

_ACCEPTED, _DENIED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED
UNREADABLE_COMMAND = 255
"""``result_param2`` of a command refused because its parameters cannot be read: no
:class:`~drivers.protocol.start.StartStatus` (whose 0 is ACCEPTED)."""


class VehicleCommands:
    """The fake vehicle's command handling (module docstring).

    Parameters
    ----------
    firmware
        What the commands are handed to, decoded (:class:`DroneCommand`; a START as the
        onboard app's command).
    counters
        The vehicle's counters (``command <kind>``, ``malformed``, ``unsupported``).
    clock
        The vehicle clock [s since boot].
    send
        Sends one MAVLink message to the station (the refusal's ``STATUSTEXT``).
    """

    def __init__(
        self,
        firmware: Firmware,
        counters: Counter,
        clock: Callable[[], float],
        send: Callable[[object], None],
    ) -> None:
        self.firmware = firmware
        self.counters = counters
        self.armed = False
        self._clock = clock
        self._send = send
        self._last_start: tuple[tuple[int, int, int], StartVerdict] | None = None
        """The last START's (slot, crc, start) and its verdict: a resend of it (its ACK
        lost) is answered again without starting twice; only the last is kept, as the C
        app keeps its last START, so a stream of STARTs costs no memory."""
        self._seq = 0
        """Sequence number of the last START handed to the app (each new one differs, so
        the app never takes it for a repeat: repeats are answered here)."""

    def answer(self, message):
        """Run one ``COMMAND_LONG``; returns its ``COMMAND_ACK`` to the sender."""
        try:
            result, detail = self._run(message)
        except ProtocolError as error:  # parameters it cannot read: refused, with an answer
            self.counters["malformed"] += 1
            logger.debug("command %d refused: %s", message.command, error)
            result, detail = _DENIED, UNREADABLE_COMMAND
        return mavlink.MAVLink_command_ack_message(
            message.command, result, 0, detail, message.get_srcSystem(), message.get_srcComponent()
        )

    def _run(self, message) -> tuple[int, int]:
        """(MAV_RESULT, result_param2) of one COMMAND_LONG; :class:`ProtocolError` if its
        parameters cannot be read."""
        p = (message.param1, message.param2, message.param3, message.param4)
        p += (message.param5, message.param6, message.param7)
        if message.command == START_PLAN:
            status = self._start(p)
            return (_ACCEPTED if status is StartStatus.ACCEPTED else _DENIED), int(status)
        if message.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if not (math.isfinite(p[0]) and math.isfinite(p[1])):
                return mavlink.MAV_RESULT_DENIED, 0
            if p[0] == 1:
                self.armed = True
                self._firmware_command(DroneCommand("arm"))
            elif p[0] == 0:
                self.armed = False
                stop = p[1] == FORCE_DISARM
                if stop:
                    self._last_start = None
                self._firmware_command(DroneCommand("stop" if stop else "disarm"))
            else:
                return mavlink.MAV_RESULT_FAILED, 0
            return _ACCEPTED, 0
        if message.command in (mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_LAND):
            duration = p[2] if math.isfinite(p[2]) and p[2] > 0 else 3.0
            if message.command == mavlink.MAV_CMD_NAV_LAND:
                self._firmware_command(DroneCommand("land", 0.0, duration))
                return _ACCEPTED, 0
            if not math.isfinite(p[6]):
                return mavlink.MAV_RESULT_FAILED, 0
            yaw = None if not math.isfinite(p[3]) else -p[3]  # NED heading → world yaw
            self._firmware_command(DroneCommand("takeoff", p[6], duration, yaw))
            return _ACCEPTED, 0
        self.counters["unsupported"] += 1
        return mavlink.MAV_RESULT_UNSUPPORTED, 0

    def _firmware_command(self, command: DroneCommand) -> None:
        self.counters[f"command {command.kind}"] += 1
        self.firmware.on_command(command, self._clock())

    def _start(self, params: tuple[float, ...]) -> StartStatus:
        slot, crc, start_us = decode_start(params)
        key = (slot, crc, start_us)
        if self._last_start is not None and self._last_start[0] == key:  # resent: answer again
            verdict = self._last_start[1]
        else:
            verdict = self._app_start(slot, crc, start_us)
            logger.info("start of slot %d: %s %s", slot, verdict.status.name, verdict.reason)
            self._last_start = (key, verdict)
        if not verdict.accepted:  # the why, in words, just before the ACK
            text = start_refusal_text(slot, verdict.status, verdict.reason)
            self._send(
                mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_WARNING, text.encode())
            )
        return verdict.status

    def _app_start(self, slot: int, crc: int, start_us: int) -> StartVerdict:
        """The onboard app's verdict on flying ``slot`` (CRC-32 ``crc``) from ``start_us``
        [µs, drone clock]; :class:`ProtocolError` if it cannot be asked or does not answer."""
        self._seq = (self._seq + 1) % 256
        request = encode_command(StartRequest(self._seq, slot, crc, start_us))
        answer = self.firmware.on_app(request, self._clock())
        reply = None if answer.reply is None else decode_command(answer.reply, from_drone=True)
        if not isinstance(reply, StartReply):
            raise ProtocolError(f"start of slot {slot}: the onboard app answered {reply}")
        return StartVerdict(StartStatus(reply.status), reply.reason)
