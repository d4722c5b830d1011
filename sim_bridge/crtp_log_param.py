"""The fake Crazyflie's LOGGING and PARAM ports: TOCs, log blocks at their periods, params.

:class:`LogParamPorts` is a part of :class:`~sim_bridge.fake_crazyflie.FakeCrazyflie` (its
base class): the log blocks' configuration and timers, the TOC v2 replies, and parameter
reads and writes, which reach the firmware's ``on_param`` (a float written with a number
that is not finite keeps its value, and counts as the fake's malformed packets do). It uses
the fake's ``firmware``, ``params``, ``counters``, ``_loop``, ``_peer``, ``_send``,
``_malformed`` and ``drone_time``.

LOGGING: TOC v2, reset, create/append (v2), delete, start, stop, periodic log data with the
24-bit millisecond timestamp; PARAM: TOC v2, read, write (answered with the new value).
"""

import errno
import logging
import math
import struct

from sim_bridge.crtp import (
    LOG_APPEND_V2,
    LOG_CREATE_V2,
    LOG_DELETE,
    CrtpPacket,
    CType,
    LogBlock,
    Port,
    TocEntry,
    configure_log_block,
    toc_reply,
)

logger = logging.getLogger(__name__)

_F = CType.FLOAT
LOG_TOC = (
    *(TocEntry("stateEstimate", n, _F) for n in ("x", "y", "z", "vx", "vy", "vz")),
    *(TocEntry("stateEstimate", n, _F) for n in ("roll", "pitch", "yaw")),
    TocEntry("hook", "alpha", _F),
    TocEntry("hook", "beta", _F),
    TocEntry("pm", "vbat", _F),
    TocEntry("mission", "state", CType.UINT8),
    TocEntry("mission", "slot", CType.UINT8),
    TocEntry("mission", "plan_id", CType.UINT32),
)
"""Log variables of the fake (the telemetry of :mod:`drivers.crazyflie`)."""
PARAM_TOC = (
    TocEntry("stabilizer", "controller", CType.UINT8, value=7),
    TocEntry("commander", "enHighLevel", CType.UINT8, value=1),
    TocEntry("pptraj", "traj_mode_drone", CType.UINT8, value=1),
    TocEntry("Lqr2", "rod_length_safety", _F, value=0.6),
    TocEntry("Lqr2", "payload_mass", _F, value=0.02),
    TocEntry("mission", "slots", CType.UINT8, read_only=True, value=2),
)
"""Parameters of the fake, with their initial values."""


class LogParamPorts:
    """The LOGGING and PARAM ports of the fake (module docstring)."""

    def _init_log_param(self) -> None:
        self.params = {entry.full_name: entry.value for entry in PARAM_TOC}
        self._blocks: dict[int, LogBlock] = {}
        self._log_timers = {}

    def _toc(self, packet: CrtpPacket, entries: tuple[TocEntry, ...], *, log: bool):
        reply = toc_reply(entries, packet.data, log=log)
        return NotImplemented if reply is None else CrtpPacket(packet.port, 0, reply)

    def _logging(self, packet: CrtpPacket):
        if packet.channel == 0:
            return self._toc(packet, LOG_TOC, log=True)
        if packet.channel != 1:
            return NotImplemented
        command, data = packet.data[0], packet.data[1:]
        if command == 5:  # reset
            self.close_blocks()
            return CrtpPacket(Port.LOGGING, 1, bytes([5, 0, 0]))
        block_id = data[0]
        handle = self._log_timers.pop(block_id, None)
        if handle is not None:
            handle.cancel()
        if command in (LOG_CREATE_V2, LOG_APPEND_V2, LOG_DELETE):
            status = configure_log_block(self._blocks, LOG_TOC, command, data)
        elif command in (3, 4):  # start (period in 10 ms), stop
            status = 0 if block_id in self._blocks else errno.ENOENT
            if command == 3 and status == 0:
                period = max(data[1], 1) * 0.01
                self._log_tick(block_id, period, self._loop.time() + period)
        else:
            return NotImplemented
        return CrtpPacket(Port.LOGGING, 1, bytes([command, block_id, status]))

    def close_blocks(self) -> None:
        """Stop and delete every log block (the LOGGING reset)."""
        for handle in self._log_timers.values():
            handle.cancel()
        self._log_timers.clear()
        self._blocks.clear()

    def _log_tick(self, block_id: int, period: float, due: float) -> None:
        now = self._loop.time()
        drone_time = self.drone_time()
        values = self.firmware.log_values(drone_time)
        try:
            data = self._blocks[block_id].pack(block_id, values, round(drone_time * 1000))
        except (struct.error, ValueError, OverflowError) as error:  # a value the type can't hold
            self.counters["log_errors"] += 1
            logger.warning("log block %d: %s", block_id, error)
        else:
            self._send(CrtpPacket(Port.LOGGING, 2, data), self._peer)
        due = max(due + period, now)
        self._log_timers[block_id] = self._loop.call_at(due, self._log_tick, block_id, period, due)

    def _param(self, packet: CrtpPacket):
        if packet.channel == 0:
            return self._toc(packet, PARAM_TOC, log=False)
        if packet.channel not in (1, 2):
            return NotImplemented
        ident = packet.data[0] | packet.data[1] << 8
        if ident >= len(PARAM_TOC):
            return NotImplemented
        entry = PARAM_TOC[ident]
        code = "<" + entry.ctype.code
        if packet.channel == 2 and not entry.read_only:
            (value,) = struct.unpack(code, packet.data[2:])
            if entry.ctype is CType.FLOAT and not math.isfinite(value):
                # kept as it was; the reply (cflib waits for one) gives the value kept
                self._malformed(packet, f"param {entry.full_name}: {value} is not finite")
            else:
                self.params[entry.full_name] = value
                self.firmware.on_param(entry.full_name, value)
        value = self.params[entry.full_name]
        value = float(value) if entry.ctype is CType.FLOAT else int(value)
        status = b"\x00" if packet.channel == 1 else b""
        return CrtpPacket(
            Port.PARAM, packet.channel, packet.data[:2] + status + struct.pack(code, value)
        )
