"""The UGV's path-following controller run on the station, beside the real one.

The steering the UGV's controller commands (the front knuckles' angle) enters the twin's
initial state, and no motion capture sees it: the car's yaw rate shows it late and noisily
on rough ground (:func:`groundstation.twin.measurement.steer_in_effect`). The shadow runs
the UGV's own law (:class:`~groundstation.twin.ugv_controller.UgvController`) once per
control period of mocap time on the car's track; on rough terrain at 0.85 m/s its command
is the UGV's within 0.02 rad, and the twin started from it is off by 1.9 cm one second
ahead where the yaw rate's steering leaves it 3.1 cm off (90th percentile over 16 starts
on one terrain).

The controller's other hidden state, its reference's lead over the car, is left to the
twin's default (none): the shadow's reference starts where it first sees the car moving,
not where the UGV's did, and its lead is off by the few centimetres the car lagged its
reference then, more than the lead itself (±1 cm when driving).
"""

from __future__ import annotations

import math

from groundstation.estimate.tracks import BodyTrack
from groundstation.geometry import yaw_angles
from groundstation.twin.path import ClosedPath
from groundstation.twin.ugv_controller import UgvController
from groundstation.twin.world import CarState

AT_REST_M_S = 0.05
"""Below this speed the car is taken to be standing, its controller not yet running: the
shadow restarts from it (its reference would otherwise run away from a car that waits)."""


def car_state(track: BodyTrack) -> CarState:
    """The controller's input from the car's track (yaw from the quaternion, speeds in the
    chassis's heading, the yaw rate about the world's z)."""
    vx, vy, _ = track.velocity
    return CarState.from_velocity(
        track.position, float(yaw_angles(track.quaternion_xyzw, "xyzw")), float(vx), float(vy),
        float(track.angular_velocity[2]),
    )  # fmt: skip


class UgvShadow:
    """The UGV's controller fed with the tracked car (module docstring).

    Parameters
    ----------
    path : ClosedPath
        The UGV's reference path.
    speed : float
        Its reference speed [m/s].
    """

    def __init__(self, path: ClosedPath, speed: float) -> None:
        self.controller = UgvController(path, speed)
        self._next = -math.inf
        self._running = False

    def update(self, car: BodyTrack) -> None:
        """Run the law if a control period of mocap time has passed since it last ran."""
        if car.time < self._next:
            return
        self._next = max(self._next + self.controller.period, car.time)
        state = car_state(car)
        if state.speed < AT_REST_M_S:
            self._running = False
            return
        if not self._running:
            self.controller.reset(state)
            self._running = True
        self.controller.update(state)

    @property
    def steer(self) -> float | None:
        """The steering commanded [rad]; None while the shadow is not running (the twin
        then reads it off the yaw rate)."""
        return self.controller.steer if self._running else None
