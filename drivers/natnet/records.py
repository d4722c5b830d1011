"""What the NatNet client yields and reports: named poses, frames, statistics.

Part of :mod:`drivers.natnet.client`, which re-exports these.
"""

from collections.abc import Mapping
from dataclasses import dataclass


@dataclass(frozen=True)
class RigidBodyPose:
    """One named rigid body of a frame.

    Attributes
    ----------
    name, id
        The body's streaming name and id (from the model definitions).
    position
        x, y, z [m, mocap world frame].
    quaternion_xyzw
        Orientation qx, qy, qz, qw (scalar last, as on the wire).
    mean_error
        Mean marker error [m].
    tracking_valid
        False when the server did not track the body in this frame.
    """

    name: str
    id: int
    position: tuple[float, float, float]
    quaternion_xyzw: tuple[float, float, float, float]
    mean_error: float
    tracking_valid: bool


@dataclass(frozen=True, eq=False)
class MocapFrame:
    """A frame as the station sees it.

    Attributes
    ----------
    frame_number
        The server's frame counter.
    bodies
        Rigid bodies by name; bodies whose id has no name yet are left out.
    server_time
        The frame's timestamp [s, server clock].
    exposure_time
        Camera mid-exposure [s, station clock]; the best time of the poses.
    receive_time
        Arrival of the datagram [s, station clock].
    latency
        ``receive_time − exposure_time`` [s]: cameras, server and network.
    server_latency
        Transmit − mid-exposure from the server's own stamps [s].
    """

    frame_number: int
    bodies: Mapping[str, RigidBodyPose]
    server_time: float
    exposure_time: float
    receive_time: float
    latency: float
    server_latency: float


@dataclass(frozen=True)
class NatNetStatistics:
    """Counters since connecting, and rates and latencies over the recent frames.

    Attributes
    ----------
    frames
        Frames accepted.
    lost
        Frame numbers skipped (gaps).
    stale
        Frames dropped for a number a little below the last one (repeats, out of order).
    overflow
        Frames discarded because an iterator's queue was full.
    malformed
        Datagrams from the server that did not parse.
    foreign
        Datagrams from other addresses, or from ports of the server's address that may not
        send them (:mod:`drivers.natnet.guard`), dropped unread.
    unknown_bodies
        Rigid-body records whose id had no name.
    rate
        Frames per second over the last second [Hz].
    latency_mean, latency_max
        Exposure → arrival over the last ``clock_window`` frames [s].
    held
        Frames numbered far from the last one and not continued by the next frame: a forged
        or stray frame, or the first of a restarted counter (:mod:`drivers.natnet.guard`).
    restarts
        New frame sequences taken: a server that restarted its counter or skipped more than
        :data:`~drivers.natnet.guard.MAX_JUMP` numbers after a stall. Each cost one held
        frame, so ``held - restarts`` counts the far frames never confirmed.
    unsolicited
        MODELDEF replies that came when none was asked for, dropped.
    non_rotation
        Tracked bodies delivered as untracked because their quaternion was far from unit
        length.
    """

    frames: int
    lost: int
    stale: int
    overflow: int
    malformed: int
    foreign: int
    unknown_bodies: int
    rate: float
    latency_mean: float
    latency_max: float
    held: int = 0
    restarts: int = 0
    unsolicited: int = 0
    non_rotation: int = 0

    @property
    def dropped(self) -> int:
        """Frames that did not reach an iterator: lost, stale, held or overflowed."""
        return self.lost + self.stale + self.held + self.overflow
