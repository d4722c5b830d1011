"""The drone's answer to START, the same over both radio links.

The answer is a :class:`StartStatus` code and, when refused, a reason in a few words. The
Crazyflie link carries both in the START reply of :mod:`drivers.crazyflie.commands` (status
byte, then the text); the MAVLink link carries the code in ``COMMAND_ACK.result_param2`` and
the text in a ``STATUSTEXT`` sent just before (:mod:`drivers.mavlink.protocol`). A link that
hears a refusal raises :class:`~drivers.errors.StartRefusedError` with the status and the text.
"""

import enum
from dataclasses import dataclass


class StartStatus(enum.IntEnum):
    """The drone's answer to START, as its wire code."""

    ACCEPTED = 0
    NOT_VERIFIED = 1
    """The slot's upload is missing, incomplete or failed its CRC."""
    CRC_DIFFERS = 2
    """The slot holds another blob than the one named."""
    INVALID_BUNDLE = 3
    """The verified bytes do not decode as a bundle."""
    EXPIRED = 4
    """The firmware refused: the plan ends before the drone's now."""
    GEOFENCE = 5
    """The firmware refused: the plan's reference leaves the geofence."""
    UNFLYABLE = 6
    """The firmware refused for another reason (e.g. a reference that is not finite)."""


@dataclass(frozen=True)
class StartVerdict:
    """A drone's answer to a start: the status and, when refused, why in words."""

    status: StartStatus
    reason: str = ""

    @property
    def accepted(self) -> bool:
        return self.status is StartStatus.ACCEPTED
