"""Where the payload is after a missed grasp: on its seat, still and upright, or knocked."""

import math
from types import SimpleNamespace

import numpy as np

from groundstation.mission.estimate import BodyTrack
from groundstation.mission.mocap_axes import BodyNames
from groundstation.mission.watch import SEAT_TOLERANCE_M, SLIDING_M_S, PlanWatch

SEAT = np.array([0.3, 0.0, 0.1])  # in the trailer's frame


def body(position, velocity=(0.0, 0.0, 0.0), yaw=0.0, tilt=0.0, spin=(0.0, 0.0, 0.0)):
    """A track yawed by ``yaw`` then tilted by ``tilt`` about its own x axis [rad]."""
    cy, sy, cx, sx = math.cos(yaw / 2), math.sin(yaw / 2), math.cos(tilt / 2), math.sin(tilt / 2)
    quaternion = np.array([cy * sx, sy * sx, sy * cx, cy * cx])  # q_z(yaw) · q_x(tilt), xyzw
    return BodyTrack(0.0, np.array(position, float), np.array(velocity, float), quaternion,
                     np.array(spin, float))  # fmt: skip


def knocked(trailer: BodyTrack, payload: BodyTrack):
    station = SimpleNamespace(
        tracks={"trailer": trailer}, options=SimpleNamespace(bodies=BodyNames()), payload_seat=SEAT
    )
    station._seat = lambda trailer: PlanWatch._seat(station, trailer)
    return PlanWatch._payload_knocked(station, payload)


def test_a_payload_still_on_its_seat_of_a_turning_trailer_is_in_place():
    yaw_rate = 1.5  # [rad/s]: the seat, 0.3 m from the trailer's origin, moves 0.45 m/s faster
    trailer = body([1.0, 2.0, 0.0], velocity=[0.0, 0.8, 0.0], yaw=math.pi / 2,
                   spin=[0.0, 0.0, yaw_rate])  # fmt: skip
    seat = trailer.position + np.array([0.0, 0.3, 0.1])  # the seat turned by the yaw
    riding = np.array([0.0, 0.8, 0.0]) + np.cross([0.0, 0.0, yaw_rate], seat - trailer.position)
    assert (
        knocked(trailer, body(seat + np.array([0.05, 0.0, 0.0]), riding, yaw=math.pi / 2)) is None
    )


def test_a_payload_pushed_off_its_seat_tilted_or_sliding_is_knocked():
    trailer = body([0.0, 0.0, 0.0])
    seat = SEAT
    far = knocked(trailer, body(seat + np.array([SEAT_TOLERANCE_M + 0.01, 0.0, 0.0])))
    assert far is not None and "16.0 cm from its seat" in far
    assert "tilted 20°" in knocked(trailer, body(seat, tilt=math.radians(20)))
    sliding = knocked(trailer, body(seat, velocity=[SLIDING_M_S + 0.05, 0.0, 0.0]))
    assert sliding is not None and "moving at 0.15 m/s" in sliding
    assert knocked(body([0.0, 0.0, 0.0]), body(seat)) is None
