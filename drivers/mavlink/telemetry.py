"""Pure pieces of the MAVLink link: telemetry assembled from messages, and the vehicle clock.

Both take decoded pymavlink messages or numbers and return values; no I/O, no threads.
"""

import math
from collections import deque

import numpy as np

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


class TelemetryAssembler:
    """Keeps the latest of each telemetry message; each ``LOCAL_POSITION_NED`` makes a sample.

    Positions and velocities come in NED and leave in the world frame (z up); attitude
    likewise (:mod:`.protocol`).
    """

    def __init__(self) -> None:
        self.values: dict[str, float] = {}

    def take(self, message, received: float) -> Telemetry | None:
        """Note ``message``, received at ``received`` [s, station]; a sample if one is complete."""
        kind = message.get_type()
        values = self.values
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


class VehicleClock:
    """The vehicle clock as a line of the station clock, from clock exchanges.

    Each exchange gives (station time at its midpoint, vehicle time) [s]; the offset comes
    from the newest, the rate from a least-squares line through the last ``keep`` once they
    span at least ``span`` seconds.
    """

    def __init__(self, keep: int = 16, span: float = 1.0) -> None:
        self._samples: deque[tuple[float, float]] = deque(maxlen=keep)
        self._span = span
        self._line = (math.nan, math.nan, 1.0)

    @property
    def known(self) -> bool:
        """True after the first exchange."""
        return bool(self._samples)

    @property
    def skew(self) -> float:
        """Vehicle clock rate minus the station's; 0 until measurable."""
        return self._line[2] - 1

    def add(self, station: float, vehicle: float) -> None:
        """One exchange: ``vehicle`` [s] read at ``station`` [s]."""
        self._samples.append((station, vehicle))
        points = np.array(self._samples)
        newest = points[-1, 0]
        if len(points) >= 3 and newest - points[0, 0] >= self._span:
            rate, intercept = np.polyfit(points[:, 0] - newest, points[:, 1], 1)
        else:
            rate, intercept = 1.0, points[-1, 1]
        self._line = (newest, float(intercept), float(rate))

    def to_vehicle(self, station: float) -> float:
        """Vehicle clock [s] at ``station`` [s]; NaN before the first exchange."""
        reference, vehicle, rate = self._line
        return vehicle + rate * (station - reference)
