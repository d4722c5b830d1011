"""State estimation from the motion capture: the station's trackers, pure functions.

Each rigid body is tracked by an α-β filter (position and velocity) and a low-pass filter
of the angular velocity from successive orientations, so velocities come from filtering,
not from raw differences. The rod's angles α, β (eq. 2b) and their rates are tracked the
same way. From the tracks: :func:`drone_state` gives ξ (eq. 1), :func:`ugv_measurement` the
twin's input (with :func:`dolly_from_drawbar` when the dolly is not tracked), and
:func:`grasp_step` decides from the mocap alone whether the payload hangs on the hook.
Quaternions are x, y, z, w (as NatNet sends them) unless said otherwise; the rotations and
rod angles are :mod:`groundstation.geometry`'s.

The trackers never take a non-finite number in: a frame whose position, orientation or time
is NaN or infinite, or whose quaternion is not near unit length, leaves the track as it was
(and with no track yet raises :class:`~groundstation.errors.ModelDomainError`), so one bad
frame cannot poison the frames after it.
"""

import math
from dataclasses import dataclass

import numpy as np

from groundstation.errors import ConfigError, ModelDomainError
from groundstation.geometry import (
    norm,
    quaternion_from_matrix,
    reorder_quaternion,
    rod_angles,
    rod_direction_from_quaternion,
    roll_pitch_yaw,
    rotation_matrix,
    rotation_vector_between,
)
from groundstation.twin.bodies import Payload
from groundstation.twin.predictor import BodyMeasurement, UgvMeasurement


@dataclass(frozen=True)
class TrackingFilter:
    """Gains of the body trackers.

    Attributes
    ----------
    position_gain, velocity_gain
        α and β of the α-β filter, 0 < β < α ≤ 1 (β = α² / (2 − α) is the critically damped
        choice; at 240 Hz the defaults track with a bandwidth of about 5 Hz).
    angular_gain
        Low-pass gain of the angular velocity (and of the rod-angle rates) per frame.
    max_gap_s
        A frame later than this after the last restarts the track [s].
    """

    position_gain: float = 0.2
    velocity_gain: float = 0.022
    angular_gain: float = 0.2
    max_gap_s: float = 0.25

    def __post_init__(self) -> None:
        if not (0 < self.velocity_gain < self.position_gain <= 1 and 0 < self.angular_gain <= 1):
            raise ConfigError("TrackingFilter: need 0 < β < α <= 1 and 0 < angular_gain <= 1")
        if not self.max_gap_s > 0:
            raise ConfigError(f"TrackingFilter.max_gap_s: expected > 0, got {self.max_gap_s!r}")


@dataclass(frozen=True)
class BodyTrack:
    """A tracked rigid body.

    Attributes
    ----------
    time
        Of the last frame [s, station clock].
    position, velocity
        (3,) [m], [m/s], world frame; filtered.
    quaternion_xyzw
        (4,) orientation, body to world, as measured (sign kept continuous).
    angular_velocity
        (3,) [rad/s], world axes; filtered.
    """

    time: float
    position: np.ndarray
    velocity: np.ndarray
    quaternion_xyzw: np.ndarray
    angular_velocity: np.ndarray


# The trackers run for every body of every mocap frame (hundreds of times a second), on 3-
# and 4-vectors: components are taken as Python floats and norms as sqrt(v·v), which is
# what np.linalg.norm computes, so the numbers are the same to the bit without numpy's
# per-call overhead on tiny arrays (as in :mod:`groundstation.geometry`).


def _all_finite(v: np.ndarray) -> bool:
    return bool(np.isfinite(v).all())


_QUATERNION_NORM = (0.5, 2.0)
"""A measured quaternion's length must lie in this range to be taken as a rotation."""


def _pose_fault(position, quaternion_xyzw, time_s) -> str | None:
    """Why a measured pose cannot enter a track, or None if it can."""
    try:
        time_s = float(time_s)
        q = np.asarray(quaternion_xyzw, dtype=float)
        z = np.zeros(3) if position is None else np.asarray(position, dtype=float)
    except (TypeError, ValueError):
        return "not numbers"
    if z.shape != (3,) or q.shape != (4,):
        return f"position {z.shape} and quaternion {q.shape}, expected (3,) and (4,)"
    if not (math.isfinite(time_s) and _all_finite(z) and _all_finite(q)):
        return "a non-finite number"
    low, high = _QUATERNION_NORM
    length = norm(q)
    if not low <= length <= high:
        return f"a quaternion of length {length:.3g}"
    return None


def _keep(previous, fault: str, what: str):
    if previous is None:
        raise ModelDomainError(f"{what}: cannot start a track from a pose with {fault}")
    return previous


def _finite_track(track) -> bool:
    arrays = []
    for value in vars(track).values():
        if value is None:
            continue
        if isinstance(value, float):
            if not math.isfinite(value):
                return False
        else:
            arrays.append(np.ravel(value))
    return not arrays or _all_finite(np.concatenate(arrays))  # one test for all the arrays


def track_body(
    previous: BodyTrack | None,
    position,
    quaternion_xyzw,
    time_s: float,
    config: TrackingFilter,
) -> BodyTrack:
    """The track after one more frame: α-β filter on position, low-pass on angular velocity.

    A first frame, a frame more than ``config.max_gap_s`` after the last, or one not later
    than it (re)starts the track at rest. A pose that cannot be measured (module docstring)
    returns ``previous`` unchanged.
    """
    fault = _pose_fault(position, quaternion_xyzw, time_s)
    if fault is not None:
        return _keep(previous, fault, "track_body")
    if previous is not None and not _finite_track(previous):
        previous = None
    z = np.asarray(position, dtype=float)
    q = np.asarray(quaternion_xyzw, dtype=float)
    q = q / norm(q)
    if previous is None or not 0 < time_s - previous.time <= config.max_gap_s:
        return BodyTrack(time_s, z, np.zeros(3), q, np.zeros(3))
    dt = time_s - previous.time
    # Per component on floats, the same operations in the same order as the array forms
    # p + v dt, z − p̂, v + (β/dt) r, p̂ + α r and ω + g (ω_m − ω).
    gain_v, gain_p, gain_w = config.velocity_gain / dt, config.position_gain, config.angular_gain
    predicted, velocity, position = [], [], []
    for p, v, m in zip(
        previous.position.tolist(), previous.velocity.tolist(), z.tolist(), strict=True
    ):
        p_hat = p + v * dt
        r = m - p_hat
        predicted.append(p_hat)
        velocity.append(v + gain_v * r)
        position.append(p_hat + gain_p * r)
    if q @ previous.quaternion_xyzw < 0:
        q = -q
    measured = rotation_vector_between(previous.quaternion_xyzw, q, "xyzw").tolist()
    rate = [
        w + gain_w * (m / dt - w)
        for w, m in zip(previous.angular_velocity.tolist(), measured, strict=True)
    ]
    return BodyTrack(time_s, np.array(position), np.array(velocity), q, np.array(rate))


@dataclass(frozen=True)
class RodTrack:
    """The rod's angles [α, β] [rad] (eq. 2b) and their rates [rad/s], filtered."""

    time: float
    angles: np.ndarray
    rates: np.ndarray


def track_rod(
    previous: RodTrack | None, quaternion_xyzw, time_s: float, config: TrackingFilter
) -> RodTrack:
    """The rod track after one more frame of the rod's orientation (x, y, z, w).

    An orientation that cannot be measured (module docstring) returns ``previous`` unchanged.
    """
    fault = _pose_fault(None, quaternion_xyzw, time_s)
    if fault is not None:
        return _keep(previous, fault, "track_rod")
    if previous is not None and not _finite_track(previous):
        previous = None
    angles = rod_angles(rod_direction_from_quaternion(quaternion_xyzw, "xyzw"))
    if previous is None or not 0 < time_s - previous.time <= config.max_gap_s:
        return RodTrack(time_s, angles, np.zeros(2))
    dt = time_s - previous.time
    change = angles - previous.angles
    change[1] = math.remainder(change[1], 2 * math.pi)
    rates = previous.rates + config.angular_gain * (change / dt - previous.rates)
    return RodTrack(time_s, angles, rates)


def drone_state(drone: BodyTrack, rod: RodTrack) -> np.ndarray:
    """ξ = [r, ṙ, φ θ ψ, ω (body axes), α, β, α̇, β̇] (eq. 1), (16,), from the tracks."""
    rpy = roll_pitch_yaw(drone.quaternion_xyzw, "xyzw")
    omega_body = rotation_matrix(drone.quaternion_xyzw, "xyzw").T @ drone.angular_velocity
    return np.concatenate([drone.position, drone.velocity, rpy, omega_body, rod.angles, rod.rates])


def _measurement(track: BodyTrack) -> BodyMeasurement:
    quaternion_wxyz = reorder_quaternion(track.quaternion_xyzw, "xyzw", "wxyz")
    return BodyMeasurement(track.position, quaternion_wxyz, track.velocity, track.angular_velocity)


def dolly_from_drawbar(car: BodyTrack, trailer: BodyTrack, hitch_local_m) -> BodyTrack:
    """The dolly's pose and velocity when the mocap tracks only car and trailer.

    The rear frame turns on the turntable about the dolly's origin, so both share the
    origin; the dolly's x axis points along the drawbar, from its origin to the hitch on the
    car (``hitch_local_m``, (3,) [m, car frame]), its z axis is the trailer's made
    perpendicular to that. Its yaw rate is the drawbar's, from the hitch's velocity
    relative to the dolly; its roll and pitch rates are the trailer's.
    """
    arm = rotation_matrix(car.quaternion_xyzw, "xyzw") @ np.asarray(hitch_local_m, dtype=float)
    bar = car.position + arm - trailer.position
    length = float(np.linalg.norm(bar))
    x_axis = bar / length
    z_axis = rotation_matrix(trailer.quaternion_xyzw, "xyzw")[:, 2]
    z_axis = z_axis - (z_axis @ x_axis) * x_axis
    z_axis /= np.linalg.norm(z_axis)
    matrix = np.column_stack([x_axis, np.cross(z_axis, x_axis), z_axis])
    hitch_velocity = car.velocity + np.cross(car.angular_velocity, arm)
    rate = trailer.angular_velocity.copy()
    rate[2] = np.cross(x_axis, hitch_velocity - trailer.velocity)[2] / length
    quaternion = quaternion_from_matrix(matrix, "xyzw")
    return BodyTrack(trailer.time, trailer.position, trailer.velocity, quaternion, rate)


def ugv_measurement(
    car: BodyTrack,
    dolly: BodyTrack,
    trailer: BodyTrack,
    payload: BodyTrack,
    steer: float | None = None,
) -> UgvMeasurement:
    """The twin's input from the tracks and the UGV controller's steering command [rad]
    (None: unknown; the controller's reference lead is unknown: 0)."""
    return UgvMeasurement(
        _measurement(car),
        _measurement(dolly),
        _measurement(trailer),
        _measurement(payload),
        steer,
    )


def ring_centre(payload: BodyTrack, height: float = Payload().ring_centre_height) -> np.ndarray:
    """The point the hook must hit: ``height`` up the payload's z axis [m, world]."""
    return payload.position + height * rotation_matrix(payload.quaternion_xyzw, "xyzw")[:, 2]


@dataclass(frozen=True)
class GraspCriteria:
    """When the mocap shows the payload on the hook (as :mod:`groundstation.twin.grasp_detector`).

    Attributes
    ----------
    lift_m
        Least rise of the payload above its height on the trailer [m] …
    separation_m
        … or least distance from its seat on the trailer [m]: a payload carried off low,
        below the plate's height, is off the trailer too.
    capture_distance_m
        Greatest distance of the ring centre from the hook [m].
    speed_tolerance_m_s
        Greatest velocity difference of payload and drone [m/s].
    hold_s
        How long all three must hold [s].
    """

    lift_m: float = 0.03
    separation_m: float = 0.15
    capture_distance_m: float = 0.1
    speed_tolerance_m_s: float = 0.4
    hold_s: float = 0.15


@dataclass(frozen=True)
class GraspWatch:
    """What :func:`grasp_step` has seen: since when the conditions hold, and the grasp."""

    since: float | None = None
    grasped_at: float | None = None


def grasp_step(
    watch: GraspWatch,
    now: float,
    hook: np.ndarray,
    drone_velocity: np.ndarray,
    payload: BodyTrack,
    payload_rest_height_m: float,
    criteria: GraspCriteria,
    seat: np.ndarray | None = None,
) -> GraspWatch:
    """One frame of the grasp test: off the trailer, with the hook, moving with it, held.

    ``hook`` is the hook's cup [m, world]; ``seat`` where the payload would be if it still
    stood on the trailer, from the trailer's pose now. With a seat, the rise is measured from
    it (on rough terrain the trailer lifts the payload by the terrain's height, up to
    12 cm, which is no grasp); without one, from ``payload_rest_height_m``.
    """
    if watch.grasped_at is not None:
        return watch
    if seat is None:
        lifted = payload.position[2] - payload_rest_height_m >= criteria.lift_m
    else:
        lifted = payload.position[2] - seat[2] >= criteria.lift_m or bool(
            np.linalg.norm(payload.position - seat) >= criteria.separation_m
        )
    near = np.linalg.norm(ring_centre(payload) - hook) <= criteria.capture_distance_m
    along = np.linalg.norm(payload.velocity - drone_velocity) <= criteria.speed_tolerance_m_s
    if not (lifted and near and along):
        return GraspWatch()
    since = now if watch.since is None else watch.since
    if now - since >= criteria.hold_s:
        return GraspWatch(since, since)
    return GraspWatch(since)
