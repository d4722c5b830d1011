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
Each run logs to a new file (:func:`flight_log_path`), the world's log and the flight's figure
beside it.
This module never imports ``sim_bridge``, it runs it (:mod:`groundstation.sim_process`), but
for ``--sim --lockstep``, whose one process holds the fake hardware too
(:mod:`groundstation.campaign.lockstep`).
"""

import asyncio
import os
import re
import sys
import tempfile
from dataclasses import replace
from datetime import datetime
from pathlib import Path

from drivers.errors import DriverError
from groundstation.campaign.spans import span_text
from groundstation.config.hardware_options import HardwareChoice, choose_hardware, load_hardware
from groundstation.config.mission_file import Mission
from groundstation.errors import ConfigError, HookgraspError
from groundstation.mission.guidance import GuidanceSettings
from groundstation.mission.options import StationOptions
from groundstation.sim_process import mavlink_port, sim_bridge, sim_link
from groundstation.station import run_mission
from logs import world_log_path

NO_LOG = Path(os.devnull)
"""The log path of a dry run, which keeps no log (:mod:`groundstation.cli.dry_run`)."""


class LogExistsError(HookgraspError, FileExistsError):
    """The log a mission was told to write, or a file beside it (:func:`flight_files`), exists
    already."""


def flight_files(log: Path) -> tuple[Path, Path, Path]:
    """The files a mission run writes: its log, the world log beside it
    (:func:`logs.world_log_path`) and the flight's figure, the log's path with ``.png``
    (:func:`groundstation.flight_figure.render_flight_figure`)."""
    return log, world_log_path(log), log.with_suffix(".png")


def flight_log_path(
    log: Path | None,
    mission_name: str,
    directory: Path,
    overwrite: bool = False,
    now: datetime | None = None,
) -> Path:
    """The file a mission logs to; its directory is created.

    ``log`` given: that file, refused with :class:`LogExistsError` if it or a file beside it
    (:func:`flight_files`) exists, unless ``overwrite``. Otherwise a new file per run in
    ``directory``, named by the local time and the mission,
    ``2026-12-24T11-30-05_rough_terrain.mcap`` (``_2``, ``_3`` … after the stem if a run of
    the same second has it or a file beside it), so no run replaces another's files.
    """
    if log is not None:
        taken = [path for path in flight_files(log) if path.exists()]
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
        while any(path.exists() for path in flight_files(chosen)):
            suffix += 1
            chosen = directory / f"{stamp}_{name}_{suffix}.mcap"
    try:
        chosen.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ConfigError(f"log {chosen}: cannot create its directory: {error}") from error
    return chosen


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


def _dropout_spans(args) -> tuple[tuple[float, float], ...]:
    """The ``--mocap-dropout`` spans, (start, duration) [s]."""
    spans = []
    for text in _dropouts(args):
        start, _, duration = text.partition(":")
        try:
            spans.append((float(start), float(duration)))
        except ValueError:
            raise HookgraspError(f"--mocap-dropout {text!r}: expected START_S:DURATION_S") from None
    return tuple(spans)


def dropout_seconds(args) -> float:
    """Total length of the ``--mocap-dropout`` spans [s] (for the station's record)."""
    return sum(duration for _, duration in _dropout_spans(args))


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
        natnet_stream_port=natnet.stream_port,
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
    (:func:`groundstation.cli.dry_run.dry_run`), returning the :class:`DryRunReport`. Errors of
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
        from groundstation.cli.dry_run import dry_run as run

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
                str(mission_file), "--natnet-rate", "120",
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
    dropouts = _dropout_spans(args)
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
