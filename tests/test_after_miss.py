"""Where the payload is against its seat on the trailer: after a missed grasp on it, still
and upright, or knocked; before any grasp, still on the trailer or off it."""

import math
from types import SimpleNamespace

import numpy as np

from groundstation.config.mocap_axes import BodyNames
from groundstation.estimate.tracks import BodyTrack
from groundstation.mission import state_machine as sm
from groundstation.mission.watch import (
    LEFT_HOLD_S,
    LEFT_TRAILER_M,
    SEAT_TOLERANCE_M,
    SLIDING_M_S,
    PlanWatch,
)

SEAT = np.array([0.3, 0.0, 0.1])  # in the trailer's frame


def body(position, velocity=(0.0, 0.0, 0.0), yaw=0.0, tilt=0.0, spin=(0.0, 0.0, 0.0)):
    """A track yawed by ``yaw`` then tilted by ``tilt`` about its own x axis [rad]."""
    cy, sy, cx, sx = math.cos(yaw / 2), math.sin(yaw / 2), math.cos(tilt / 2), math.sin(tilt / 2)
    quaternion = np.array([cy * sx, sy * sx, sy * cx, cy * cx])  # q_z(yaw) · q_x(tilt), xyzw
    return BodyTrack(0.0, np.array(position, float), np.array(velocity, float), quaternion,
                     np.array(spin, float))  # fmt: skip


def watching(trailer: BodyTrack, phase=sm.Phase.TRACK) -> SimpleNamespace:
    """The part of a station the seat checks read, with a machine that has not grasped."""
    station = SimpleNamespace(
        tracks={"trailer": trailer}, options=SimpleNamespace(bodies=BodyNames()),
        payload_seat=SEAT, _off_trailer_since=None, events=[],
        machine=SimpleNamespace(grasped_at=None, missed_at=None, left_trailer_at=None,
                                phase=phase),
    )  # fmt: skip
    station.feed = station.events.append
    for name in ("_seat", "_seat_offsets", "_payload_knocked", "_watch_trailer"):
        setattr(station, name, getattr(PlanWatch, name).__get__(station))
    return station


def knocked(trailer: BodyTrack, payload: BodyTrack):
    return watching(trailer)._payload_knocked(payload)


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


def test_a_payload_off_the_trailer_before_the_grasp_is_told_once_after_the_hold():
    trailer = body([0.0, 0.0, 0.0])
    station = watching(trailer)
    cup = np.array([1.0, 0.0, 0.5])
    on_ground = body(SEAT + np.array([LEFT_TRAILER_M + 0.05, 0.0, -0.08]), tilt=math.radians(30))
    frames = round(LEFT_HOLD_S / 0.01)  # 10 ms frames
    for k in range(frames):
        station._watch_trailer(0.01 * k, cup, on_ground)
    assert station.events == []  # not yet held long enough
    station._watch_trailer(0.01 * frames + 1e-9, cup, on_ground)
    (told,) = station.events
    assert isinstance(told, sm.PayloadLeftTrailer) and told.time == 0.0
    assert "36 cm from its seat, tilted 30°; the hook's cup" in told.how  # √(35² + 8²)
    station.machine.left_trailer_at = told.time
    for k in range(frames + 1, 3 * frames):
        station._watch_trailer(0.01 * k, cup, on_ground)
    assert len(station.events) == 1


def test_a_payload_sliding_on_the_trailer_or_lifted_by_the_hook_is_not_off_the_trailer():
    trailer = body([0.0, 0.0, 0.0])
    cup = np.array([1.0, 0.0, 0.5])
    slid = body(SEAT + np.array([LEFT_TRAILER_M - 0.05, 0.0, 0.0]))
    far = body(SEAT + np.array([LEFT_TRAILER_M + 0.2, 0.0, 0.0]))
    station = watching(trailer)
    for k in range(60):
        station._watch_trailer(0.01 * k, cup, slid)
    assert station.events == []
    lifted = body(cup + np.array([0.02, 0.0, -0.2]))  # on its way up the hook, 2 cm off
    for k in range(60):
        station._watch_trailer(0.01 * k, cup, lifted)
    assert station.events == []
    for phase, grasped, missed in ((sm.Phase.TRACK, 5.0, None), (sm.Phase.TRACK, None, 5.0),
                                   (sm.Phase.CARRY, None, None)):  # fmt: skip
        station = watching(trailer, phase)
        station.machine.grasped_at, station.machine.missed_at = grasped, missed
        for k in range(60):
            station._watch_trailer(0.01 * k, cup, far)
        assert station.events == []
    station = watching(trailer)  # back on the plate within the hold: the clock starts again
    for k in range(60):
        station._watch_trailer(0.01 * k, cup, far if k % 20 < 15 else slid)
    assert station.events == []
