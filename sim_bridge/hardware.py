"""The whole fake hardware of one mission, set up and torn down as one async context.

:func:`fake_hardware` builds what ``python -m sim_bridge`` runs (module docstring of
:mod:`sim_bridge.__main__`): the mission's world with the drone under its firmware, the
radio end (fake Crazyflie or fake MAVLink vehicle) behind the radio model, the fake NatNet
server and the terrain news. It does not step the world: the caller runs
``hardware.runner.run(speed, stop)`` on its loop, in real time for ``sim_bridge``, on the
simulated clock for the lockstep mission (:mod:`groundstation.campaign.lockstep`).
Every clock here is the running loop's.
"""

import argparse
import asyncio
import contextlib
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass

from groundstation.config.mission_file import Mission
from groundstation.config.mission_schema import TerrainKind
from groundstation.config.mocap_axes import pose_to_y_up
from groundstation.model.params import AerialManipulator
from groundstation.twin.world import TerrainRevealer
from sim_bridge.fake_crazyflie import FakeCrazyflie
from sim_bridge.fake_mavlink import FakeMavlinkVehicle
from sim_bridge.firmware import DroneFirmware, FirmwareConfig
from sim_bridge.mocap_dropout import PoseDropout
from sim_bridge.natnet_server import FakeNatNetConfig, FakeNatNetServer, PoseSource
from sim_bridge.radio import MAVLINK_PACKET_SIZE, radio_from_arguments
from sim_bridge.terrain_news import TerrainNewsServer
from sim_bridge.world_runner import RIGID_BODIES, ImuNoise, WorldRunner, scenario_with_drone


@dataclass
class FakeHardware:
    """The running parts (:func:`fake_hardware`)."""

    mission: Mission
    runner: WorldRunner
    fake: FakeCrazyflie | FakeMavlinkVehicle
    natnet: FakeNatNetServer
    news: TerrainNewsServer


def motive_poses(poses: PoseSource, names: dict[str, str], up_axis: str) -> PoseSource:
    """The world's ``poses`` as a lab's Motive streams them: the bodies renamed by ``names``
    (role → name) and, with ``up_axis`` ``"y"``, in Motive's Y-up frame
    (:func:`groundstation.config.mocap_axes.pose_to_y_up`)."""
    if not names and up_axis == "z":
        return poses

    def streamed(t: float) -> dict:
        out = {}
        for role, (position, quaternion) in poses(t).items():
            pose = pose_to_y_up(position, quaternion) if up_axis == "y" else (position, quaternion)
            out[names.get(role, role)] = pose
        return out

    return streamed


@contextlib.asynccontextmanager
async def fake_hardware(
    args: argparse.Namespace,
    mission: Mission,
    *,
    truth: AerialManipulator | None = None,
    wall_clock: Callable[[], float] = time.time,
) -> AsyncIterator[FakeHardware]:
    """Start the fake hardware of ``mission`` with ``sim_bridge``'s options ``args``.

    Parameters
    ----------
    args
        As parsed by :func:`sim_bridge.__main__.parse_arguments`.
    mission
        The mission to simulate.
    truth
        The world's drone and rod parameters (nominal if None; model mismatch otherwise).
    wall_clock
        Wall-clock time [s since the Unix epoch] in the NatNet frames.
    """
    loop = asyncio.get_running_loop()
    scenario = scenario_with_drone(mission, args.timestep, truth)
    rod = scenario.world.config.hook.length
    arena = mission.arena
    firmware = DroneFirmware(
        config=FirmwareConfig(
            geofence_min=arena.min_m, geofence_max=(*arena.max_m[:2], arena.max_m[2] + rod)
        )
    )
    revealer = None
    if mission.terrain.kind is not TerrainKind.FLAT:
        revealer = TerrainRevealer(interval=mission.terrain.min_reveal_interval_s)
    size = MAVLINK_PACKET_SIZE if args.link == "mavlink" else None
    radio = radio_from_arguments(args) if size is None else radio_from_arguments(args, size)
    dropouts = tuple(args.mocap_dropout)
    async with contextlib.AsyncExitStack() as stack:
        if args.link == "mavlink":
            fake = FakeMavlinkVehicle(
                firmware,
                host=args.host,
                port=args.mavlink_port,
                signing_key=args.signing_key,
                telemetry_rate=args.mavlink_telemetry_rate,
                radio=radio,
            )
        else:
            fake = FakeCrazyflie(firmware, radio, host=args.host, port=args.port)
        await stack.enter_async_context(fake)
        if dropouts:
            fake.firmware = PoseDropout(firmware, dropouts, fake.drone_time, fake.counters)
        firmware.link_time = lambda: fake.last_packet
        runner = WorldRunner(
            scenario,
            firmware,
            imu=ImuNoise(),
            revealer=revealer,
            clock_offset=fake.drone_time() - scenario.world.time,
            seed=args.seed,
        )
        names = getattr(args, "natnet_names", None) or {}
        natnet = await stack.enter_async_context(
            FakeNatNetServer(
                FakeNatNetConfig(
                    bodies=tuple(names.get(role, role) for role in RIGID_BODIES),
                    rate=args.natnet_rate,
                    address=args.host,
                    command_port=args.natnet_port,
                    dropouts=dropouts,
                ),
                motive_poses(runner.poses, names, getattr(args, "natnet_up_axis", "z")),
                clock=loop.time,
                wall_clock=wall_clock,
            )
        )
        news = await stack.enter_async_context(
            TerrainNewsServer(
                scenario.terrain, host=args.host, port=args.news_port, clock=loop.time
            )
        )
        runner.reveal_listeners.append(news.reveal)
        yield FakeHardware(mission, runner, fake, natnet, news)
