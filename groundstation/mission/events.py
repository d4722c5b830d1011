"""The mission's vocabulary: the events the state machine takes, the actions it returns,
and the transitions it records (see :mod:`groundstation.mission.state_machine`).

Times are the station clock [s].
"""

import enum
import math
from dataclasses import dataclass

import numpy as np

from groundstation.mission.safety import SafetyVerdict


class Phase(enum.StrEnum):
    CONNECT = "connect"
    PREFLIGHT = "preflight"
    TAKEOFF = "takeoff"
    PLAN = "plan"
    UPLOAD = "upload"
    WAIT_START = "wait_start"
    TRACK = "track"
    CARRY = "carry"
    RELEASE = "release"
    HOLD = "hold"
    LAND = "land"
    DONE = "done"


FLYING = frozenset(
    {
        Phase.TAKEOFF,
        Phase.PLAN,
        Phase.UPLOAD,
        Phase.WAIT_START,
        Phase.TRACK,
        Phase.CARRY,
        Phase.RELEASE,
    }
)
"""Phases in which the drone is in the air and under the mission's control."""
BEFORE_GRASP = FLYING - {Phase.CARRY, Phase.RELEASE}
"""The flying phases in which the payload is still to be grasped."""


# -- events ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Connected:
    """Link and motion capture are up."""


@dataclass(frozen=True)
class PreflightChecked:
    """The preflight checks ran; ``problems`` says what failed (empty: all passed)."""

    problems: tuple[str, ...]


@dataclass(frozen=True)
class Tick:
    """Time passes; ``drone_position`` (3,) [m, world] is the latest estimate, if any."""

    drone_position: np.ndarray | None = None


@dataclass(frozen=True)
class PlanReady:
    """The pipeline finished plan ``plan_id``: predict, plan, gains, encode."""

    plan_id: int
    success: bool
    reason: str
    duration_s: float = math.nan
    grasp_time_s: float | None = None
    """Planned grasp [s, plan time]."""
    start_time: float | None = None
    """When the plan starts, if the pipeline chose a later start than asked [s]."""
    tail_offset_s: float | None = None
    """Where the plan's tail starts [s, plan time] when it flies in two parts, else None."""
    tail_pending: bool = False
    """The tail is still being made (the head flies borrowed gains): :class:`TailReady`
    says when it can go up."""


@dataclass(frozen=True)
class TailReady:
    """The worker made (or failed to make) the tail of plan ``plan_id`` whose head flies
    borrowed gains: its own gains and bundle."""

    plan_id: int
    success: bool
    reason: str = ""


@dataclass(frozen=True)
class Uploaded:
    """An upload ended; ``success`` if the drone verified the bytes."""

    plan_id: int
    slot: int
    success: bool
    reason: str = ""
    tail: bool = False
    """The upload was the plan's tail."""


@dataclass(frozen=True)
class StartAcknowledged:
    """The drone accepted (or refused) to fly ``slot`` from the stated time."""

    plan_id: int
    slot: int
    success: bool
    reason: str = ""
    tail: bool = False
    """The start was the plan's tail's."""


@dataclass(frozen=True)
class WorldChanged:
    """Terrain news, or the payload drifting from its forecast: reason to replan."""

    reason: str


@dataclass(frozen=True)
class GraspDetected:
    """The mocap shows the payload lifted with the hook since ``time`` [s]."""

    time: float


@dataclass(frozen=True)
class GraspMissed:
    """No grasp seen in the mocap some time after the planned one, seen at ``time`` [s]."""

    time: float


@dataclass(frozen=True)
class PayloadAfterMiss:
    """Where the payload is after a missed grasp, seen at ``time`` [s]: ``knocked`` says how
    it left its seat on the trailer (which makes another attempt pointless), or is None
    where it sits there upright and still."""

    time: float
    knocked: str | None


@dataclass(frozen=True)
class PayloadLeftTrailer:
    """Before the grasp, the payload left the UGV's trailer (it slid or fell off: nothing to
    grasp), seen at ``time`` [s]; ``how`` says where it is."""

    time: float
    how: str


@dataclass(frozen=True)
class PayloadDropped:
    """The payload, once on the hook, came off it while carried; seen at ``time`` [s]."""

    time: float


@dataclass(frozen=True)
class Released:
    """The release at the target is over: the payload set down and the hook backed out of
    its loop (``success``), or not, and why."""

    success: bool
    reason: str


@dataclass(frozen=True)
class Landed:
    """The drone is down."""


@dataclass(frozen=True)
class Safety:
    """The safety monitor's verdict changed."""

    verdict: SafetyVerdict


@dataclass(frozen=True)
class Failure:
    """Something the mission needs failed (a command, the worker); the mission ends."""

    reason: str


@dataclass(frozen=True)
class Interrupted:
    """The operator stopped the mission (Ctrl-C) or the station is shutting down."""

    reason: str = "interrupted"


Event = (
    Connected
    | PreflightChecked
    | Tick
    | PlanReady
    | Uploaded
    | StartAcknowledged
    | WorldChanged
    | GraspDetected
    | GraspMissed
    | PayloadAfterMiss
    | PayloadDropped
    | Released
    | Landed
    | Safety
    | Failure
    | Interrupted
)


# -- actions --------------------------------------------------------------------------------


@dataclass(frozen=True)
class RunPreflight:
    """Run the preflight checks and answer with :class:`PreflightChecked`."""


@dataclass(frozen=True)
class TakeOff:
    """Take off to the start pose."""

    duration_s: float


@dataclass(frozen=True)
class RequestPlan:
    """Predict, plan, compute gains and encode plan ``plan_id`` starting at ``start_time``.

    ``previous_plan_id`` is None for a cold plan; otherwise the plan to replan from on the
    shrinking horizon. ``from_flight`` says whether the drone flies the previous plan (start
    from its planned state at ``start_time``) or hovers (start from the measured state).
    """

    plan_id: int
    start_time: float
    previous_plan_id: int | None
    from_flight: bool
    reason: str
    new_attempt: bool = False
    """A new attempt at the grasp after a miss: a cold plan (a fresh choice of the grasp
    node) from the previous plan's state at ``start_time``, with the grasp window moved to
    open ``window_lead_s`` after it and close by ``grasp_by`` [s, station clock]."""
    window_lead_s: float = 0.0
    grasp_by: float = math.inf


@dataclass(frozen=True)
class Upload:
    """Upload plan ``plan_id`` (its ``tail``, or its whole or head bundle) into ``slot`` and
    verify it; answer with :class:`Uploaded`."""

    plan_id: int
    slot: int
    tail: bool = False


@dataclass(frozen=True)
class Start:
    """Tell the drone to fly ``slot`` from ``at_time``; answer with :class:`StartAcknowledged`."""

    plan_id: int
    slot: int
    at_time: float
    tail: bool = False


@dataclass(frozen=True)
class Land:
    reason: str


@dataclass(frozen=True)
class Release:
    """Set the payload down at the target, back the hook out of its loop, move clear."""


@dataclass(frozen=True)
class EmergencyStop:
    reason: str


@dataclass(frozen=True)
class Finish:
    """The mission is over; ``outcome`` says how."""

    outcome: str


Action = (
    RunPreflight | TakeOff | RequestPlan | Upload | Start | Release | Land | EmergencyStop | Finish
)


@dataclass(frozen=True)
class PlanSwitch:
    """The drone starts flying plan ``plan_id`` from ``slot`` at ``at`` [s]: ``kind``
    ``start`` (the plan flown first, from the hover; ``previous_plan_id`` None), ``replan``
    (in the place of plan ``previous_plan_id``) or ``tail`` (the plan's tail in its head's
    place; ``previous_plan_id`` is the plan itself)."""

    kind: str
    plan_id: int
    previous_plan_id: int | None
    slot: int
    at: float


@dataclass(frozen=True)
class Transition:
    """A phase change (or a note inside a phase, a plan switch among them) and why."""

    time: float
    from_phase: Phase
    to_phase: Phase
    reason: str
    level: str = "info"
    """``info``, ``warning`` or ``error``."""
    switch: PlanSwitch | None = None
    """The plan switch the transition reports, if it reports one."""


@dataclass(frozen=True)
class FlownPlan:
    """A plan the drone has accepted."""

    plan_id: int
    slot: int
    start_time: float
    duration_s: float
    grasp_time_s: float | None
    requested_at: float = math.nan
    """When the station asked for this plan [s, station clock]: for a replan, when the
    deviation it answers was measured."""
    tail_offset_s: float | None = None
    """Where the plan's tail starts [s, plan time] (flown in two parts), else None."""

    @property
    def end_time(self) -> float:
        return self.start_time + self.duration_s

    @property
    def grasp_at(self) -> float | None:
        """The planned grasp [s, station clock]."""
        return None if self.grasp_time_s is None else self.start_time + self.grasp_time_s
