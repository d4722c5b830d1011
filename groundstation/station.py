"""The ground station: an asyncio shell around the pure core (DESIGN.md ``station.py``).

One :class:`asyncio.TaskGroup` runs, on the station clock (the event loop's,
:func:`drivers.clock.station_time`):

- **mocap in**: NatNet frames (turned into the z-up world if the mocap streams Y up,
  :mod:`groundstation.config.mocap_axes`) → the drone's and the rod's poses straight out
  to the link first (its one-slot mailbox: newest wins, never queued behind anything), at
  most ``pose_rate_hz``; then the body trackers (:mod:`groundstation.estimate.tracks`),
  poses logged at a lower rate, the grasp test on every frame;
- **telemetry in** from the drone;
- **supervise** at 20 Hz (absolute deadlines): the safety monitor, the state machine's ticks,
  the tracking error, the payload's drift from its forecast, landing detection, link
  statistics and the status line;
- **terrain news** from the simulated world (subscribe, receive, replan);
- **commands**, one task each, for what the state machine asks (take-off, upload, start,
  land); their failures come back to the machine as events;
- the **pipeline** (predict → plan → LQR → encode) runs in a worker process
  (:class:`concurrent.futures.ProcessPoolExecutor`), so the loop never waits for it; each
  stage's time is measured there and logged here.

Cancelling :func:`run_mission` (Ctrl-C) lands the drone first (shielded), then closes the
link and the log, then re-raises.
"""

import asyncio
import collections
import contextlib
import logging
import math
from collections.abc import Callable, Mapping
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import replace

import numpy as np

from drivers.errors import DriverError, LinkError
from drivers.link import DroneLink, Telemetry, open_link
from drivers.natnet import MocapFrame, NatNetClient, NatNetConfig
from groundstation import __version__
from groundstation.config.mocap_axes import frame_to_world
from groundstation.estimate.tracks import BodyTrack, RodTrack, track_body, track_rod
from groundstation.mission import state_machine as sm
from groundstation.mission.commands import StationCommands
from groundstation.mission.logbook import StationLog
from groundstation.mission.news import NewsError, TerrainNews, receive_news
from groundstation.mission.options import StationOptions
from groundstation.mission.report import MissionSummary, summarize
from groundstation.mission.safety import SafetyInputs, SafetyMonitor
from groundstation.mission.ugv_shadow import UgvShadow
from groundstation.mission.watch import PlanWatch
from groundstation.model.dynamics import HookedQuadrotor
from groundstation.plan_jobs import PlanOutcome
from groundstation.scenario import mission_path
from groundstation.worker import start_worker, stop_worker

logger = logging.getLogger(__name__)

WorkerFactory = Callable[..., tuple[ProcessPoolExecutor | None, Future]]
"""(mission, compile_functions) → the planning worker's executor and the future
of its build time (:func:`~groundstation.worker.start_worker`)."""

SUPERVISE_PERIOD = 0.05
"""Period of the supervising task [s]."""
POSE_LOG_PERIOD = 0.02
"""Least time between two logged poses of a body [s]."""
MOCAP_WAIT_S = 5.0
"""Longest wait, after connecting, for the mocap to track drone and rod [s]."""


class Station(PlanWatch, StationCommands):
    """One run of the mission (use :func:`run_mission`)."""

    def __init__(
        self, options: StationOptions, log: StationLog, worker: WorkerFactory = start_worker
    ) -> None:
        self.options = options
        self.log = log
        self._start_worker = worker
        self.model = HookedQuadrotor()
        mission = options.mission
        lap = mission_path(mission).length / mission.ugv.speed_m_s
        self.clock = asyncio.get_running_loop().time
        """The station clock [s] (:func:`drivers.clock.station_time`)."""
        self.t0 = self.clock()
        self.machine = sm.MissionMachine(
            options.timing,
            mission.drone_start.position_m,
            lap,
            mission.grasp.duration_s,
            clock_origin=self.t0,
            step_s=mission.planner.step_s,
        )
        self.monitor = SafetyMonitor(options.safety_limits())
        self.tracks: dict[str, BodyTrack] = {}
        self.ugv_shadow = UgvShadow(mission_path(options.mission), options.mission.ugv.speed_m_s)
        self._ugv_bodies = options.bodies.ugv_bodies()
        self.rod: RodTrack | None = None
        self.last_mocap: float | None = None
        self.telemetry: Telemetry | None = None
        self.revealed: set[int] = set()
        self.outcomes: dict[int, PlanOutcome] = {}
        self.uploads: list[float] = []
        self._init_watch()
        self.first_start: float | None = None
        self._done = asyncio.Event()
        self.link: DroneLink | None = None
        self._executor: ProcessPoolExecutor | None = None
        self._tasks: asyncio.TaskGroup | None = None
        self._commands: set[asyncio.Task] = set()
        self._releasing: asyncio.Task | None = None
        self._last_pose_out = -math.inf
        self._last_logged: dict[str, float] = {}
        self._news_bad = 0
        self.pose_latency: collections.deque[float] = collections.deque(maxlen=4096)
        """Frame received → drone and rod poses handed to the link, newest last [s]."""

    # -- the state machine's side ---------------------------------------------------------

    def feed(self, event: sm.Event) -> None:
        """Give ``event`` to the state machine now and carry out what it asks."""
        now = self.clock()
        seen = len(self.machine.transitions)
        actions = self.machine.handle(event, now)
        for transition in self.machine.transitions[seen:]:
            self.log.transition(transition)
            logger.info("%s → %s: %s", transition.from_phase, transition.to_phase,
                        transition.reason)  # fmt: skip
        for action in actions:
            self._execute(action)

    def _execute(self, action: sm.Action) -> None:
        if isinstance(action, sm.RunPreflight):
            self._command(self._preflight())
        elif isinstance(action, sm.TakeOff):
            self._command(self._takeoff(action))
        elif isinstance(action, sm.RequestPlan):
            self._command(self._plan(action))
        elif isinstance(action, sm.Upload):
            self._command(self._upload(action))
        elif isinstance(action, sm.Start):
            self._command(self._start(action))
        elif isinstance(action, sm.Release):
            self._measure_delivery()
            self._releasing = self._command(self._release())
        elif isinstance(action, sm.Land):
            if self.delivery_error is None:  # measured once, where the carry plan ended
                self._measure_delivery()
            if self._releasing is not None:  # a release out of time stops its go-tos
                self._releasing.cancel()
            self._command(self._land())
        elif isinstance(action, sm.EmergencyStop):
            self._command(self.link.stop())
        elif isinstance(action, sm.Finish):
            self._done.set()

    def _command(self, coroutine) -> asyncio.Task:
        task = self._tasks.create_task(self._guarded(coroutine))
        self._commands.add(task)
        task.add_done_callback(self._commands.discard)
        return task

    async def _guarded(self, coroutine) -> None:
        try:
            await coroutine
        except BrokenProcessPool:
            self.feed(sm.Failure("the planning worker process died"))
        except (DriverError, OSError) as error:
            if self.machine.phase in (sm.Phase.LAND, sm.Phase.DONE):
                self.log.note(self.clock(), f"command failed while landing: {error}")
            else:
                self.feed(sm.Failure(str(error)))

    def preflight_problems(self) -> tuple[str, ...]:
        """What forbids take-off: missing bodies, the drone away from its start, the link, a
        battery below 3.4 V. An unknown battery (no telemetry yet, no reading, or one that
        is NaN or infinite) forbids nothing."""
        problems = []
        tracked = set(self.tracks)
        if self.rod is not None:
            tracked.add(self.options.bodies.rod)
        missing = [n for n in self.options.bodies.required() if n not in tracked]
        if missing:
            problems.append(f"mocap does not track {', '.join(missing)}")
        drone = self.tracks.get(self.options.bodies.drone)
        start = np.asarray(self.options.mission.drone_start.position_m)
        if drone is not None:
            # the take-off climbs straight up and must then settle within the tolerance
            away = float(np.linalg.norm(drone.position[:2] - start[:2]))
            tolerance = self.options.timing.start_tolerance_m
            if away > tolerance:
                problems.append(
                    f"the drone stands {away:.2f} m from the start pose's x, y (the take-off "
                    f"climbs straight up; put it within {tolerance:g} m)"
                )
        limits = self.monitor.limits
        if np.any(start < limits.geofence_min_m) or np.any(start > limits.geofence_max_m):
            problems.append("the start pose is outside the geofence")
        statistics = self.link.statistics()
        if not statistics.connected or statistics.lost:
            problems.append("the drone link is down")
        battery = math.nan if self.telemetry is None else self.telemetry.battery
        if math.isfinite(battery) and battery < 3.4:
            problems.append(f"battery at {battery:.2f} V")
        return tuple(problems)

    # -- mocap in, pose out ---------------------------------------------------------------

    async def mocap_in(self, mocap: NatNetClient) -> None:
        while True:
            try:
                async with contextlib.aclosing(mocap.frames()) as frames:
                    async for frame in frames:
                        self.on_frame(self.to_world(frame))
                return
            except LinkError as error:  # silence: the safety monitor sees it; keep listening
                logger.warning("%s", error)
                await asyncio.sleep(0.05)

    def to_world(self, frame: MocapFrame) -> MocapFrame:
        """``frame`` as it enters the station: its poses in the z-up world
        (:func:`~groundstation.config.mocap_axes.frame_to_world` for the mocap's up axis)."""
        return frame_to_world(frame, self.options.up_axis)

    def use_bodies(self, defined: Mapping[str, int]) -> None:
        """Pick the rigid bodies by name from now on: ids of the options' bodies become the
        names ``defined`` (name → streaming id, the model definitions) gives them."""
        self.options = replace(self.options, bodies=self.options.bodies.by_name(defined))
        self._ugv_bodies = self.options.bodies.ugv_bodies()

    def on_frame(self, frame: MocapFrame) -> None:
        """Send the drone's and rod's poses of ``frame`` (world frame) first (once a link is
        open: the drone waits for them), then track every body and test the grasp."""
        names, config = self.options.bodies, self.options.tracking
        drone, rod = frame.bodies.get(names.drone), frame.bodies.get(names.rod)
        both_seen = drone is not None and rod is not None and drone.tracking_valid
        both_seen = both_seen and rod.tracking_valid
        if both_seen:
            self.last_mocap = frame.receive_time
            due = frame.receive_time - self._last_pose_out >= 1.0 / self.options.pose_rate_hz
            if due and self.link is not None:
                self._last_pose_out = frame.receive_time
                self.link.send_pose("drone", np.asarray(drone.position), np.asarray(
                    drone.quaternion_xyzw), frame.exposure_time)  # fmt: skip
                self.link.send_pose("rod", np.asarray(rod.position),
                                    np.asarray(rod.quaternion_xyzw),
                                    frame.exposure_time)  # fmt: skip
                self.pose_latency.append(self.clock() - frame.receive_time)
        ugv = self._ugv_bodies
        t = frame.exposure_time
        for name, pose in frame.bodies.items():
            if not pose.tracking_valid:
                continue
            if name == names.rod:
                self.rod = track_rod(self.rod, pose.quaternion_xyzw, t, config)
                self._log_pose(name, pose.position, pose.quaternion_xyzw, t)
            else:
                gains = self.options.ugv_tracking if name in ugv else config
                track = track_body(self.tracks.get(name), pose.position, pose.quaternion_xyzw,
                                   t, gains)  # fmt: skip
                self.tracks[name] = track
                if name == names.ugv:
                    self.ugv_shadow.update(track)
                self._log_pose(name, track.position, track.quaternion_xyzw, t)
        if both_seen:
            self._watch_frame(frame.receive_time, t)

    def _log_pose(self, name: str, position, quaternion, t: float) -> None:
        if t - self._last_logged.get(name, -math.inf) < POSE_LOG_PERIOD:
            return
        self._last_logged[name] = t
        self.log.pose(name, self.options.bodies, position, quaternion, t)
        if name == self.options.bodies.rod and self.options.bodies.drone in self.tracks:
            hook = self.hook()
            self.log.pose("hook", self.options.bodies, hook, quaternion, t)
            self.log.rod(self.rod, t)

    # -- telemetry, news ------------------------------------------------------------------

    async def telemetry_in(self) -> None:
        async for sample in self.link.telemetry():
            self.telemetry = sample

    async def news_in(self, address: tuple[str, int]) -> None:
        await receive_news(address, self.on_news, self._count_bad_news)

    def on_news(self, news: TerrainNews) -> None:
        """A terrain part is known now: the twin gets it, and the world has changed."""
        if news.part in self.revealed:
            return
        self.revealed.add(news.part)
        self.feed(sm.WorldChanged(f"terrain part {news.part} revealed at {news.time_s:.2f} s"))

    def _count_bad_news(self, error: NewsError) -> None:
        self._news_bad += 1
        if self._news_bad == 1 or self._news_bad % 100 == 0:
            self.log.note(self.clock(), f"{self._news_bad} bad news datagrams dropped "
                                            f"(last: {error})", "warning")  # fmt: skip

    # -- supervision ----------------------------------------------------------------------

    async def supervise(self) -> None:
        loop = asyncio.get_running_loop()
        deadline = loop.time()
        ticks = 0
        while not self._done.is_set():
            now = self.clock()
            drone = self.tracks.get(self.options.bodies.drone)
            position = None if drone is None else drone.position
            error = self._tracking_error(now)
            statistics = self.link.statistics()
            verdict = self.monitor.update(
                SafetyInputs(
                    now=now,
                    flying=self.machine.phase in sm.FLYING or self.machine.phase is sm.Phase.HOLD,
                    last_mocap=self.last_mocap,
                    drone_position=position,
                    link_connected=statistics.connected,
                    link_lost=statistics.lost,
                    tracking_error_m=error,
                )
            )
            if verdict is not None:
                self.feed(sm.Safety(verdict))
            self.feed(sm.Tick(position))
            self._check_drift(now)
            self._check_landed(now, drone)
            if ticks % 10 == 0:
                self.log.link(statistics, now)
                if self.pose_latency:
                    p50, p99 = np.percentile(self.pose_latency, [50, 99])
                    self.log.timing("pose_out_p50", p50, now)
                    self.log.timing("pose_out_p99", p99, now)
                if self.options.status is not None:
                    self.options.status(self.status_line(now, error))
            ticks += 1
            deadline = max(deadline + SUPERVISE_PERIOD, loop.time())
            await asyncio.sleep(deadline - loop.time())

    def status_line(self, now: float, error: float | None) -> str:
        """One line: time, phase, hook tracking error, link and mocap health."""
        statistics = self.link.statistics()
        mocap = "—" if self.last_mocap is None else f"{1000 * (now - self.last_mocap):.0f} ms"
        tracking = "—" if error is None else f"{100 * error:.1f} cm"
        latency = statistics.latency
        return (
            f"{now - self.t0:7.2f} s  {self.machine.phase:<10}  hook error {tracking:>8}  "
            f"mocap age {mocap:>7}  link {'lost' if statistics.lost else 'ok'} "
            f"{'' if math.isnan(latency) else f'{latency:.0f} ms'}  "
            f"replans {self.machine.counters.replans_requested}"
        )

    # -- the run --------------------------------------------------------------------------

    def launch_worker(self) -> asyncio.Future:
        """Start the planning worker; the future of its planner's build time [s]."""
        options = self.options
        self._executor, built = self._start_worker(options.mission, options.compile_functions)
        return asyncio.wrap_future(built)

    def stop_worker(self) -> None:
        """Shut the planning worker down (:func:`~groundstation.worker.stop_worker`)."""
        stop_worker(self._executor)

    async def run(self) -> None:
        options = self.options
        natnet = natnet_config(options)
        warming = self.launch_worker()
        try:
            async with (
                open_link(options.drone_uri, **options.link_options) as link,
                NatNetClient(natnet, clock=self.clock) as mocap,
            ):
                self.link = link
                self.use_bodies(mocap.rigid_bodies)
                try:
                    await self._fly(mocap, warming)
                except BaseException:
                    await asyncio.shield(self._land_on_exit())
                    raise
        finally:
            self.stop_worker()

    async def _fly(self, mocap: NatNetClient, warming: asyncio.Future) -> None:
        async with asyncio.TaskGroup() as tasks:
            self._tasks = tasks
            loops = [tasks.create_task(self.mocap_in(mocap))]
            loops.append(tasks.create_task(self.telemetry_in()))
            if self.options.news_address is not None:
                loops.append(tasks.create_task(self.news_in(self.options.news_address)))
            try:
                build = await warming
                self.log.note(self.clock(), f"planner built in the worker in {build:.1f} s")
                async with asyncio.timeout(MOCAP_WAIT_S):
                    while self.options.bodies.drone not in self.tracks or self.rod is None:
                        await asyncio.sleep(0.02)
            except TimeoutError:
                self.feed(sm.Failure(f"the mocap did not track the drone and its rod in "
                                     f"{MOCAP_WAIT_S} s"))  # fmt: skip
            except BrokenProcessPool:
                self.feed(sm.Failure("the planning worker process could not start"))
            else:
                self.feed(sm.Connected())
                loops.append(tasks.create_task(self.supervise()))
            await self._done.wait()
            for task in loops + list(self._commands):
                task.cancel()

    async def _land_on_exit(self) -> None:
        """Land before leaving on a failure or cancellation, if the drone may be in the air."""
        phase = self.machine.phase
        if phase in (sm.Phase.CONNECT, sm.Phase.PREFLIGHT) or self.link is None:
            return
        if phase is not sm.Phase.DONE:
            self.log.note(self.clock(), f"station stopping in {phase}: landing", "warning")
        with contextlib.suppress(DriverError, TimeoutError):
            async with asyncio.timeout(2.0):
                await self.link.land()


def natnet_config(options: StationOptions) -> NatNetConfig:
    """The NatNet client's configuration for ``options``."""
    return NatNetConfig(
        server_address=options.natnet_server,
        local_address=options.natnet_local_address,
        command_port=options.natnet_command_port,
        data_port=options.natnet_data_port,
        multicast=options.natnet_multicast,
        multicast_group=options.natnet_multicast_group,
        stream_port=options.natnet_stream_port,
        required_bodies=options.bodies.required(),
        frame_timeout=0.25,
    )


async def run_mission(
    options: StationOptions, worker: WorkerFactory = start_worker, log_epoch_ns: int | None = None
) -> MissionSummary:
    """Fly ``options.mission`` through the real drivers and return how it went.

    ``worker`` builds the planning worker (a process of its own by default;
    :mod:`groundstation.campaign.lockstep` builds it in its own process first), and
    ``log_epoch_ns`` is the log's wall-clock time of station time 0 [ns] (None: the system's).

    Raises
    ------
    drivers.errors.LinkError
        If the drone or the motion capture cannot be reached (nothing has flown).
    """
    clock = asyncio.get_running_loop().time
    log = StationLog.open(options.log_path, options.log_metadata(__version__), log_epoch_ns, clock)
    station = Station(options, log, worker)
    live = None
    if options.rerun:
        from logs.errors import ViewerError
        from logs.rerun_view import LiveReview

        try:
            live = LiveReview(options.log_path)
        except ViewerError as error:  # the flight does not need the viewer
            logger.warning("%s; flying without the live view (review the log later)", error)
    try:
        await station.run()
    finally:
        await asyncio.shield(asyncio.to_thread(log.close))
        if live is not None:
            await asyncio.to_thread(live.close)
    return summarize(station, options.faults())
