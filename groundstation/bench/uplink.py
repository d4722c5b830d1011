"""``groundstation bench uplink``: a real plan's bundle up through the radio model, with figures.

The bundle is a real one: the mission's (default: rough terrain) payload forecast, the cold
SQP plan, the LTV-LQR gains, encoded by :func:`groundstation.bundling.bundle_stage` exactly
as the station encodes it (with the horizon set to ``duration_s``, 17 s by default). Then,
for each loss (0 % and 10 % bursty by default, mean burst 4 packets) and each bit-error rate
(10⁻³ by default, without loss: the carrier's check catches a hit packet, which the nRF sends
again up to three times and the MAVLink radio does not; 1 in 65536 arrives corrupted and is
caught by the chunk's own check):

- **crazyflie**: the real :class:`~drivers.crazyflie.link.CrazyflieLink` (unmodified cflib
  over ``udp://``) uploads it ``runs`` times to ``python -m sim_bridge.fake_crazyflie`` run as
  a process behind the radio model (500 packets/s each way, 2 ms latency; the loss starts
  once the link is up, as cflib does not resend its connection set-up over ``udp://``);
- **tunnel** (the reference, measured in the same run): the real
  :class:`~drivers.mavlink.link.MavlinkLink` uploads the same bytes in MAVLink ``TUNNEL``
  messages (128-byte payloads) to ``python -m sim_bridge.fake_mavlink`` behind the same radio
  model, one frame per packet.

Both links pace at ``upload_rate`` packets/s. Each upload ends only when the fake has
confirmed the CRC-32 of the whole blob. Reported: ``bundle_bytes``; per link and loss the
median ``upload_s`` (with min/median/max), ``packets`` and ``resent``; the ratio of the two
links' times; the ideal time ``packets / upload_rate``; the raw size of what the bundle
encodes (float32 samples of K(t) on the LQR's grid and of ξ*, u* at the plan's nodes) and
the compression ratio; the gain-compression error of the bundle's K(t) against the
uncompressed schedule (max |ΔK| absolute and relative to max |K|), the reference's largest
error per channel, and the time ``bundle_stage`` took.
"""

import asyncio
import contextlib
import dataclasses
import os
import selectors
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drivers.link import open_link
from drivers.protocol.bundle import Bundle, decode_bundle
from drivers.protocol.gains import compression_error, gain_compression_error
from drivers.protocol.spline import encoded_spline_size
from groundstation.config.mission_file import Mission, default_mission
from groundstation.errors import HookgraspError

REFERENCE_NAMES = (
    *("x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps"),
    *("roll_rad", "pitch_rad", "yaw_rad", "p_radps", "q_radps", "r_radps"),
    *("alpha_rad", "beta_rad", "alpha_dot_radps", "beta_dot_radps"),
    *("thrust_N", "tau_x_Nm", "tau_y_Nm", "tau_z_Nm"),
)
"""The reference's 20 channels, with units, for the error figures."""
START_TIMEOUT_S = 30.0
"""Longest wait for a fake to say where it listens [s]."""


@dataclass(frozen=True)
class PlannedBundle:
    """A real plan's bundle and what it was made from."""

    mission: str
    data: bytes
    bundle: Bundle
    gain_times: np.ndarray
    """Sample times of the uncompressed K(t) [s, plan time] (the grasp time twice)."""
    gains: np.ndarray
    """K at those times (N, 4, 16)."""
    reference_times: np.ndarray
    """The plan's nodes [s, plan time], the grasp node twice."""
    reference_values: np.ndarray
    """ξ*, u* at the nodes (N, 20); the grasp node twice, left and right limit."""
    encode_s: float
    """Wall time of :func:`~groundstation.bundling.bundle_stage` (fit, quantize, encode) [s]."""


def plan_bundle(
    mission: Mission | None = None,
    duration_s: float | None = 17.0,
    progress: Callable[[str], None] = print,
) -> PlannedBundle:
    """Plan ``mission`` (horizon ``duration_s``; None: the mission's) and encode its bundle."""
    from groundstation.bundling import bundle_stage
    from groundstation.plan.planner import GraspPlanner
    from groundstation.plan.problem import GraspTask
    from groundstation.stages import plan_scenario

    mission = mission or default_mission()
    if duration_s is not None:
        grasp = dataclasses.replace(mission.grasp, duration_s=float(duration_s))
        mission = dataclasses.replace(mission, grasp=grasp)
    progress(f"planning {mission.name} over {mission.grasp.duration_s} s (about a minute)")
    planner = GraspPlanner(GraspTask.from_mission(mission), compile_functions=False)
    made = plan_scenario(mission, planner)
    plan, reference, schedule = made.plan, made.reference, made.schedule
    if not plan.success:
        raise HookgraspError(f"bench uplink: the plan failed: {plan.message}")
    encoding = time.perf_counter()
    bundle, data = bundle_stage(reference, schedule, plan_id=1, start_time=0.0)
    encode_s = time.perf_counter() - encoding
    progress(f"plan: {plan.message}; bundle {len(data)} bytes")
    nodes = np.asarray(plan.times, dtype=float) - plan.times[0]
    times, values = [], []  # per segment, so the grasp node gives both one-sided values
    for index, segment in enumerate(reference.segments):
        inside = nodes[(nodes >= segment.start - 1e-9) & (nodes <= segment.end + 1e-9)]
        times.append(inside)
        values.append(np.hstack([reference.state(inside, index), reference.input(inside, index)]))
    nodes, values = np.concatenate(times), np.vstack(values)
    return PlannedBundle(
        mission=mission.name,
        data=data,
        bundle=bundle,
        gain_times=np.asarray(schedule.times),
        gains=np.asarray(schedule.gains),
        reference_times=nodes,
        reference_values=values,
        encode_s=encode_s,
    )


@contextlib.contextmanager
def fake_process(module: str, *arguments: str):
    """``python -m MODULE --port 0 ARGUMENTS``; yields the URI it prints; ends it on exit."""
    command = [sys.executable, "-m", module, "--port", "0", "--log-level", "WARNING", *arguments]
    process = subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        text=True,
        env=os.environ | {"PYTHONUNBUFFERED": "1"},
    )
    try:
        selector = selectors.DefaultSelector()
        selector.register(process.stdout, selectors.EVENT_READ)
        line = process.stdout.readline() if selector.select(START_TIMEOUT_S) else ""
        _, _, uri = line.strip().partition(": ")
        if not uri:
            raise HookgraspError(f"{module} did not start (it said {line.strip()!r})")
        yield uri
    finally:
        process.terminate()
        try:
            process.wait(10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(5)


def _radio_arguments(loss: float, bit_errors: float, seed: int) -> list[str]:
    return [
        *("--radio-loss", str(loss), "--radio-bit-errors", str(bit_errors)),
        *("--radio-seed", str(seed), "--radio-clean-connect"),
    ]


TUNNEL_TELEMETRY_HZ = 20.0
"""The fake vehicle's telemetry rate in the bench [Hz]: about 140 frames/s down, near the
Crazyflie link's two 50 Hz log blocks, so both links share the radio alike."""


async def _uploads(uri: str, data: bytes, runs: int, options: dict) -> list:
    reports = []
    async with asyncio.timeout(60 + 30 * runs):
        async with open_link(uri, **options) as link:
            for run in range(runs):
                reports.append(await link.upload(data, slot=run % 2))
    return reports


def _figures(reports: Sequence, rate: float) -> dict:
    times = [r.duration for r in reports]
    return {
        "upload_s": statistics.median(times),
        "upload_spread_s": {
            "min": min(times),
            "median": statistics.median(times),
            "max": max(times),
        },
        "packets": int(statistics.median(r.packets for r in reports)),
        "resent": int(statistics.median(r.resent for r in reports)),
        "ideal_s": statistics.median(r.packets for r in reports) / rate,
    }


def bench_uplink(
    data: bytes,
    planned: PlannedBundle | None = None,
    *,
    losses: Sequence[float] = (0.0, 0.1),
    bit_error_rates: Sequence[float] = (1e-3,),
    runs: int = 3,
    upload_rate: float = 450.0,
    seed: int = 1,
    progress: Callable[[str], None] = print,
) -> dict:
    """Upload ``data`` over both links at each loss and bit-error rate (module docstring).

    Figures per link under ``loss_<loss>`` and ``bit_errors_<rate>``.

    ``planned`` (from :func:`plan_bundle`) adds the compression figures; without it only
    the bundle's own sizes are reported.
    """
    bundle = decode_bundle(data)
    results: dict = {
        "bundle_bytes": len(data),
        "duration_s": bundle.duration,
        "reference_bytes": encoded_spline_size(bundle.reference),
        "gain_bytes": encoded_spline_size(bundle.gains),
        "gain_pieces": bundle.gains.pieces.tolist(),
        "reference_pieces": bundle.reference.pieces.tolist(),
        "upload_rate": upload_rate,
        "radio": "500 packets/s each way, 2 ms latency, bursty loss (mean burst 4 packets) "
        "or bit errors",
    }
    if planned is not None:
        raw = 4 * (planned.gains.size + planned.reference_values.size)
        error = gain_compression_error(bundle.gains, planned.gain_times, planned.gains)
        breaks = bundle.reference.breaks
        times, values = planned.reference_times, planned.reference_values
        inside = (times >= breaks[0]) & (times <= breaks[-1])
        reference = compression_error(bundle.reference, times[inside], values[inside])
        results |= {
            "source": f"plan of mission {planned.mission}",
            "encode_s": planned.encode_s,
            "raw_bytes": raw,
            "compression_ratio": raw / len(data),
            "gain_error_max_abs": error.max_abs,
            "gain_error_relative": error.relative,
            "gain_max_abs": float(np.abs(planned.gains).max()),
            "reference_error_max": dict(
                zip(REFERENCE_NAMES, reference.per_channel.tolist(), strict=True)
            ),
        }
    links = {
        "crazyflie": ("sim_bridge.fake_crazyflie", {"upload_rate": upload_rate}),
        "tunnel": ("sim_bridge.fake_mavlink", {"upload_rate": upload_rate}),
    }
    with tempfile.TemporaryDirectory() as cache:
        links["crazyflie"][1]["cache_dir"] = Path(cache)
        for name, (module, options) in links.items():
            results[name] = {}
            cases = [(f"loss_{loss:.2f}", loss, 0.0) for loss in losses] + [
                (f"bit_errors_{rate:g}", 0.0, rate) for rate in bit_error_rates
            ]
            for key, loss, bit_errors in cases:
                extra = _radio_arguments(loss, bit_errors, seed)
                if name == "tunnel":
                    extra += ["--telemetry-rate", str(TUNNEL_TELEMETRY_HZ)]
                with fake_process(module, *extra) as uri:
                    reports = asyncio.run(_uploads(uri, data, runs, options))
                figures = _figures(reports, upload_rate)
                results[name][key] = figures
                progress(
                    f"{name} at {key}: {figures['upload_s']:.3f} s, "
                    f"{figures['packets']} packets, {figures['resent']} resent"
                )
    results["ratio_crazyflie_over_tunnel"] = {
        key: results["crazyflie"][key]["upload_s"] / results["tunnel"][key]["upload_s"]
        for key in results["crazyflie"]
    }
    return results


def run_bench_uplink(
    mission: Mission | None = None, runs: int = 3, progress: Callable[[str], None] = print
) -> dict:
    """``groundstation bench uplink``: plan ``mission`` over 17 s, then :func:`bench_uplink`."""
    planned = plan_bundle(mission, progress=progress)
    return bench_uplink(planned.data, planned, runs=runs, progress=progress)
