"""The mocap poses a Crazyflie takes over CRTP: the drone's external pose and the rod's pose.

Both carry the position x, y, z [m] and the orientation quaternion x, y, z, w (body to world)
of one rigid body in the world frame (z up), as little-endian float32:

=============  ===============================  ==========================  ========
packet         CRTP port, channel               payload                     size
=============  ===============================  ==========================  ========
external pose  LOCALIZATION (6), generic (1)    type 8 (``EXT_POSE``),      29 bytes
                                                then the 7 float32
rod pose       APP (1), 1                       the 7 float32               28 bytes
=============  ===============================  ==========================  ========

The external pose is the packet of cflib's ``extpos.send_extpose``; the rod pose is the
AIMotionLab firmware's load pose (lab §11). The station's link
(:mod:`drivers.crazyflie.app_link`) encodes them and the fake drone
(:mod:`sim_bridge.fake_crazyflie`) decodes them. An encoder refuses what a decoder refuses:
a number that is NaN or infinite or that float32 cannot hold; a decoder also refuses a
payload of another size or, for the external pose, another type byte. Both raise
:class:`~drivers.errors.ProtocolError`.
"""

import math
import struct

import numpy as np

from drivers.errors import ProtocolError

EXTERNAL_POSE_CHANNEL = 1
"""Channel of the LOCALIZATION port that carries the external pose (the generic channel)."""
EXTERNAL_POSE_TYPE = 8
"""First byte of an external-pose payload (``EXT_POSE`` among the generic packet types)."""
ROD_POSE_PORT = 1
"""CRTP port of the rod pose (APP, an AIMotionLab firmware port)."""
ROD_POSE_CHANNEL = 1
"""Channel of :data:`ROD_POSE_PORT` that carries the rod pose."""

_EXTERNAL_POSE = struct.Struct("<B7f")
_ROD_POSE = struct.Struct("<7f")
EXTERNAL_POSE_SIZE = _EXTERNAL_POSE.size
"""Bytes of an external-pose payload: 29."""
ROD_POSE_SIZE = _ROD_POSE.size
"""Bytes of a rod-pose payload: 28."""


def _pose_values(what: str, position, quaternion) -> list[float]:
    """The 7 numbers of a pose, or :class:`ProtocolError` if a pose packet cannot carry them."""
    position = np.asarray(position, dtype=float)
    quaternion = np.asarray(quaternion, dtype=float)
    if position.shape != (3,) or quaternion.shape != (4,):
        raise ProtocolError(
            f"{what}: expected position (3,) and quaternion (4,), got {position.shape} and "
            f"{quaternion.shape}"
        )
    values = position.tolist() + quaternion.tolist()
    if not all(math.isfinite(v) for v in values):
        raise ProtocolError(f"{what}: non-finite number in {values}")
    return values


def _pack(what: str, layout: struct.Struct, *fields) -> bytes:
    try:
        return layout.pack(*fields)
    except (struct.error, OverflowError) as error:  # a number beyond float32's range
        raise ProtocolError(f"{what}: {error}") from None


def _unpack(what: str, layout: struct.Struct, data: bytes) -> tuple:
    if len(data) != layout.size:
        raise ProtocolError(f"{what}: {len(data)} bytes, expected {layout.size}")
    fields = layout.unpack(data)
    if not all(math.isfinite(v) for v in fields if isinstance(v, float)):
        raise ProtocolError(f"{what}: non-finite number in {fields}")
    return fields


def _position_and_quaternion(what: str, values) -> tuple[np.ndarray, np.ndarray]:
    array = np.array(values, dtype=float)
    if not array[3:] @ array[3:] > 1e-12:
        raise ProtocolError(f"{what}: the quaternion has no length, no orientation")
    return array[:3], array[3:]


def encode_external_pose(position, quaternion) -> bytes:
    """The external-pose payload of the drone's position (3,) [m] and quaternion x, y, z, w."""
    values = _pose_values("external pose", position, quaternion)
    return _pack("external pose", _EXTERNAL_POSE, EXTERNAL_POSE_TYPE, *values)


def decode_external_pose(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,) [m], quaternion x, y, z, w (4,)) of an external-pose payload."""
    kind, *values = _unpack("external pose", _EXTERNAL_POSE, data)
    if kind != EXTERNAL_POSE_TYPE:
        raise ProtocolError(f"external pose: type {kind}, expected {EXTERNAL_POSE_TYPE}")
    return _position_and_quaternion("external pose", values)


def encode_rod_pose(position, quaternion) -> bytes:
    """The rod-pose payload of the rod's position (3,) [m] and quaternion x, y, z, w."""
    return _pack("rod pose", _ROD_POSE, *_pose_values("rod pose", position, quaternion))


def decode_rod_pose(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,) [m], quaternion x, y, z, w (4,)) of a rod-pose payload."""
    return _position_and_quaternion("rod pose", _unpack("rod pose", _ROD_POSE, data))
