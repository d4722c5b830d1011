"""A Y-up Motive's poses in the station's z-up world, and rigid bodies picked by streaming id.

The conversion is checked against what it must mean (up is up, Motive's x stays, a yaw
about Motive's up is a yaw about z, orientations turn as a change of basis), and where the
poses enter the station: a Y-up frame through ``Station.mocap_in`` lands in the trackers in
the world frame.
"""

import asyncio
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.natnet import MocapFrame, RigidBodyPose
from groundstation import __version__
from groundstation.config.mission_file import default_mission
from groundstation.config.mocap_axes import (
    BodyNames,
    UpAxis,
    body_name,
    frame_to_world,
    pose_to_world,
    pose_to_y_up,
)
from groundstation.geometry import rotation_matrix
from groundstation.mission.logbook import StationLog
from groundstation.mission.options import StationOptions
from groundstation.station import Station, natnet_config

R_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""Motive's Y-up coordinates → the world's: +90° about x (x kept, up onto z)."""

quaternions = st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
    lambda q: np.linalg.norm(q) > 0.1
)
points = st.lists(st.floats(-10.0, 10.0), min_size=3, max_size=3)


def test_up_is_up_and_motives_x_stays():
    up, _ = pose_to_world((0.0, 1.0, 0.0), (0, 0, 0, 1), UpAxis.Y)
    assert up == (0.0, 0.0, 1.0)
    x, _ = pose_to_world((2.0, 0.0, 0.0), (0, 0, 0, 1), UpAxis.Y)
    assert x == (2.0, 0.0, 0.0)
    toward, _ = pose_to_world((0.0, 0.0, 1.0), (0, 0, 0, 1), UpAxis.Y)
    assert toward == (0.0, -1.0, 0.0)  # Motive's z is the world's −y (right-handed both)


def test_a_yaw_about_motives_up_is_a_yaw_about_z():
    half = math.radians(30.0) / 2
    _, quaternion = pose_to_world((0, 0, 0), (0.0, math.sin(half), 0.0, math.cos(half)), UpAxis.Y)
    assert quaternion == pytest.approx((0.0, 0.0, math.sin(half), math.cos(half)))


def test_a_body_created_level_in_motive_is_level_here():
    """Motive gives a new body the world's axes: its local y is up. Here its local z is."""
    _, quaternion = pose_to_world((1.0, 0.3, 2.0), (0.0, 0.0, 0.0, 1.0), UpAxis.Y)
    body_z = rotation_matrix(quaternion, "xyzw")[:, 2]
    assert body_z == pytest.approx([0.0, 0.0, 1.0])


@given(points, quaternions)
def test_orientations_turn_as_a_change_of_basis(position, quaternion):
    q = np.asarray(quaternion) / np.linalg.norm(quaternion)
    world_position, world_q = pose_to_world(position, tuple(q), UpAxis.Y)
    assert world_position == pytest.approx(R_Y_UP @ position)
    expected = R_Y_UP @ rotation_matrix(q, "xyzw") @ R_Y_UP.T
    assert rotation_matrix(world_q, "xyzw") == pytest.approx(expected, abs=1e-9)
    back = pose_to_y_up(world_position, world_q)
    assert back[0] == pytest.approx(position) and back[1] == pytest.approx(q)


@given(points, quaternions)
def test_z_up_poses_pass_unchanged(position, quaternion):
    assert pose_to_world(position, quaternion, UpAxis.Z) == (tuple(position), tuple(quaternion))


def frame(bodies: dict[str, tuple], number: int = 1, t: float = 0.0) -> MocapFrame:
    poses = {
        name: RigidBodyPose(name, i + 1, position, quaternion, 0.0002, True)
        for i, (name, (position, quaternion)) in enumerate(bodies.items())
    }
    return MocapFrame(number, poses, t, t, t + 0.005, 0.005, 0.004)


def test_a_frame_converts_every_body_and_keeps_the_rest():
    raw = frame(
        {"drone": ((1.0, 1.1, -2.0), (0, 0, 0, 1)), "rod": ((1.0, 1.1, -2.0), (0, 0, 0, 1))}
    )
    assert frame_to_world(raw, UpAxis.Z) is raw
    world = frame_to_world(raw, UpAxis.Y)
    assert world.bodies["drone"].position == (1.0, 2.0, 1.1)
    assert world.bodies["drone"].id == 1 and world.bodies["rod"].tracking_valid
    assert (world.frame_number, world.exposure_time) == (raw.frame_number, raw.exposure_time)


def test_bodies_are_picked_by_name_or_streaming_id():
    defined = {"cf1": 1, "hook": 2, "car": 3, "trailer": 4, "payload": 5}
    assert body_name("car", defined) == "car" and body_name(3, defined) == "car"
    assert body_name("ugv", defined) is None and body_name(9, defined) is None
    chosen = BodyNames(drone=1, rod="hook", ugv=3, dolly=9).by_name(defined)
    assert chosen == BodyNames("cf1", "hook", "car", "trailer", "payload", 9)
    assert chosen.required() == ("cf1", "hook", "car", "trailer", "payload", 9)
    assert natnet_config(station_options(bodies=BodyNames(drone=1))).required_bodies[0] == 1


def station_options(**changes) -> StationOptions:
    return StationOptions(
        mission=default_mission(), drone_uri="udp://127.0.0.1:1", log_path="unused.mcap",
        **changes,
    )  # fmt: skip


class OneFrame:
    """A NatNet client that streams one frame, then ends."""

    def __init__(self, frame: MocapFrame) -> None:
        self.frame = frame

    async def frames(self):
        yield self.frame


def test_a_y_up_frame_enters_the_station_in_the_world_frame(tmp_path):
    """The drone 1.1 m up and the payload on the ground, as a Y-up Motive streams them."""
    world = {
        "drone": ((1.0, -0.5, 1.1), (0, 0, 0, 1)),
        "payload": ((-0.8, 0.7, 0.12), (0, 0, 0, 1)),
    }
    streamed = {name: pose_to_y_up(*pose) for name, pose in world.items()}
    options = station_options(up_axis=UpAxis.Y, bodies=BodyNames(drone="cf1"))

    async def scenario():
        log = StationLog.open(tmp_path / "f.mcap", options.log_metadata(__version__))
        try:
            station = Station(options, log)
            station.use_bodies({"cf1": 1, "payload": 5})
            raw = frame({"cf1": streamed["drone"], "payload": streamed["payload"]})
            await station.mocap_in(OneFrame(raw))
            return station.tracks
        finally:
            log.close()

    tracks = asyncio.run(scenario())
    assert tracks["cf1"].position == pytest.approx(world["drone"][0])
    assert tracks["payload"].position == pytest.approx(world["payload"][0])
