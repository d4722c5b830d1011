"""Mocap dropouts: spans in which tracking is lost, for the fake NatNet server and the drone.

On real hardware a lost track means no frames from Motive, so the station has nothing to
forward and the drone's external-pose stream stops too. ``python -m sim_bridge
--mocap-dropout START_S:DURATION_S`` models both ends: the fake NatNet server sends no frame
exposed inside a span (:attr:`~sim_bridge.natnet_server.FakeNatNetConfig.dropouts`), and
:class:`PoseDropout` drops the external poses that reach the firmware inside one, whatever
the station sends.
"""

import argparse
import math
from collections import Counter
from collections.abc import Callable, Mapping, Sequence

Dropout = tuple[float, float]
"""(start, duration) [s]."""


def parse_dropout(text: str) -> Dropout:
    """``START_S:DURATION_S`` → (start, duration); argparse's error for a bad one."""
    start, separator, duration = text.partition(":")
    try:
        values = (float(start), float(duration))
    except ValueError:
        values = None
    if not separator or values is None or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected START_S:DURATION_S, got {text!r}")
    if values[0] < 0 or values[1] <= 0:
        raise argparse.ArgumentTypeError(f"start must be ≥ 0 s and duration > 0 s: {text!r}")
    return values


def in_dropout(dropouts: Sequence[Dropout], time: float) -> bool:
    """True if ``time`` [s] lies in some [start, start + duration)."""
    return any(start <= time < start + duration for start, duration in dropouts)


class PoseDropout:
    """A :class:`~sim_bridge.firmware_interface.Firmware` in front of another that loses poses.

    Every call is passed on, except ``on_pose`` while ``clock()`` [s] lies in a dropout; those
    are counted in ``counters["pose_dropout"]``.
    """

    def __init__(
        self,
        firmware,
        dropouts: Sequence[Dropout],
        clock: Callable[[], float],
        counters: Counter | None = None,
    ) -> None:
        self.inner = firmware
        self.dropouts = tuple(dropouts)
        self.clock = clock
        self.counters = Counter() if counters is None else counters

    @property
    def app(self):
        """The inner firmware's mission app."""
        return self.inner.app

    def on_pose(self, body, position, quaternion, time) -> None:
        if in_dropout(self.dropouts, self.clock()):
            self.counters["pose_dropout"] += 1
            return
        self.inner.on_pose(body, position, quaternion, time)

    def on_command(self, command, time) -> None:
        self.inner.on_command(command, time)

    def on_app(self, packet, time):
        return self.inner.on_app(packet, time)

    def flying_slot(self, time):
        return self.inner.flying_slot(time)

    def on_param(self, name: str, value: float) -> None:
        self.inner.on_param(name, value)

    def on_shift(self, plan_id, shift, unloaded, time) -> None:
        self.inner.on_shift(plan_id, shift, unloaded, time)

    def log_values(self, time) -> Mapping[str, float]:
        return self.inner.log_values(time)
