"""Pure pieces of the MAVLink link: telemetry assembled from messages.

It takes decoded pymavlink messages and returns values; no I/O, no threads. A message that
carries a NaN or infinite number is not taken: it leaves every value as it was and makes no
sample (counted in :attr:`TelemetryAssembler.refused`), so one bad message cannot spoil the
samples after it. The vehicle clock is
:class:`drivers.clock.VehicleClock` (both links fit it the same way), imported here too.
"""

import math
from collections import Counter

import numpy as np

from drivers.clock import VehicleClock as VehicleClock
from drivers.link import Telemetry
from drivers.mavlink.protocol import (
    HOOK_ALPHA,
    HOOK_BETA,
    MISSION_SLOT,
    MISSION_STATE,
    euler_from_mavlink,
    ned_to_world,
)

NO_BATTERY = 0xFFFF
"""``SYS_STATUS.voltage_battery`` when the vehicle does not know [mV]."""


_NUMBERS = {
    "NAMED_VALUE_FLOAT": ("value",),
    "NAMED_VALUE_INT": ("value",),
    "ATTITUDE": ("roll", "pitch", "yaw"),
    "LOCAL_POSITION_NED": ("x", "y", "z", "vx", "vy", "vz"),
}
"""The numbers of each message that must be finite for the message to be taken."""


def _finite(message, fields: tuple[str, ...]) -> bool:
    try:
        return all(math.isfinite(getattr(message, name)) for name in fields)
    except (AttributeError, TypeError, OverflowError):
        return False


class TelemetryAssembler:
    """Keeps the latest of each telemetry message; each ``LOCAL_POSITION_NED`` makes a sample.

    Positions and velocities come in NED and leave in the world frame (z up); attitude
    likewise (:mod:`.protocol`).
    """

    def __init__(self) -> None:
        self.values: dict[str, float] = {}
        self.refused: Counter[str] = Counter()
        """Messages not taken for a non-finite number, by message type."""

    def take(self, message, received: float) -> Telemetry | None:
        """Note ``message``, received at ``received`` [s, station]; a sample if one is complete."""
        kind = message.get_type()
        values = self.values
        fields = _NUMBERS.get(kind)
        if fields is not None and not _finite(message, fields):
            self.refused[kind] += 1
            return None
        if kind in ("NAMED_VALUE_FLOAT", "NAMED_VALUE_INT"):
            values[message.name] = float(message.value)
        elif kind == "ATTITUDE":
            attitude = euler_from_mavlink(message.roll, message.pitch, message.yaw)
            values.update(zip(("roll", "pitch", "yaw"), attitude.tolist(), strict=True))
        elif kind == "SYS_STATUS":
            volts = message.voltage_battery
            values["battery"] = math.nan if volts == NO_BATTERY else volts / 1000
        elif kind == "LOCAL_POSITION_NED":
            return self._sample(message, received)
        return None

    def _sample(self, message, received: float) -> Telemetry:
        values = self.values

        def pick(*names):
            return np.array([values.get(name, math.nan) for name in names], dtype=float)

        return Telemetry(
            time=received,
            drone_time=message.time_boot_ms / 1000,
            position=ned_to_world([message.x, message.y, message.z]),
            velocity=ned_to_world([message.vx, message.vy, message.vz]),
            attitude=pick("roll", "pitch", "yaw"),
            hook_angles=pick(HOOK_ALPHA, HOOK_BETA),
            battery=values.get("battery", math.nan),
            mission_state=int(values.get(MISSION_STATE, -1)),
            slot=int(values.get(MISSION_SLOT, -1)),
        )
