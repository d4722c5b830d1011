"""``groundstation mission --dry-run``: the link, the mocap and one plan checked; no take-off.

A dry run does what a mission does before its take-off and says what it found, through the
station's own code (:class:`~groundstation.station.Station`):

1. it opens the drone link and asks what answers
   (:meth:`~drivers.link.DroneLink.identify`: the Crazyflie mission app's VERSION, a MAVLink
   vehicle's heartbeat);
2. it connects to the NatNet server without requiring any body and watches the frames for
   :data:`LISTEN_S`, through the station's trackers as in a flight: every configured body
   (name or streaming id) must be defined in the model description and tracked in the
   frames; positions are the world's, after the up axis's conversion;
3. it runs the station's preflight checks
   (:meth:`~groundstation.station.Station.preflight_problems`: the drone within reach of its
   start pose, the start inside the geofence, the link up, the battery);
4. it plans the mission once from the measured state in the planning worker
   (:meth:`~groundstation.mission.commands.StationCommands.plan_once`: predict, plan, LQR,
   bundle), the first plan the mission would fly; nothing is uploaded.

It never arms, takes off, uploads or starts anything; while it watches, the drone gets the
mocap's poses of itself and its rod, as before a mission's take-off. A failed step does not
stop the others (a link that does not open still leaves the mocap to check). The
:class:`DryRunReport` is a table of the bodies and a line for the link, the mocap and the
plan, then the problems; ``groundstation mission --dry-run`` exits 0 if there are none, 1
otherwise. No log is kept (the station's is written to a temporary directory and deleted).
"""

import asyncio
import contextlib
import dataclasses
import json
import math
import tempfile
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, replace
from pathlib import Path

from drivers.errors import DriverError, LinkError
from drivers.link import open_link
from drivers.natnet import NatNetClient
from groundstation import __version__
from groundstation.config.mocap_axes import BodyNames, BodySelector, UpAxis, body_name, describe
from groundstation.mission.logbook import StationLog
from groundstation.mission.options import StationOptions
from groundstation.station import Station, WorkerFactory, natnet_config
from groundstation.worker import start_worker

LISTEN_S = 2.0
"""How long the dry run watches the mocap's frames [s]."""
GROUND_Z_M = (-0.2, 0.6)
"""No body may be tracked below the first height [m, world z], and the UGV's (car,
trailer, dolly, payload) not above the second: on the ground. A body elsewhere is most
likely read with the wrong up axis."""
ARENA_MARGIN_M = 0.5
"""How far outside the mission's arena in x, y a tracked body may be [m]."""
FRAME_TIMEOUT_S = 2.0
"""Silence of the mocap after which the dry run stops waiting for frames [s]."""


@dataclass(frozen=True)
class BodyCheck:
    """What the mocap showed of one configured rigid body."""

    role: str
    """drone, rod, ugv, trailer, payload or dolly."""
    selector: BodySelector
    """As configured: a streaming name or id."""
    name: str | None
    """Its streaming name in the model description; None if Motive defines no such body."""
    body_id: int | None
    tracked: int
    """Frames in which it was tracked."""
    frames: int
    """Frames watched."""
    position: tuple[float, float, float] | None
    """Its last tracked position [m, world frame], or None."""

    def problem(self, arena, up: UpAxis) -> str | None:
        """Why this body cannot be flown with, or None: not defined, not tracked, off the
        ground (the UGV's bodies) or outside the ``arena`` (an
        :class:`~groundstation.config.mission_schema.ArenaSpec`) in x, y; ``up`` is the up axis
        the mocap is read with."""
        if self.name is None:
            return f"{self.role}: Motive defines no rigid body {describe(self.selector)}"
        if not self.tracked:
            return f"{self.role}: {self.name!r} is defined but was not tracked in any frame"
        x, y, z = self.position
        axis = f"this run reads the mocap {up.value.upper()} up; is Motive's up axis right?"
        lo, hi = GROUND_Z_M
        if z < lo:
            return f"{self.role}: {self.name!r} is at z = {z:.2f} m, below the floor ({axis})"
        if self.role in ("ugv", "trailer", "payload", "dolly") and z > hi:
            return f"{self.role}: {self.name!r} is at z = {z:.2f} m, not on the ground ({axis})"
        outside = any(
            not low - ARENA_MARGIN_M <= value <= high + ARENA_MARGIN_M
            for value, low, high in zip((x, y), arena.min_m, arena.max_m, strict=False)
        )
        if outside:
            return (
                f"{self.role}: {self.name!r} at ({x:.2f}, {y:.2f}) m is outside the arena ({axis})"
            )
        return None


@dataclass(frozen=True)
class DryRunReport:
    """What a dry run found (module docstring)."""

    bodies: tuple[BodyCheck, ...]
    link: str
    """What answered on the link, or why nothing did."""
    mocap: str
    """Who streams, how, at what rate, which axis is up; or why nothing streams."""
    plan: str
    """The plan made, or why none was."""
    problems: tuple[str, ...]
    """Everything that forbids a take-off; empty if the station could fly."""
    defined: tuple[str, ...] = ()
    """The rigid bodies Motive defines, as ``'name' (id N)``."""

    @property
    def ok(self) -> bool:
        """Whether nothing forbids a take-off."""
        return not self.problems

    def to_json(self) -> str:
        """The report as one line of JSON (``mission --dry-run --json``), with ``ok``."""
        return json.dumps({"ok": self.ok, **dataclasses.asdict(self)})

    def table(self) -> str:
        """The report for people: the bodies' table, then link, mocap, plan and problems."""
        rows = [("body", "Motive", "tracked", "position [m, world]")]
        for body in self.bodies:
            motive = "not defined" if body.name is None else f"{body.name!r} (id {body.body_id})"
            if isinstance(body.selector, int) and body.name is not None:
                motive = f"id {body.selector} → {body.name!r}"
            tracked = f"{'yes' if body.tracked else 'no'} {body.tracked}/{body.frames}"
            where = "—" if body.position is None else "(" + ", ".join(
                f"{v:+.3f}" for v in body.position) + ")"  # fmt: skip
            rows.append((body.role, motive, tracked, where))
        widths = [max(len(row[i]) for row in rows) for i in range(3)]
        lines = [
            "  ".join(f"{cell:<{width}}" for cell, width in zip(row[:3], widths, strict=True))
            + "  "
            + row[3]
            for row in rows
        ]
        lines += [f"link      {self.link}", f"mocap     {self.mocap}"]
        if self.defined:
            lines.append(f"defined   {', '.join(self.defined)}")
        lines.append(f"plan      {self.plan}")
        if self.ok:
            lines.append("result    ready: everything a flight needs is there (nothing flew)")
        else:
            lines.append(f"result    NOT ready, {len(self.problems)} problem(s) (nothing flew):")
            lines += [f"  - {problem}" for problem in self.problems]
        return "\n".join(lines)


async def dry_run(
    options: StationOptions, worker: WorkerFactory = start_worker, listen_s: float = LISTEN_S
) -> DryRunReport:
    """Check everything ``options`` would fly with, and fly nothing (module docstring).

    Never raises for what it checks (a link or a mocap that cannot be reached, bodies
    missing, no plan): those are the report's problems.
    """
    clock = asyncio.get_running_loop().time
    with tempfile.TemporaryDirectory(prefix="hookgrasp-dry-run-") as scratch:
        options = replace(options, log_path=Path(scratch) / "dry_run.mcap", rerun=False)
        log = StationLog.open(options.log_path, options.log_metadata(__version__), clock=clock)
        try:
            return await _check(Station(options, log, worker), listen_s)
        finally:
            await asyncio.to_thread(log.close)


def _say(station: Station, text: str) -> None:
    if station.options.status is not None:
        station.options.status(f"dry run: {text}")


async def _check(station: Station, listen_s: float) -> DryRunReport:
    options = station.options
    problems: list[str] = []
    warming = station.launch_worker()
    try:
        async with contextlib.AsyncExitStack() as stack:
            _say(station, f"connecting to the drone at {options.drone_uri}")
            link_said = await _open_link(station, stack, problems)
            _say(station, f"connecting to NatNet at {options.natnet_server}")
            mocap, mocap_said = await _open_mocap(station, stack, problems)
            if station.link is not None:  # the battery, for the preflight checks
                stack.push_async_callback(_cancel, asyncio.create_task(station.telemetry_in()))
            bodies, defined = (), ()
            if mocap is not None:
                _say(station, f"watching the mocap for {listen_s:g} s")
                bodies, frames = await _watch(station, mocap, listen_s, problems)
                defined = tuple(
                    f"{name!r} (id {body_id})"
                    for name, body_id in sorted(mocap.rigid_bodies.items(), key=lambda i: i[1])
                )
                rate = mocap.statistics().rate
                mocap_said += f", {frames} frames" + (f" at {rate:.0f} Hz" if rate else "")
                arena, up = options.mission.arena, options.up_axis
                problems += [p for p in (body.problem(arena, up) for body in bodies) if p]
            if station.link is not None and mocap is not None:
                problems += [
                    p for p in station.preflight_problems() if not p.startswith("mocap does")
                ]
            plan_said = await _plan(station, warming, bodies, problems)
    finally:
        station.stop_worker()
    return DryRunReport(bodies, link_said, mocap_said, plan_said, tuple(problems), defined)


async def _cancel(task: asyncio.Task) -> None:
    task.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await task


async def _open_link(station: Station, stack, problems: list[str]) -> str:
    """Open the drone link into ``stack`` (``station.link``) and ask what answers."""
    options = station.options
    try:
        station.link = await stack.enter_async_context(
            open_link(options.drone_uri, **options.link_options)
        )
    except DriverError as error:
        problems.append(f"link: {error}")
        return f"not connected ({options.drone_uri})"
    try:
        return f"{await station.link.identify()} ({options.drone_uri})"
    except DriverError as error:
        problems.append(f"link: {error}")
        return f"connected, but: {error}"


async def _open_mocap(station: Station, stack, problems: list[str]):
    """The NatNet client (None if it cannot connect) and a line about the server."""
    options = station.options
    config = replace(natnet_config(options), required_bodies=(), frame_timeout=FRAME_TIMEOUT_S)
    mode = "multicast" if config.multicast else "unicast"
    where = f"{config.server_address}:{config.command_port}, {mode} on {config.local_address}"
    try:
        mocap = await stack.enter_async_context(NatNetClient(config, clock=station.clock))
    except DriverError as error:
        problems.append(f"mocap: {error}")
        return None, f"not connected ({where})"
    info = mocap.server_info
    said = (
        f"{info.application_name} {info.application_version}, NatNet "
        f"{info.natnet_version} at {where}, {options.up_axis.value.upper()} up"
    )
    if info.multicast != config.multicast:
        said += f" (the server says it streams {'multicast' if info.multicast else 'unicast'})"
    return mocap, said


async def _watch(station: Station, mocap: NatNetClient, listen_s: float, problems: list[str]):
    """Feed the station ``listen_s`` of frames; each configured body's check, and the frames."""
    seen: dict[str, int] = {}
    last: dict[str, tuple[float, float, float]] = {}
    frames = 0
    end = station.clock() + listen_s
    defined = mocap.rigid_bodies
    configured: BodyNames = station.options.bodies
    station.use_bodies(defined)
    try:
        async with contextlib.aclosing(mocap.frames()) as stream:
            async for frame in stream:
                world = station.to_world(frame)
                station.on_frame(world)
                frames += 1
                for name, pose in world.bodies.items():
                    if pose.tracking_valid:
                        seen[name] = seen.get(name, 0) + 1
                        last[name] = tuple(float(v) for v in pose.position)
                if station.clock() >= end:
                    break
    except LinkError as error:
        problems.append(f"mocap: {error}")
    checks = []
    for role in BodyNames.ROLES:
        selector = getattr(configured, role)
        if selector is None:
            continue
        name = body_name(selector, defined)
        checks.append(
            BodyCheck(
                role, selector, name,
                None if name is None else defined[name], seen.get(name, 0), frames,
                last.get(name),
            )
        )  # fmt: skip
    return tuple(checks), frames


async def _plan(station: Station, warming, bodies, problems: list[str]) -> str:
    """Plan once from the measured state, if the UGV's bodies are tracked; what came of it."""
    ugv = ("ugv", "trailer", "payload")
    untracked = [body.role for body in bodies if body.role in ugv and not body.tracked]
    if not bodies or untracked:
        return f"not planned: {', '.join(untracked) or 'the UGV'} not tracked"
    try:
        _say(station, "building the planner in the worker")
        build = await warming
        _say(station, "planning once from the measured state")
        outcome = await station.plan_once()
    except BrokenProcessPool:
        problems.append("plan: the planning worker process died")
        return "no plan: the worker died"
    if not outcome.success:
        problems.append(f"plan: {outcome.reason}")
        return f"no plan: {outcome.reason}"
    stages = ", ".join(f"{stage} {seconds:.2f} s" for stage, seconds in outcome.timings.items())
    grasp = "no grasp" if outcome.grasp_time_s is None else f"grasp at {outcome.grasp_time_s:.2f} s"
    ahead = outcome.start_time - station.clock()
    duration = "" if math.isnan(outcome.duration_s) else f" of {outcome.duration_s:.2f} s"
    return (
        f"plan 1: {grasp}{duration}, would start in {ahead:.1f} s; {len(outcome.bundle)} "
        f"bytes to upload; {stages} (planner built in {build:.1f} s)"
    )
