"""The OptiTrack NatNet client: rigid-body poses by name, stamped on the station clock.

- :mod:`.client`: :class:`NatNetClient` (async context manager; ``frames()`` async iterator),
  the frames it yields and its statistics;
- :mod:`.config`: :class:`NatNetConfig`, where the server is and how to listen to it;
- :mod:`.clock`: :class:`ClockMap`, server ticks → station clock.

The wire format is :mod:`drivers.protocol.natnet`.
"""

from drivers.natnet.client import MocapFrame, NatNetClient, NatNetStatistics, RigidBodyPose
from drivers.natnet.clock import ClockMap
from drivers.natnet.config import NatNetConfig

__all__ = [
    "ClockMap",
    "MocapFrame",
    "NatNetClient",
    "NatNetConfig",
    "NatNetStatistics",
    "RigidBodyPose",
]
