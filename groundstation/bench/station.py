"""``groundstation bench station``: mocap frame in → drone and rod poses out, in the station.

``python -m sim_bridge`` runs as a process (the drone standing at its start pose) and streams
NatNet at the asked rate; the station's own NatNet client and Crazyflie link connect to it as
in a mission. Two passes over the same stream, back to back:

- **reference**: a consumer that only takes each frame from the NatNet client (the time from
  the datagram's arrival to the consumer is the asyncio hop every frame pays anyway);
- **station**: :meth:`groundstation.station.Station.on_frame` on every frame (body trackers,
  rod angles, poses handed to the link, pose logging, the grasp watch), timed from the
  datagram's arrival to the moment both poses are in the link's mailbox.

It prints p50/p99 of both, their ratio, and the rate of frames handled (a station that cannot
keep up at 360 Hz falls behind and its latency grows without bound).
"""

import asyncio
import contextlib
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from drivers.link import open_link
from drivers.natnet import NatNetClient
from groundstation.config.mission_file import Mission, default_mission, mission_to_toml
from groundstation.mission.logbook import StationLog
from groundstation.mission.options import StationOptions
from groundstation.sim_process import sim_bridge, sim_link
from groundstation.station import Station, natnet_config

BUDGET_MS = 2.0
"""DESIGN.md's budget for mocap frame in → external pose out in the station [ms]."""


def _figures(latencies_s: list[float], duration_s: float) -> dict[str, float]:
    p50, p99 = np.percentile(np.asarray(latencies_s) * 1e3, [50, 99])
    return {
        "frames": len(latencies_s),
        "frames_per_s": len(latencies_s) / duration_s,
        "p50_ms": float(p50),
        "p99_ms": float(p99),
    }


async def _pass(mocap: NatNetClient, duration_s: float, handle: Callable) -> float:
    """Feed frames to ``handle`` for ``duration_s``; return the time it really took."""
    started = time.monotonic()
    async with contextlib.aclosing(mocap.frames()) as frames:
        async for frame in frames:
            handle(frame)
            if time.monotonic() - started >= duration_s:
                break
    return time.monotonic() - started


async def _measure(mission: Mission, rate_hz: float, duration_s: float, scratch: Path,
                   progress: Callable[[str], None]) -> dict:  # fmt: skip
    mission_file = scratch / "mission.toml"
    mission_file.write_text(mission_to_toml(mission))
    with sim_bridge(str(mission_file), "--natnet-rate", f"{rate_hz:g}") as ports:
        crazyflie, natnet, _ = ports
        uri, link_options = sim_link("crazyflie", crazyflie)
        options = StationOptions(
            mission=mission,
            drone_uri=uri,
            log_path=scratch / "bench.mcap",
            natnet_command_port=natnet,
            link_options=link_options,
        )
        log = StationLog.open(options.log_path, {})
        station = Station(options, log)
        try:
            async with (
                open_link(options.drone_uri, **options.link_options) as link,
                NatNetClient(natnet_config(options)) as mocap,
            ):
                station.link = link
                progress(f"reference pass: {duration_s:g} s of frames, consumed only")
                bare: list[float] = []
                bare_s = await _pass(
                    mocap, duration_s, lambda f: bare.append(time.monotonic() - f.receive_time)
                )
                progress(f"station pass: {duration_s:g} s of frames through Station.on_frame")
                station_s = await _pass(mocap, duration_s, station.on_frame)
        finally:
            await asyncio.to_thread(log.close)
    if not station.pose_latency:
        return {"status": "no poses sent: the mocap never tracked the drone and its rod"}
    reference = _figures(bare, bare_s)
    measured = _figures(list(station.pose_latency), station_s)
    return {
        "rate_hz": rate_hz,
        "duration_s": duration_s,
        **measured,
        **{f"reference_{name}": value for name, value in reference.items()},
        "ratio_p50_over_reference": measured["p50_ms"] / reference["p50_ms"],
        "budget_ms": BUDGET_MS,
        "p99_over_budget": measured["p99_ms"] / BUDGET_MS,
    }


def bench_station(
    mission: Mission | None = None,
    rate_hz: float = 360.0,
    duration_s: float = 10.0,
    progress: Callable[[str], None] = print,
) -> dict:
    """Mocap-in → pose-out latency of the station against ``python -m sim_bridge``."""
    progress(f"starting sim_bridge with NatNet at {rate_hz:g} Hz")
    with tempfile.TemporaryDirectory() as scratch:
        return asyncio.run(
            _measure(mission or default_mission(), rate_hz, duration_s, Path(scratch), progress)
        )
