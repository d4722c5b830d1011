"""The mocap's axes and body ids as a lab's Motive streams them, turned into the station's.

The station's world is z up, in metres (:mod:`groundstation.geometry`). Motive streams Y up
unless its streaming settings say Z up. With :attr:`UpAxis.Y` every pose that enters the
station (:meth:`groundstation.station.Station.mocap_in`) is taken into the world by the
rotation R of +90° about x, which keeps Motive's x and lays its up axis on z:

    (x, y, z)_world = (x, −z, y)_Motive.

The rotation is a change of basis of the bodies' own axes too (q_world = R q R⁻¹): the
vector part of the quaternion turns as a position does, and its scalar part stays. So a
rigid body created in Motive with its local y axis up (Motive's default: a body's axes are
the world's when it is created) has its local z axis up here, as the station needs (the
drone's body frame x forward, y left, z up; the rod's z axis from the hook to the joint).

Motive names each rigid body and gives it a streaming id; a hardware profile may pick a body
by either (:class:`BodyNames`), and :func:`body_name` finds a
selector's name in the model definitions.
"""

import enum
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import ClassVar

from drivers.natnet import MocapFrame, RigidBodyPose

BodySelector = str | int
"""A rigid body as Motive streams it: its name, or its streaming id."""


class UpAxis(enum.Enum):
    """Which of the mocap's axes points up."""

    Z = "z"
    """The station's own convention: nothing to convert."""
    Y = "y"
    """Motive's default: converted by the rotation of the module docstring."""


def y_up_to_world(values: Sequence[float]) -> tuple[float, float, float]:
    """A position (or a quaternion's vector part) in Motive's Y-up frame, in the world."""
    x, y, z = values
    return (x, -z, y)


def world_to_y_up(values: Sequence[float]) -> tuple[float, float, float]:
    """The inverse of :func:`y_up_to_world` (what a Y-up Motive streams for a world pose)."""
    x, y, z = values
    return (x, z, -y)


def pose_to_world(
    position: Sequence[float], quaternion_xyzw: Sequence[float], up: UpAxis
) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """A pose streamed with ``up`` as the world's: position [m] and quaternion x, y, z, w."""
    if up is UpAxis.Z:
        return tuple(position), tuple(quaternion_xyzw)
    return y_up_to_world(position), (*y_up_to_world(quaternion_xyzw[:3]), quaternion_xyzw[3])


def pose_to_y_up(
    position: Sequence[float], quaternion_xyzw: Sequence[float]
) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """A world pose as a Y-up Motive streams it (the fake NatNet server's ``--up-axis y``)."""
    return world_to_y_up(position), (*world_to_y_up(quaternion_xyzw[:3]), quaternion_xyzw[3])


def frame_to_world(frame: MocapFrame, up: UpAxis) -> MocapFrame:
    """``frame`` with every body's pose in the world frame (``frame`` itself when Z up)."""
    if up is UpAxis.Z:
        return frame
    bodies: dict[str, RigidBodyPose] = {}
    for name, pose in frame.bodies.items():
        position, quaternion = pose_to_world(pose.position, pose.quaternion_xyzw, up)
        bodies[name] = replace(pose, position=position, quaternion_xyzw=quaternion)
    return replace(frame, bodies=bodies)


def body_name(selector: BodySelector, defined: Mapping[str, int]) -> str | None:
    """The streaming name of ``selector`` among ``defined`` (name → streaming id, the model
    definitions), or None if Motive defines no such body."""
    if isinstance(selector, str):
        return selector if selector in defined else None
    return next((name for name, body_id in defined.items() if body_id == selector), None)


def describe(selector: BodySelector) -> str:
    """A selector for people: ``'drone'`` or ``id 3``."""
    return repr(selector) if isinstance(selector, str) else f"id {selector}"


@dataclass(frozen=True)
class BodyNames:
    """Streaming names of the mocap's rigid bodies (the world runner's by default).

    ``dolly`` is None when the mocap does not track the dolly; it is then estimated from
    car and trailer (:func:`groundstation.estimate.tracks.dolly_from_drawbar`). A body may
    also be given by its streaming id (an int, from a hardware profile); the station turns
    ids into names once it has the model definitions (:meth:`by_name`).
    """

    drone: BodySelector = "drone"
    rod: BodySelector = "rod"
    ugv: BodySelector = "ugv"
    trailer: BodySelector = "trailer"
    payload: BodySelector = "payload"
    dolly: BodySelector | None = None

    ROLES: ClassVar[tuple[str, ...]] = ("drone", "rod", "ugv", "trailer", "payload", "dolly")
    """The fields, in the order of the dry run's table."""

    def by_name(self, defined: Mapping[str, int]) -> "BodyNames":
        """These bodies with each streaming id replaced by its name in ``defined`` (name →
        id, the model definitions); an id Motive does not define stays an id, so that no
        frame's body matches it."""
        names = {}
        for role in self.ROLES:
            selector = getattr(self, role)
            if selector is not None:
                names[role] = body_name(selector, defined) or selector
        return replace(self, **names)

    def ugv_bodies(self) -> frozenset[str]:
        """The names of the UGV's bodies (car, trailer, payload and the dolly if tracked)."""
        return frozenset({self.ugv, self.trailer, self.payload, self.dolly} - {None})

    def required(self) -> tuple[BodySelector, ...]:
        """Every body the mission needs tracked, the dolly only if it is given."""
        names = (self.drone, self.rod, self.ugv, self.trailer, self.payload, self.dolly)
        return tuple(n for n in names if n is not None)
