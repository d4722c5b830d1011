"""``python -m sim_bridge``: the whole fake hardware in one asyncio process.

The mission is the positional argument (a mission file or a shipped mission's name; the default
mission when left out). Its MuJoCo world (UGV with trailer and payload, terrain, the drone with
its hook) runs in real time × ``--speed`` under :class:`~sim_bridge.world_runner.WorldRunner`;
the drone flies on :class:`~sim_bridge.firmware.DroneFirmware` behind a fake Crazyflie that
unmodified cflib reaches at ``udp://127.0.0.1:PORT`` through the radio model; a fake NatNet
server streams the world's rigid bodies (``drone``, ``rod``, ``ugv``, ``trailer``,
``payload``); terrain news (:mod:`sim_bridge.terrain_news`) announces each terrain part as the
world reveals it (from the drone's take-off on, at the mission's least interval).

The drone stands at the mission's start pose, motors off, until the station takes off; the
station streams the drone's and the rod's poses back (as it would from a real mocap), and
the firmware's failsafes watch that stream and the radio link.

``--link mavlink`` puts the firmware behind the fake MAVLink vehicle instead
(:mod:`sim_bridge.fake_mavlink`, ``udpout://HOST:MAVLINK_PORT`` for the station), through the
same radio model (one MAVLink frame per packet, up to 280 bytes), with MAVLink 2 signing if
``--signing-key FILE`` is given. ``--radio-clean-connect`` holds the radio's loss back until the
station's link is up.

``--natnet-up-axis y`` streams the poses as a Y-up Motive does, and ``--natnet-names
drone=cf1,ugv=car`` renames rigid bodies (ids stay 1 … 5 in the order drone, rod, ugv,
trailer, payload), so a station's hardware profile can be tried against the fakes.

``--mocap-dropout START_S:DURATION_S`` (repeatable) is tracking lost, as on real hardware: the
fake NatNet server sends no frame exposed in [START_S, START_S + DURATION_S) [s since the
servers started], and the external poses that reach the drone in that span are dropped at
the radio end too (counted as ``pose_dropout``), so the firmware's pose stream stops whatever
the station does.

Clock: the firmware's clock is the world's time shifted onto the fake's drone clock at
start. At ``--speed 1`` the two agree (to the stepping granularity, ≈ 2–20 ms); at other
speeds radio and mocap stay on the wall clock, so use them only for runs without a station.

One line on standard output says where everything listens; SIGINT or SIGTERM shut down
cleanly (sockets closed, exit status 0), after a last line with the world's worst lag behind
real time and the drone commands the firmware received (``drone commands: none`` when
nothing was armed, taken off, landed or stopped).
"""

import argparse
import asyncio
import logging
import signal
import sys
import time
from pathlib import Path

from groundstation.cli.parser import LEVELS, MISSION_HELP, HelpFormatter
from groundstation.config.mission_file import DEFAULT_MISSION, load_mission, mission_source
from sim_bridge.hardware import fake_hardware
from sim_bridge.mocap_dropout import parse_dropout
from sim_bridge.radio import add_radio_arguments
from sim_bridge.world_log import write_world_log
from sim_bridge.world_runner import RIGID_BODIES


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``python -m sim_bridge``."""
    parser = argparse.ArgumentParser(
        prog="python -m sim_bridge", description=__doc__.split("\n")[0],
        formatter_class=HelpFormatter,
    )  # fmt: skip
    parser.add_argument("mission", nargs="?", default=DEFAULT_MISSION, help=MISSION_HELP)
    parser.add_argument("--host", default="127.0.0.1", help="address of every server")
    parser.add_argument(
        "--link",
        choices=("crazyflie", "mavlink"),
        default="crazyflie",
        help="which radio end the firmware sits behind (default: crazyflie)",
    )
    parser.add_argument("--port", type=int, default=19850, help="fake Crazyflie UDP port")
    parser.add_argument(
        "--mavlink-port", type=int, default=14550, help="fake MAVLink vehicle UDP port"
    )
    parser.add_argument(
        "--signing-key", metavar="FILE", help="MAVLink 2 signing key file (--link mavlink)"
    )
    parser.add_argument(
        "--mavlink-telemetry-rate", type=float, default=20.0, help="MAVLink telemetry [Hz]"
    )
    parser.add_argument(
        "--mocap-dropout",
        metavar="START_S:DURATION_S",
        type=parse_dropout,
        action="append",
        default=[],
        help="tracking lost in [START_S, START_S + DURATION_S) (repeatable; default: none, "
        "tracking is never lost)",
    )
    parser.add_argument("--natnet-port", type=int, default=1510, help="NatNet command port")
    parser.add_argument("--natnet-rate", type=float, default=240.0, help="mocap rate [Hz]")
    parser.add_argument(
        "--natnet-up-axis", choices=("z", "y"), default="z",
        help="stream the world's poses Y up, as Motive does by default (default: z)",
    )  # fmt: skip
    parser.add_argument(
        "--natnet-names", type=parse_names, default={}, metavar="ROLE=NAME,…",
        help="stream these rigid bodies under other names, e.g. drone=cf1,ugv=car (default: "
        f"none, each under its role's name: {', '.join(RIGID_BODIES)})",
    )  # fmt: skip
    parser.add_argument("--news-port", type=int, default=19870, help="terrain news UDP port")
    parser.add_argument("--speed", type=float, default=1.0, help="world time per wall time")
    parser.add_argument("--timestep", type=float, default=0.002, help="physics step [s]")
    parser.add_argument("--seed", type=int, default=0, help="seed of the IMU noise")
    output = parser.add_mutually_exclusive_group()
    output.add_argument(
        "-v", "--verbose", dest="log_level", action="store_const", const="DEBUG",
        default="INFO", help="debug output",
    )  # fmt: skip
    output.add_argument(
        "-q", "--quiet", dest="log_level", action="store_const", const="WARNING",
        default="INFO", help="warnings and errors only",
    )  # fmt: skip
    output.add_argument(
        "--log-level", type=str.upper, choices=LEVELS, default="INFO", metavar="LEVEL",
        help=f"one of {', '.join(LEVELS)}",
    )  # fmt: skip
    parser.add_argument(
        "--world-log",
        type=Path,
        metavar="FILE",
        help="write the world's contact episodes to this MCAP file when it stops",
    )
    add_radio_arguments(parser)
    return parser


def parse_arguments(argv: list[str] | None = None) -> argparse.Namespace:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.speed > 0:
        parser.error("--speed must be > 0")
    if args.timestep not in (0.001, 0.002):
        parser.error("--timestep must be 0.001 or 0.002 s (it must divide the 2 ms period)")
    if args.signing_key is not None and args.link != "mavlink":
        parser.error("--signing-key needs --link mavlink")
    return args


def mission_of(name: str):
    return load_mission(mission_source(name))


async def serve(args: argparse.Namespace) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    async with fake_hardware(args, mission_of(args.mission)) as hardware:
        natnet_host, natnet_port = hardware.natnet.command_address
        news_host, news_port = hardware.news.address
        print(
            f"sim_bridge: mission {hardware.mission.name}; {args.link} {hardware.fake.uri}; "
            f"natnet {natnet_host}:{natnet_port}; terrain news {news_host}:{news_port}",
            flush=True,
        )
        runner = hardware.runner
        world_to_wall = time.time() - runner.time / args.speed
        world = loop.create_task(runner.run(args.speed, stop))
        stopped = loop.create_task(stop.wait())
        await asyncio.wait({world, stopped}, return_when=asyncio.FIRST_COMPLETED)
        stop.set()
        try:
            await world  # re-raises a failure of the world
        finally:
            stopped.cancel()
            if args.world_log is not None:
                episodes = runner.contacts.episodes
                write_world_log(args.world_log, episodes, lambda t: world_to_wall + t / args.speed)
    # the launcher reads this line: a world that fell behind real time is reported to the user
    commands = drone_commands(hardware.fake.counters)
    print(
        f"sim_bridge: stopped at world time {runner.time:.3f} s; "
        f"worst lag behind real time {runner.worst_lag_s:.3f} s; drone commands: {commands}",
        flush=True,
    )


def drone_commands(counters) -> str:
    """The drone commands a fake received, ``arm 1, takeoff 1`` (``none`` for none)."""
    kinds = sorted(key for key in counters if key.startswith("command "))
    said = [f"{key.removeprefix('command ')} {counters[key]}" for key in kinds]
    return ", ".join(said) or "none"


def parse_names(text: str) -> dict[str, str]:
    """``drone=cf1,ugv=car`` as {role: name}; roles are the world's rigid bodies."""
    names = {}
    for item in filter(None, text.split(",")):
        role, separator, name = item.partition("=")
        if not separator or role not in RIGID_BODIES or not name:
            raise argparse.ArgumentTypeError(
                f"{item!r}: expected ROLE=NAME with ROLE one of {', '.join(RIGID_BODIES)}"
            )
        names[role] = name
    streamed = [names.get(role, role) for role in RIGID_BODIES]
    if len(set(streamed)) < len(streamed):
        raise argparse.ArgumentTypeError(f"{text!r}: two bodies would share a name")
    return names


def main(argv: list[str] | None = None) -> int:
    args = parse_arguments(argv)
    logging.basicConfig(level=args.log_level, stream=sys.stderr)
    asyncio.run(serve(args))
    return 0


if __name__ == "__main__":
    sys.exit(main())
