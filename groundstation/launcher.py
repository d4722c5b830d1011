"""``groundstation mission``: the station against hardware, or against ``sim_bridge`` (--sim).

With ``--sim`` the fake hardware (the MuJoCo world, the fake drone firmware behind a fake
Crazyflie, the fake NatNet server, terrain news) starts as a separate process on loopback
and the station reaches it through the real drivers, exactly as it would reach hardware.
This module never imports ``sim_bridge``; it runs it.
"""

import asyncio
import contextlib
import socket
import subprocess
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

from drivers.errors import DriverError
from groundstation.errors import HookgraspError
from groundstation.mission.report import StationOptions
from groundstation.mission_file import Mission
from groundstation.station import run_mission

SIM_START_TIMEOUT_S = 60.0
"""Longest wait for ``sim_bridge`` to say it listens [s]."""


def free_udp_ports(count: int) -> list[int]:
    """``count`` UDP ports on loopback that are free now."""
    sockets = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(count)]
    try:
        for s in sockets:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in sockets]
    finally:
        for s in sockets:
            s.close()


@contextlib.contextmanager
def sim_bridge(*arguments: str):
    """``python -m sim_bridge ARGUMENTS`` on free loopback ports, as a process.

    Yields (crazyflie port, natnet port, news port); the process is ended on exit.
    """
    ports = free_udp_ports(3)
    command = [
        sys.executable, "-m", "sim_bridge", "--port", str(ports[0]),
        "--natnet-port", str(ports[1]), "--news-port", str(ports[2]),
        "--log-level", "WARNING", *arguments,
    ]  # fmt: skip
    process = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
    try:
        line = process.stdout.readline()
        if not line.startswith("sim_bridge:"):
            raise HookgraspError(f"sim_bridge did not start (it said {line.strip()!r})")
        print(line.strip(), file=sys.stderr)
        yield ports
    finally:
        process.terminate()
        try:
            process.wait(10)
        except subprocess.TimeoutExpired:
            process.kill()


def mission_options(args, mission: Mission, mission_file: Path | None) -> StationOptions:
    """The station's options from the command line (hardware: --crazyflie/--mavlink/--natnet)."""
    uri = args.crazyflie or args.mavlink
    if uri is None:
        raise HookgraspError("give --sim, or a drone with --crazyflie URI or --mavlink URL")
    if args.mavlink and "://" not in uri:
        uri = uri.replace(":", "://", 1)  # pymavlink's udpout:host:port spelling
    return StationOptions(
        mission=mission,
        drone_uri=uri,
        log_path=args.log,
        natnet_server=args.natnet or "127.0.0.1",
        radio_loss=args.radio_loss,
        radio_latency_s=args.radio_latency,
        rerun=args.rerun,
        status=_status_line,
    )


def _status_line(line: str) -> None:
    print(f"\r{line[:118]:118s}", end="", file=sys.stderr, flush=True)


def fly(args, mission: Mission, mission_file: Path | None):
    """Run one mission; return its summary. Errors of links and setup become HookgraspError."""
    try:
        if not args.sim:
            return asyncio.run(run_mission(mission_options(args, mission, mission_file)))
        with tempfile.TemporaryDirectory() as scratch:
            if mission_file is None:  # the embedded default: hand sim_bridge the same file
                mission_file = Path(scratch) / "mission.toml"
                from groundstation.mission_file import mission_to_toml

                mission_file.write_text(mission_to_toml(mission))
            with sim_bridge(
                "--mission", str(mission_file), "--natnet-rate", "120",
                "--radio-loss", str(args.radio_loss), "--radio-latency", str(args.radio_latency),
            ) as ports:  # fmt: skip
                crazyflie, natnet, news = ports
                options = StationOptions(
                    mission=mission,
                    drone_uri=f"udp://127.0.0.1:{crazyflie}",
                    log_path=args.log,
                    natnet_command_port=natnet,
                    news_address=("127.0.0.1", news),
                    radio_loss=args.radio_loss,
                    radio_latency_s=args.radio_latency,
                    rerun=args.rerun,
                    status=_status_line,
                )
                options = replace(options, link_options={"upload_rate": 450.0})
                return asyncio.run(run_mission(options))
    except DriverError as error:
        raise HookgraspError(f"link: {error}") from error
