"""One mission on one simulated clock, in one process: deterministic and faster than real time.

``groundstation mission --sim --lockstep --seed N`` runs what ``--sim`` runs, with two
things replaced (and nothing else):

- **the clock**: the event loop is
  :class:`~groundstation.campaign.simulated_loop.SimulatedClockLoop`. The world steps 2 ms
  at a time, the firmware at 500 Hz, the NatNet server, the radio model and the station's
  tasks all wake on that clock; the station's worker jobs (predict, plan,
  LQR, encode) run on the spot and their results arrive after the time
  :mod:`~groundstation.campaign.latency` charges, so a plan switches in when it would have on
  the machine the latency model describes;
- **the transport**: datagrams go through the loop's in-memory network instead of sockets,
  and the station reaches the fake Crazyflie by ``crtp-udp://`` (the commands, upload and
  start of :class:`~drivers.crazyflie.app_link.CrtpAppLink`, without cflib's threads).

The world, the fake firmware behind the fake Crazyflie and its radio model, the fake NatNet
server and the terrain news are those of ``python -m sim_bridge``
(:func:`sim_bridge.hardware.fake_hardware`), the station, its mission machine, its pipeline
and the NatNet client those of a real flight.
Every noise is seeded by the run's seed, so the same seed gives the same summary and the same
log (:func:`log_digest`). Like the ``--sim`` launcher, this module is one of the two places
outside the tests that use ``sim_bridge``.
"""

import asyncio
import hashlib
import time
from concurrent.futures import Future
from dataclasses import dataclass, field, replace
from pathlib import Path

from groundstation.campaign.latency import Charger, LatencyModel
from groundstation.campaign.simulated_loop import SimulatedClockLoop
from groundstation.campaign.spans import check_spans, span_text
from groundstation.config.mission_file import Mission
from groundstation.errors import ConfigError
from groundstation.mission.guidance import GuidanceSettings
from groundstation.mission.options import StationOptions
from groundstation.mission.report import MissionSummary
from groundstation.model.params import AerialManipulator
from groundstation.station import run_mission
from groundstation.worker import init_worker
from logs import Topic, open_log, world_log_path

WALL_EPOCH_S = 1_800_000_000
"""The wall-clock time of simulated time 0 in the log and the NatNet frames [s since the
Unix epoch] (2027-01-15), the same in every run so that logs compare byte for byte."""


@dataclass(frozen=True)
class LockstepRun:
    """What one lockstep mission is asked to simulate.

    Attributes
    ----------
    seed
        Seed of the IMU noise, the radio's loss and jitter.
    radio_loss, radio_latency_s
        Mean packet loss (bursty) and one-way latency of the radio model [s].
    radio_bit_errors
        Probability that a bit on the air flips (:class:`sim_bridge.radio.RadioConfig`).
    mocap_dropouts
        (start, duration) spans without tracking [s since the fake hardware started].
    radio_blackouts
        (start, duration) spans in which the radio carries nothing either way [s since its
        first packet: the station's connect, at the mission's start].
    natnet_rate_hz
        Mocap frames per second.
    inertia_scale, friction_scale
        The world's drone inertia and rod-joint friction over the nominal values that the
        planner and the firmware believe (model mismatch).
    ugv_speed_scale
        The world's UGV speed over the mission's, which the twin forecasts with (model
        mismatch: the payload runs ahead of or behind every forecast, more the older it is).
    guidance_window_s
        The station's terminal guidance before the grasp [s] (0: none).
    charge
        ``model`` (deterministic) or ``measured`` (:mod:`groundstation.campaign.latency`).
    latency
        The latency model of ``charge="model"``.
    """

    seed: int = 0
    radio_loss: float = 0.0
    radio_latency_s: float = 0.002
    radio_bit_errors: float = 0.0
    mocap_dropouts: tuple[tuple[float, float], ...] = ()
    radio_blackouts: tuple[tuple[float, float], ...] = ()
    natnet_rate_hz: float = 120.0
    inertia_scale: float = 1.0
    friction_scale: float = 1.0
    ugv_speed_scale: float = 1.0
    guidance_window_s: float = GuidanceSettings().window_s
    charge: str = "model"
    latency: LatencyModel = field(default_factory=LatencyModel)

    def __post_init__(self) -> None:
        if not 0 <= self.radio_loss < 1:
            raise ConfigError(f"radio_loss: expected in [0, 1), got {self.radio_loss!r}")
        if not 0 <= self.radio_bit_errors <= 0.01:
            raise ConfigError(
                f"radio_bit_errors: expected in [0, 0.01], got {self.radio_bit_errors!r}"
            )
        if not 0 <= self.radio_latency_s < 1:
            raise ConfigError(f"radio_latency_s: expected [0, 1) s, got {self.radio_latency_s!r}")
        for name in ("inertia_scale", "friction_scale"):
            if not 0.1 <= getattr(self, name) <= 10:
                raise ConfigError(f"{name}: expected in [0.1, 10], got {getattr(self, name)!r}")
        if not 0.5 <= self.ugv_speed_scale <= 2:
            raise ConfigError(f"ugv_speed_scale: expected [0.5, 2], got {self.ugv_speed_scale!r}")
        if not 0 < self.natnet_rate_hz <= 1000:
            raise ConfigError(f"natnet_rate_hz: expected (0, 1000], got {self.natnet_rate_hz!r}")
        for name in ("mocap_dropouts", "radio_blackouts"):
            object.__setattr__(self, name, check_spans(name, getattr(self, name)))

    def truth(self) -> AerialManipulator | None:
        """The world's drone and rod (None: the nominal ones)."""
        if self.inertia_scale == 1.0 and self.friction_scale == 1.0:
            return None
        nominal = AerialManipulator()
        q, s = nominal.quadrotor, self.inertia_scale
        quadrotor = replace(
            q, inertia_x=q.inertia_x * s, inertia_y=q.inertia_y * s, inertia_z=q.inertia_z * s
        )
        hook = replace(nominal.hook, friction=nominal.hook.friction * self.friction_scale)
        return replace(nominal, quadrotor=quadrotor, hook=hook)

    def faults(self) -> dict[str, float]:
        """The knobs of this run that the station cannot know, for the summary."""
        return {
            "radio_bit_errors": self.radio_bit_errors,
            "mocap_rate_hz": self.natnet_rate_hz,
            "inertia_scale": self.inertia_scale,
            "friction_scale": self.friction_scale,
            "ugv_speed_scale": self.ugv_speed_scale,
            "guidance_window_s": self.guidance_window_s,
        }

    def sim_bridge_arguments(self) -> list[str]:
        """The ``python -m sim_bridge`` options of this run (every port chosen by the loop)."""
        arguments = [
            "--port", "0", "--natnet-port", "0", "--news-port", "0",
            "--natnet-rate", repr(self.natnet_rate_hz),
            "--radio-loss", repr(self.radio_loss), "--radio-latency", repr(self.radio_latency_s),
            "--radio-bit-errors", repr(self.radio_bit_errors),
            "--seed", str(self.seed), "--radio-seed", str(self.seed), "--radio-clean-connect",
        ]  # fmt: skip
        for span in self.mocap_dropouts:
            arguments += ["--mocap-dropout", span_text(span)]
        for span in self.radio_blackouts:
            arguments += ["--radio-blackout", span_text(span)]
        return arguments


def log_digest(path: Path) -> str:
    """SHA-256 over every message and attachment of a flight log, in file order.

    Topic, times, sequence and the serialized message of each; the writer's own statistics
    (``/log/statistics``, which count wall-clock flushes) and the metadata (versions, the
    machine) are left out, so two runs of the same seed give the same digest.
    """
    digest = hashlib.sha256()
    log = open_log(path)
    for message in log.messages(log_time_order=False):
        if message.topic == Topic.LOG_STATISTICS:
            continue
        stamps = (message.log_time_ns, message.publish_time_ns, message.sequence)
        digest.update(f"{message.topic}|{stamps}|".encode())
        digest.update(message.message.SerializeToString(deterministic=True))
    for attachment in log.attachments():
        digest.update(f"{attachment.name}|{attachment.log_time_ns}|".encode())
        digest.update(attachment.data)
    return digest.hexdigest()


def _prebuilt_worker(mission: Mission, compile_functions: bool = True):
    """The station's worker factory for a worker built before the clock started (in this
    process, by :func:`run_lockstep`): no executor, and no simulated build time."""
    built: Future = Future()
    built.set_result(0.0)
    return None, built


async def _fly(mission: Mission, run: LockstepRun, log_path: Path) -> MissionSummary:
    from sim_bridge.__main__ import parse_arguments  # the fake hardware; see the docstring
    from sim_bridge.hardware import fake_hardware
    from sim_bridge.world_log import write_world_log

    loop = asyncio.get_running_loop()
    args = parse_arguments(run.sim_bridge_arguments())
    wall = lambda: WALL_EPOCH_S + loop.time()  # noqa: E731
    ugv = replace(mission.ugv, speed_m_s=mission.ugv.speed_m_s * run.ugv_speed_scale)
    world_mission = replace(mission, ugv=ugv)  # what the world flies, not what the twin knows
    async with fake_hardware(args, world_mission, truth=run.truth(), wall_clock=wall) as hardware:
        stop = asyncio.Event()
        runner = hardware.runner
        world_to_station = loop.time() - runner.time  # the world keeps the loop's time
        world = asyncio.create_task(runner.run_stepped(stop))
        host, port = hardware.fake.address
        options = StationOptions(
            mission=mission,
            drone_uri=f"crtp-udp://{host}:{port}",
            log_path=log_path,
            natnet_command_port=hardware.natnet.command_address[1],
            news_address=hardware.news.address,
            radio_loss=run.radio_loss,
            radio_latency_s=run.radio_latency_s,
            radio_blackout_s=sum(duration for _, duration in run.radio_blackouts),
            mocap_dropout_s=sum(duration for _, duration in run.mocap_dropouts),
            seed=run.seed,
            guidance=GuidanceSettings(window_s=run.guidance_window_s),
        )
        started = loop.time()  # the station's time 0: it starts without awaiting
        try:
            summary = await run_mission(options, _prebuilt_worker, WALL_EPOCH_S * 10**9)
        finally:
            stop.set()
            await world
        episodes = runner.contacts.episodes
        write_world_log(
            world_log_path(log_path), episodes, lambda t: WALL_EPOCH_S + t + world_to_station
        )
        offset = world_to_station - started
        return replace(summary, contacts=tuple(e.as_dict(offset) for e in episodes))


def run_lockstep(
    mission: Mission, log_path: Path, run: LockstepRun | None = None
) -> MissionSummary:
    """Fly ``mission`` in lockstep (module docstring) and return its summary.

    The summary carries the log's digest, the simulated over the wall-clock time
    (``speedup_over_real_time``, from the first simulated instant to the last) and how the
    computation was charged. Everything in it but the wall-clock fields is the same for the
    same mission and run.
    """
    run = run or LockstepRun()
    init_worker(mission)  # the planner is built before the simulated clock starts
    charger = Charger(run.latency, run.charge)
    loop = SimulatedClockLoop(charger)
    started = time.perf_counter()
    try:
        summary = loop.run_until_complete(_fly(mission, run, Path(log_path)))
        simulated = loop.time()
    finally:
        loop.close()
    wall = time.perf_counter() - started
    how = (
        "charged by the latency model (deterministic)"
        if run.charge == "model"
        else "charged as measured on this machine (not deterministic)"
    )
    return replace(
        summary,
        faults={**summary.faults, **run.faults()},
        sim_world_lag_s=0.0,
        log_digest=log_digest(Path(log_path)),
        simulated_s=simulated,
        speedup_over_real_time=simulated / wall,
        wall_s=wall,
        clock=f"lockstep: one simulated clock; station computation {how}",
    )
