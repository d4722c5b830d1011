"""``groundstation mission``: the station against hardware, or against ``sim_bridge`` (--sim).

With ``--sim`` the fake hardware (the MuJoCo world, the fake drone firmware behind a fake
Crazyflie, the fake NatNet server, terrain news) starts as a separate process on loopback
and the station reaches it through the real drivers, exactly as it would reach hardware.
``--sim --mavlink udpout:127.0.0.1:PORT`` puts the firmware behind the fake MAVLink vehicle
on PORT instead (0 or no port: a free one), signed with ``--signing-key FILE`` if given.
``--mocap-dropout START_S:DURATION_S`` (repeatable) loses tracking in that span of the
simulation (the fake NatNet server and the drone's pose stream both stop);
``--radio-blackout START_S:DURATION_S`` (repeatable) silences the radio both ways in that
span from the station's first packet on. The radio's loss starts once the station's link is
up (``--radio-clean-connect`` of ``sim_bridge``).
Each run logs to a new file (:func:`flight_log_path`), the world's log beside it.
This module never imports ``sim_bridge``, it runs it, but for ``--sim --lockstep``, whose
one process holds the fake hardware too (:mod:`groundstation.campaign.lockstep`).
"""

import asyncio
import contextlib
import os
import re
import socket
import subprocess
import sys
import tempfile
from dataclasses import dataclass, replace
from datetime import datetime
from pathlib import Path

from drivers.errors import DriverError
from groundstation.campaign.spans import span_text
from groundstation.config.hardware_options import HardwareChoice, choose_hardware, load_hardware
from groundstation.config.mission_file import Mission
from groundstation.errors import ConfigError, HookgraspError
from groundstation.mission.guidance import GuidanceSettings
from groundstation.mission.options import StationOptions
from groundstation.station import run_mission
from logs import world_log_path

SIM_WORKER_NICENESS = 10
"""With --sim the planner's worker yields the cores to the simulated hardware, which must keep
real time (on hardware the drone and the mocap do not share the station's cores)."""
SIM_START_TIMEOUT_S = 60.0
"""Longest wait for ``sim_bridge`` to say it listens [s]."""
NO_LOG = Path(os.devnull)
"""The log path of a dry run, which keeps no log (:mod:`groundstation.dry_run`)."""


class LogExistsError(HookgraspError, FileExistsError):
    """The log a mission was told to write (or the world log beside it) exists already."""


def flight_log_path(
    log: Path | None,
    mission_name: str,
    directory: Path,
    overwrite: bool = False,
    now: datetime | None = None,
) -> Path:
    """The file a mission logs to; its directory is created.

    ``log`` given: that file, refused with :class:`LogExistsError` if it or the world log
    beside it (:func:`logs.world_log_path`) exists, unless ``overwrite``. Otherwise a new file
    per run in ``directory``, named by the local time and the mission,
    ``2026-12-24T11-30-05_rough_terrain.mcap`` (``_2``, ``_3`` … after the stem if a run of
    the same second has it), so no run replaces another's log.
    """
    if log is not None:
        taken = [path for path in (log, world_log_path(log)) if path.exists()]
        if taken and not overwrite:
            raise LogExistsError(
                f"--log {log}: {taken[0]} exists; give another file, or --overwrite to replace it"
            )
        chosen = log
    else:
        stamp = (now or datetime.now()).strftime("%Y-%m-%dT%H-%M-%S")
        name = re.sub(r"[^A-Za-z0-9_.-]+", "_", mission_name).strip("._") or "mission"
        chosen = directory / f"{stamp}_{name}.mcap"
        suffix = 1
        while chosen.exists() or world_log_path(chosen).exists():
            suffix += 1
            chosen = directory / f"{stamp}_{name}_{suffix}.mcap"
    try:
        chosen.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ConfigError(f"log {chosen}: cannot create its directory: {error}") from error
    return chosen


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


@dataclass
class SimBridge:
    """A running ``sim_bridge`` process: its ports and, once it stopped, how it kept time.

    Unpacks as (drone port, natnet port, news port).
    """

    drone_port: int
    natnet_port: int
    news_port: int
    worst_lag_s: float | None = None
    """How far its world fell behind real time at worst [s]; None until it stopped and said."""
    drone_commands: str | None = None
    """The drone commands its fake firmware received, as it said when it stopped (``none``,
    or e.g. ``arm 1, land 1, takeoff 1``); None until then."""

    def __iter__(self):
        return iter((self.drone_port, self.natnet_port, self.news_port))


WORLD_LAG = re.compile(r"worst lag behind real time ([0-9.]+) s")
"""sim_bridge's last line, see ``sim_bridge.__main__.serve``."""
DRONE_COMMANDS = re.compile(r"drone commands: (.*)$", re.MULTILINE)


@contextlib.contextmanager
def sim_bridge(*arguments: str, link: str = "crazyflie", mavlink_port: int | None = None):
    """``python -m sim_bridge ARGUMENTS`` on free loopback ports, as a process.

    ``link`` is ``crazyflie`` or ``mavlink`` (then on ``mavlink_port``, a free one if None
    or 0). Yields a :class:`SimBridge`; the process is ended on exit, and its world's worst
    lag behind real time and the drone commands it received are read from its last line.
    """
    if link not in ("crazyflie", "mavlink"):
        raise HookgraspError(f"sim_bridge: unknown link {link!r}")
    ports = free_udp_ports(4)
    if link == "mavlink" and mavlink_port:
        ports[3] = mavlink_port
    drone = ports[3] if link == "mavlink" else ports[0]
    command = [
        sys.executable, "-m", "sim_bridge", "--port", str(ports[0]),
        "--natnet-port", str(ports[1]), "--news-port", str(ports[2]),
        "--link", link, "--mavlink-port", str(ports[3]),
        "--log-level", "WARNING", *arguments,
    ]  # fmt: skip
    process = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
    bridge = SimBridge(drone, ports[1], ports[2])
    try:
        line = process.stdout.readline()
        if not line.startswith("sim_bridge:"):
            raise HookgraspError(f"sim_bridge did not start (it said {line.strip()!r})")
        print(line.strip(), file=sys.stderr)
        yield bridge
    finally:
        process.terminate()
        try:
            said, _ = process.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            said, _ = process.communicate()
        lag = WORLD_LAG.search(said or "")
        bridge.worst_lag_s = float(lag.group(1)) if lag else None
        commands = DRONE_COMMANDS.search(said or "")
        bridge.drone_commands = commands.group(1).strip() if commands else None


def mavlink_port(url: str) -> int:
    """The port of a MAVLink URL (``udpout:host:port`` or ``udpout://host:port``); 0 if none."""
    match = re.fullmatch(r"(?:udpout|udpin|udp|tcp):(?://)?[^:/]*(?::(\d{1,5}))?", url)
    if match is None:
        raise HookgraspError(f"--mavlink {url!r}: expected udpout:HOST:PORT")
    return int(match[1] or 0)


def sim_link(link: str, port: int, signing_key=None) -> tuple[str, dict]:
    """The URI and link options that reach ``sim_bridge``'s fake drone on ``port``."""
    if link == "mavlink":
        options = {"upload_rate": 250.0}
        if signing_key is not None:
            options["signing_key"] = signing_key
        return f"udpout://127.0.0.1:{port}", options
    return f"udp://127.0.0.1:{port}", {}


def _dropouts(args) -> list[str]:
    """The ``--mocap-dropout`` spans as ``START_S:DURATION_S`` texts."""
    return [
        dropout if isinstance(dropout, str) else f"{dropout[0]}:{dropout[1]}"
        for dropout in getattr(args, "mocap_dropout", None) or ()
    ]


def _blackouts(args) -> tuple[tuple[float, float], ...]:
    """The ``--radio-blackout`` spans, (start, duration) [s]."""
    return tuple(getattr(args, "radio_blackout", None) or ())


def sim_arguments(args) -> list[str]:
    """The ``sim_bridge`` options the ``mission --sim`` command line asks for."""
    extra = ["--radio-clean-connect"]
    for text in _dropouts(args):
        extra += ["--mocap-dropout", text]
    for span in _blackouts(args):
        extra += ["--radio-blackout", span_text(span)]
    key = getattr(args, "signing_key", None)
    if key is not None:
        extra += ["--signing-key", str(key)]
    return extra


def dropout_seconds(args) -> float:
    """Total length of the ``--mocap-dropout`` spans [s] (for the station's record)."""
    total = 0.0
    for text in _dropouts(args):
        try:
            total += float(text.partition(":")[2])
        except ValueError:
            raise HookgraspError(f"--mocap-dropout {text!r}: expected START_S:DURATION_S") from None
    return total


def mission_options(args, mission: Mission, mission_file: Path | None) -> StationOptions:
    """The station's options on hardware: the profile of ``--hardware`` and the flags over it
    (:func:`groundstation.config.hardware_options.choose_hardware`)."""
    return hardware_options(args, mission, choose_hardware(args, load_hardware(args)))


def hardware_options(args, mission: Mission, choice: HardwareChoice) -> StationOptions:
    """The station's options for ``mission`` flown on the hardware of ``choice``."""
    natnet = choice.natnet
    return StationOptions(
        mission=mission,
        drone_uri=choice.drone_uri,
        log_path=args.log or NO_LOG,
        natnet_server=natnet.server,
        natnet_command_port=natnet.command_port,
        natnet_data_port=natnet.data_port,
        natnet_local_address=natnet.local,
        natnet_multicast=natnet.multicast,
        natnet_multicast_group=natnet.multicast_group,
        up_axis=natnet.up_axis,
        bodies=choice.bodies,
        news_address=choice.news,
        radio_loss=args.radio_loss,
        radio_latency_s=args.radio_latency,
        rerun=args.rerun,
        status=_status_line,
        link_options=choice.link_options,
        guidance=GuidanceSettings(window_s=args.guidance_window),
    )


def _status_line(line: str) -> None:
    print(f"\r{line[:118]:118s}", end="", file=sys.stderr, flush=True)


def fly(args, mission: Mission, mission_file: Path | None, dry_run: bool = False):
    """Run one mission and return its summary; with ``dry_run`` its dry run instead
    (:func:`groundstation.dry_run.dry_run`), returning the :class:`DryRunReport`. Errors of
    links and setup become HookgraspError."""
    lockstep_only = {"--mocap-rate": 120.0, "--truth-inertia-scale": 1.0,
                     "--truth-friction-scale": 1.0, "--truth-ugv-speed-scale": 1.0,
                     "--charge": "model"}  # fmt: skip
    for flag, default in lockstep_only.items():
        if getattr(args, flag[2:].replace("-", "_"), default) != default and not args.lockstep:
            raise HookgraspError(f"{flag} needs --sim --lockstep")
    if args.sim and getattr(args, "news", None) is not None:
        raise HookgraspError("--news is for hardware; --sim subscribes to its own sim_bridge's")
    if args.sim and getattr(args, "hardware", None) is not None:
        raise HookgraspError(
            "--hardware describes real hardware and --sim starts its own; for a profile "
            "against the fakes run python -m sim_bridge apart (docs/hardware.md)"
        )
    run = run_mission
    if dry_run:
        from groundstation.dry_run import dry_run as run

        if args.lockstep:
            raise HookgraspError("--dry-run checks hardware (or --sim's sim_bridge), not lockstep")
    try:
        if not args.sim:
            choice = choose_hardware(args, load_hardware(args))
            print(f"hardware: {choice.summary}", file=sys.stderr)
            return asyncio.run(run(hardware_options(args, mission, choice)))
        if args.lockstep:
            return fly_lockstep(args, mission)
        with tempfile.TemporaryDirectory() as scratch:
            if mission_file is None:  # the embedded default: hand sim_bridge the same file
                mission_file = Path(scratch) / "mission.toml"
                from groundstation.config.mission_file import mission_to_toml

                mission_file.write_text(mission_to_toml(mission))
            link = "mavlink" if args.mavlink else "crazyflie"
            world_log = [] if args.log is None else ["--world-log", str(world_log_path(args.log))]
            with sim_bridge(
                "--mission", str(mission_file), "--natnet-rate", "120",
                "--radio-loss", str(args.radio_loss), "--radio-latency", str(args.radio_latency),
                "--radio-bit-errors", str(args.radio_bit_errors),
                "--seed", str(args.seed), "--radio-seed", str(args.seed),
                *world_log, *sim_arguments(args),
                link=link,
                mavlink_port=mavlink_port(args.mavlink) if args.mavlink else None,
            ) as ports:  # fmt: skip
                drone, natnet, news = ports
                uri, link_options = sim_link(link, drone, getattr(args, "signing_key", None))
                options = StationOptions(
                    mission=mission,
                    drone_uri=uri,
                    log_path=args.log or NO_LOG,
                    natnet_command_port=natnet,
                    news_address=("127.0.0.1", news),
                    radio_loss=args.radio_loss,
                    radio_latency_s=args.radio_latency,
                    radio_blackout_s=sum(duration for _, duration in _blackouts(args)),
                    mocap_dropout_s=dropout_seconds(args),
                    seed=args.seed,
                    worker_niceness=SIM_WORKER_NICENESS,
                    rerun=args.rerun,
                    status=_status_line,
                    guidance=GuidanceSettings(window_s=args.guidance_window),
                )
                options = replace(options, link_options=link_options)
                summary = asyncio.run(run(options))
            return summary if dry_run else replace(summary, sim_world_lag_s=ports.worst_lag_s)
    except DriverError as error:
        raise HookgraspError(f"link: {error}") from error


def fly_lockstep(args, mission: Mission):
    """``mission --sim --lockstep``: the run of :mod:`groundstation.campaign.lockstep`."""
    from groundstation.campaign.lockstep import LockstepRun, run_lockstep

    if args.mavlink or getattr(args, "signing_key", None) or args.rerun:
        raise HookgraspError("--lockstep flies the Crazyflie link without a viewer: "
                             "leave out --mavlink, --signing-key and --rerun")  # fmt: skip
    dropout_seconds(args)  # refuses a malformed span
    dropouts = tuple(tuple(float(v) for v in text.split(":")) for text in _dropouts(args))
    run = LockstepRun(
        seed=args.seed,
        radio_loss=args.radio_loss,
        radio_latency_s=args.radio_latency,
        radio_bit_errors=args.radio_bit_errors,
        mocap_dropouts=dropouts,
        radio_blackouts=_blackouts(args),
        natnet_rate_hz=args.mocap_rate,
        inertia_scale=args.truth_inertia_scale,
        friction_scale=args.truth_friction_scale,
        ugv_speed_scale=args.truth_ugv_speed_scale,
        guidance_window_s=args.guidance_window,
        charge=args.charge,
    )
    return run_lockstep(mission, args.log, run)
