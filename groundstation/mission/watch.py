"""The station's watch over the flying plan, on every mocap frame and supervising tick.

The hook (rod end) and its cup from the drone and rod tracks; the grasp seen in the mocap and
the missed grasp; the cup against the loop at the planned grasp
(:mod:`groundstation.mission.miss`); terminal guidance's reference shifts
(:mod:`groundstation.mission.guidance`); the hook's tracking error against its plan; the
payload's drift from the flying plan's forecast; the landing; the delivery error. What it
finds goes to the state machine as events, to the link as shifts and to the log.
"""

import asyncio
import math

import numpy as np

from groundstation.estimate.tracks import BodyTrack, GraspWatch, grasp_step, ring_centre
from groundstation.geometry import (
    hook_cup_position,
    hook_position,
    roll_pitch_yaw,
    rotation_matrix,
)
from groundstation.loop_forecast import LoopForecast, LoopJob, run_loop_job
from groundstation.mission import guidance
from groundstation.mission import state_machine as sm
from groundstation.mission.miss import LoopMiss, MissRecorder
from groundstation.plan.problem import GraspTask
from groundstation.plan_jobs import PlanOutcome

MISS_DELAY_S = 0.1
"""The miss at the planned grasp is read this long after it [s]: the frames exposed around
it have arrived by then."""


DROP_DISTANCE_M = 0.15
"""A carried payload whose loop is this far from the hook's cup is off the hook [m] (carried,
the loop hangs in the cup)..."""
DROP_HOLD_S = 0.3
"""... once it stays off this long [s]; the drone is then told it carries nothing, and lands."""
RELOAD_S = 1.0
"""A grasp seen after the miss test gave up (the payload lifted late): the drone is told
every shift period for this long that the payload is on the hook after all, so a lost
packet does not leave it flying the hook alone's thrust under the payload [s]. On a class
campaign three such runs ended with the payload dropped or the landing not
confirmed."""


SEAT_TOLERANCE_M = 0.15
"""A payload this far from its seat on the trailer [m] (off the bed: the J's stem pushes
it along 5–10 cm in a miss) ...
"""
UPRIGHT_TOLERANCE_RAD = math.radians(15.0)
"""... or tilted this much against the trailer [rad] ..."""
SLIDING_M_S = 0.1
"""... or moving this fast against it [m/s] ...
"""
SETTLE_S = 1.0
"""... this long after a missed grasp was knocked by it (it may still rock, slide or fall
off, where the twin cannot follow it): no other attempt [s]."""
LEFT_TRAILER_M = 0.3
"""Before any grasp, a payload this far from its seat and from the hook's cup [m] is off the
trailer (the plate is 0.5 × 0.3 m): on the class campaign a light payload at 0.7–1.0 m/s
over rough terrain slid off and lay on the ground, and the plans went on chasing it there.
Near the cup it is on its way up the hook, before the mocap shows a grasp (five runs of
the class campaign were taken for lost that way) ...
"""
LEFT_HOLD_S = 0.3
"""... once it stays that far this long [s]; the mission then lands: nothing to grasp."""


class PlanWatch:
    """Mixed into :class:`groundstation.station.Station`, whose tracks, machine, plans,
    options, link and log it reads; its own state is made by :meth:`_init_watch`."""

    def _init_watch(self) -> None:
        self.grasp = GraspWatch()
        self.payload_rest_height: float | None = None
        self.payload_seat: np.ndarray | None = None
        self.hook_error_at_grasp: float | None = None
        self.miss_at_grasp: LoopMiss | None = None
        """The cup against the loop at the planned grasp, in the loop's frame."""
        self.planned_grasp_at: float | None = None
        """The station time of the flown plan's planned grasp, where the miss was taken [s]."""
        self._miss = MissRecorder()
        self.delivery_error: float | None = None
        self._landed_since: float | None = None
        self._last_drift = -math.inf
        self._tracked_exposure = -math.inf
        """The exposure of the last drone pose whose tracking error was logged [s]."""
        self._grasp_checked: int | None = None
        """The attempt at the grasp whose miss distance was taken."""
        self._off_hook_since: float | None = None
        self._last_shift = -math.inf
        self._shift = (0, np.zeros(3), False)
        """(plan id, shift [m], unloaded) last sent."""
        self._reload_until: float | None = None
        """Until when the drone is told the payload is on the hook after all [s]: a grasp
        seen after the miss test gave up (:data:`RELOAD_S`)."""
        self._after_miss_told: float | None = None
        """The miss whose aftermath the machine was told (:meth:`_watch_after_miss`)."""
        self._off_trailer_since: float | None = None
        """Since when the payload is farther than :data:`LEFT_TRAILER_M` from its seat and
        the hook's cup [s] (:meth:`_watch_trailer`)."""
        self._guidance = guidance.GuidanceState(0)
        """What terminal guidance has asked of the flying plan."""
        self._loop_forecast: LoopForecast | None = None
        """The loop's latest fresh forecast (:mod:`groundstation.loop_forecast`)."""
        self._disbelieved: LoopForecast | None = None
        """The last fresh forecast found unbelievable (noted once)."""
        self._loop_asked_at = -math.inf
        self._loop_in_flight = False
        self.shift_reactions: list[float] = []
        """Per guidance shift sent: from the measurement its fresh forecast started from
        to the shift at the drone (sent, plus half the link's round trip) [s]."""

    def hook(self) -> np.ndarray:
        """The hook's position from the drone and rod tracks [m, world]."""
        drone = self.tracks[self.options.bodies.drone]
        return hook_position(drone.position, self.rod.angles, self.model.params.hook.length)

    def hook_cup(self) -> np.ndarray:
        """Where the hook's cup is (the point that enters the loop) [m, world]."""
        drone = self.tracks[self.options.bodies.drone]
        yaw = roll_pitch_yaw(drone.quaternion_xyzw, "xyzw")[2]
        return hook_cup_position(self.hook(), self.rod.angles, yaw, GraspTask.hook_cup_m)

    def _watch_frame(self, now: float, exposed: float) -> None:
        """One mocap frame, received at ``now`` and exposed at ``exposed`` [s]: the grasp, the
        miss, a dropped payload, guidance; the hook's cup computed once for all four."""
        payload = self.tracks.get(self.options.bodies.payload)
        if payload is None or self.rod is None or self.options.bodies.drone not in self.tracks:
            return
        cup = self.hook_cup()
        self._watch_grasp(now, cup, payload)
        self._record_miss(exposed, cup, payload)
        if self._payload_dropped(now, cup, payload):
            self._send_shift(self._shift[1], True, now)  # carry nothing, before the landing
            self.feed(sm.PayloadDropped(now))
            return
        self._guide(now, cup, payload)
        self._watch_after_miss(now, payload)
        self._watch_trailer(now, cup, payload)

    def _watch_grasp(self, now: float, cup: np.ndarray, payload: BodyTrack) -> None:
        names = self.options.bodies
        trailer = self.tracks.get(names.trailer)
        if self.payload_rest_height is None:
            self.payload_rest_height = float(payload.position[2])
            if trailer is not None:  # the payload's seat, in the trailer's frame
                self.payload_seat = rotation_matrix(trailer.quaternion_xyzw, "xyzw").T @ (
                    payload.position - trailer.position
                )
        seat = self._seat(trailer)
        drone = self.tracks[names.drone]
        self.grasp = grasp_step(self.grasp, now, cup, drone.velocity, payload,
                                self.payload_rest_height, self.options.grasp, seat)  # fmt: skip
        if self.grasp.grasped_at is not None and self.machine.grasped_at is None:
            self.feed(sm.GraspDetected(self.grasp.grasped_at))

    def _record_miss(self, t: float, cup: np.ndarray, payload: BodyTrack) -> None:
        """Keep the frames around the planned grasp (:mod:`groundstation.mission.miss`)."""
        active = self.machine.active
        grasp_at = None if active is None else active.grasp_at
        if grasp_at is None or abs(t - grasp_at) > self._miss.span_s:
            return
        self._miss.add(
            t, cup, ring_centre(payload), rotation_matrix(payload.quaternion_xyzw, "xyzw")
        )

    def _guide(self, now: float, cup: np.ndarray, payload: BodyTrack) -> None:
        """Terminal guidance and the missed grasp (:mod:`groundstation.mission.guidance`)."""
        settings = self.options.guidance
        active = self.machine.active
        if (
            now - self._last_shift < settings.period_s
            or self.machine.phase not in (sm.Phase.TRACK, sm.Phase.CARRY)
            or active is None
            or active.grasp_time_s is None
            or now < active.start_time
            or active.plan_id not in self.outcomes
        ):
            return
        tau, grasp = now - active.start_time, active.grasp_time_s
        grasped = self.machine.grasped_at is not None
        if self.machine.missed_at is None:
            reach = np.linalg.norm(cup - ring_centre(payload))
            far = bool(reach > self.options.grasp.capture_distance_m)
            if guidance.grasp_missed(tau, grasp, grasped, far, settings):
                self.feed(sm.GraspMissed(now))
        missed = self.machine.missed_at is not None and not grasped  # a late grasp undoes it
        if self.machine.missed_at is not None and grasped and self._reload_until is None:
            self._reload_until = now + RELOAD_S
        reload = self._reload_until is not None and now < self._reload_until
        plan_id, shift, _ = self._shift
        if plan_id != active.plan_id:
            shift = np.zeros(3)
        outcome = self.outcomes[active.plan_id]
        asked = None
        if (
            guidance.in_window(tau, grasp, settings)
            and not grasped
            and outcome.shift_response is not None
        ):
            self._ask_loop_forecast(now, active)
            fresh = self._loop_forecast
            if (
                fresh is None
                or fresh.plan_id != active.plan_id
                or fresh.forecast is None
                or now - fresh.measured_at > settings.forecast_age_s
            ):
                return
            state = self._guidance
            if state.plan_id != active.plan_id:
                state = guidance.GuidanceState(active.plan_id)
            displacement = guidance.predicted_displacement(
                fresh.forecast, fresh.measured_at, outcome.forecast, active.start_time, grasp,
                settings,
            )  # fmt: skip
            if displacement is None:
                self._disbelieve(fresh)
                return
            asked = guidance.next_shift(
                state, outcome.shift_response, grasp - tau, displacement,
                now - self._last_shift, settings,
            )  # fmt: skip
            shift = asked.asked
        elif not missed and not reload:
            return  # nothing to correct, and the drone knows what it carries
        if self._send_shift(shift, missed, now, asked) and asked is not None:
            self._guidance = asked
            one_way = self.link.statistics().one_way_s
            self.shift_reactions.append(now + one_way - self._loop_forecast.measured_at)

    def _seat(self, trailer: BodyTrack | None) -> np.ndarray | None:
        """Where the payload's seat on the trailer is now [m, world], None before it is known."""
        if trailer is None or self.payload_seat is None:
            return None
        return (
            trailer.position + rotation_matrix(trailer.quaternion_xyzw, "xyzw") @ self.payload_seat
        )

    def _watch_after_miss(self, now: float, payload: BodyTrack) -> None:
        """After a missed grasp, tell the machine once where the payload is: as soon as it
        sits still on its seat, or how it is knocked :data:`SETTLE_S` after the miss."""
        missed = self.machine.missed_at
        if missed is None or self._after_miss_told == missed:
            return
        knocked = self._payload_knocked(payload)
        if knocked is None or now - missed >= SETTLE_S:
            self._after_miss_told = missed
            self.feed(sm.PayloadAfterMiss(now, knocked))

    def _seat_offsets(self, payload: BodyTrack) -> tuple[float, float, float] | None:
        """The payload against its seat on the trailer: (distance [m], tilt [rad], speed [m/s],
        the seat's velocity taken with the trailer's rotation); None before both are known."""
        trailer = self.tracks.get(self.options.bodies.trailer)
        seat = self._seat(trailer)
        if seat is None:
            return None
        frame = rotation_matrix(trailer.quaternion_xyzw, "xyzw")
        up = rotation_matrix(payload.quaternion_xyzw, "xyzw")[:, 2]
        tilt = math.acos(float(np.clip(up @ frame[:, 2], -1.0, 1.0)))
        off = float(np.linalg.norm(payload.position - seat))
        seat_velocity = trailer.velocity + np.cross(
            trailer.angular_velocity, seat - trailer.position
        )
        return off, tilt, float(np.linalg.norm(payload.velocity - seat_velocity))

    def _payload_knocked(self, payload: BodyTrack) -> str | None:
        """How the payload left its seat on the trailer (beyond :data:`SEAT_TOLERANCE_M`,
        :data:`UPRIGHT_TOLERANCE_RAD` or :data:`SLIDING_M_S`), or None where it still sits
        there upright and still."""
        offsets = self._seat_offsets(payload)
        if offsets is None:
            return "the trailer is not tracked"
        off, tilt, sliding = offsets
        if off <= SEAT_TOLERANCE_M and tilt <= UPRIGHT_TOLERANCE_RAD and sliding <= SLIDING_M_S:
            return None
        return (
            f"the payload is {100 * off:.1f} cm from its seat on the trailer, tilted "
            f"{math.degrees(tilt):.0f}° and moving at {sliding:.2f} m/s against it"
        )

    def _watch_trailer(self, now: float, cup: np.ndarray, payload: BodyTrack) -> None:
        """Before any grasp or miss, tell the machine once the payload has been farther than
        :data:`LEFT_TRAILER_M` from its seat, and from the hook's cup, for
        :data:`LEFT_HOLD_S` (near the cup it is being lifted: a grasp the mocap has yet to
        show)."""
        machine = self.machine
        if (
            machine.grasped_at is not None
            or machine.missed_at is not None
            or machine.left_trailer_at is not None
            or machine.phase not in sm.BEFORE_GRASP
        ):  # the machine's state first: this runs on every mocap frame
            self._off_trailer_since = None
            return
        offsets = self._seat_offsets(payload)
        reach = float(np.linalg.norm(cup - ring_centre(payload)))
        if offsets is None or offsets[0] <= LEFT_TRAILER_M or reach <= LEFT_TRAILER_M:
            self._off_trailer_since = None
            return
        if self._off_trailer_since is None:
            self._off_trailer_since = now
        if now - self._off_trailer_since >= LEFT_HOLD_S:
            off, tilt, _ = offsets
            how = (f"{100 * off:.0f} cm from its seat, tilted {math.degrees(tilt):.0f}°; the "
                   f"hook's cup {100 * reach:.0f} cm from its loop")  # fmt: skip
            self.feed(sm.PayloadLeftTrailer(self._off_trailer_since, how))

    def _disbelieve(self, fresh: LoopForecast) -> None:
        """Note once that a fresh forecast of the loop is not used (its twin diverged)."""
        if self._disbelieved is fresh:
            return
        self._disbelieved = fresh
        reason = (f"loop forecast for plan {fresh.plan_id} measured at "
                  f"{self.machine.clock_text(fresh.measured_at)} "
                  f"not used: more than {100 * self.options.guidance.believable_m:.0f} cm from "
                  f"the plan's forecast at the grasp")  # fmt: skip
        self.log.note(self.clock(), reason, "warning")

    def _ask_loop_forecast(self, now: float, active) -> None:
        """Ask the worker for the loop's fresh forecast to the flying plan's grasp, unless
        one is on its way or the last was asked less than ``forecast_period_s`` ago."""
        settings = self.options.guidance
        if self._loop_in_flight or now - self._loop_asked_at < settings.forecast_period_s:
            return
        try:
            snapshot = self.ugv_snapshot()
        except KeyError:
            return
        until = active.start_time + active.grasp_time_s + settings.period_s
        job = LoopJob(plan_id=active.plan_id, until=until, **snapshot)
        self._loop_asked_at, self._loop_in_flight = now, True
        self._command(self._forecast_loop(job))

    async def _forecast_loop(self, job: LoopJob) -> None:
        try:
            loop = asyncio.get_running_loop()
            result = await loop.run_in_executor(self._executor, run_loop_job, job)
        finally:
            self._loop_in_flight = False
        self._loop_forecast = result
        if result.forecast is None:
            reason = f"loop forecast for plan {job.plan_id} failed: {result.reason}"
            self.log.note(self.clock(), reason, "warning")
        self.log.loop_forecast(result)

    def _send_shift(
        self,
        shift: np.ndarray,
        unloaded: bool,
        now: float,
        aimed: guidance.GuidanceState | None = None,
    ) -> bool:
        """A shift of the flying plan (and whether it carries nothing) to the drone, logged
        with guidance's aim (``aimed``) when it asked it; whether the link took it."""
        plan_id = self.machine.active.plan_id
        if not self.link.send_shift(plan_id, shift, unloaded):
            return False
        self._last_shift = now
        self._shift = (plan_id, shift, unloaded)
        if aimed is None:
            self.log.shift(plan_id, shift, unloaded, now)
        else:
            self.log.shift(plan_id, shift, unloaded, now, aimed.goal, aimed.committed)
        return True

    def _payload_dropped(self, now: float, cup: np.ndarray, payload: BodyTrack) -> bool:
        """Whether the carried payload has been off the hook (its loop farther than
        :data:`DROP_DISTANCE_M` from the cup) for :data:`DROP_HOLD_S`."""
        if self.machine.phase is not sm.Phase.CARRY or self.machine.active is None:
            return False
        if np.linalg.norm(cup - ring_centre(payload)) <= DROP_DISTANCE_M:
            self._off_hook_since = None
            return False
        if self._off_hook_since is None:
            self._off_hook_since = now
        return now - self._off_hook_since >= DROP_HOLD_S

    def _active(self, now: float) -> tuple[PlanOutcome, float] | None:
        active = self.machine.active
        if active is None or now < active.start_time or active.plan_id not in self.outcomes:
            return None
        return self.outcomes[active.plan_id], now - active.start_time

    def _tracking_error(self, now: float) -> float | None:
        """Measured hook vs the reference's hook [m] at the drone pose's exposure, not
        ``now``: the pose is a mocap latency and up to a frame old, which at 1 m/s would read
        as 1–2 cm of lag that is not there. The reference is the plan moved by the shift
        asked of it (guidance's, up to ``GuidanceSettings.limit_m`` per axis: the safety limit
        is on what the drone does against what it was told). Logs the error against the plan
        itself at that instant, and the error at the planned grasp."""
        drone = self.tracks.get(self.options.bodies.drone)
        if drone is None or self.rod is None or self.machine.phase not in (
            sm.Phase.TRACK, sm.Phase.CARRY, sm.Phase.HOLD
        ):  # fmt: skip
            return None
        flown = self._active(drone.time)  # the plan at the pose's exposure, if it had begun
        if flown is None:
            return None
        outcome, tau = flown
        planned = np.array([np.interp(tau, outcome.times, c) for c in outcome.hook_path.T])
        hook = self.hook()
        if drone.time > self._tracked_exposure:  # a pose not yet logged (no frame: none)
            self._tracked_exposure = drone.time
            self.log.tracking(float(np.linalg.norm(hook - planned)), hook - planned, drone.time)
        shifted_plan, shift, _ = self._shift
        if shifted_plan == self.machine.active.plan_id:
            planned = planned + shift
        error = float(np.linalg.norm(hook - planned))
        active = self.machine.active
        grasp_at = active.grasp_at
        attempt = self.machine.attempt
        if (
            grasp_at is not None
            and now >= grasp_at + MISS_DELAY_S
            and self._grasp_checked != attempt
        ):
            miss = self._miss.at(grasp_at)  # the cup, what the plan brings to the ring
            if miss is not None:  # each attempt's own; the summary keeps the last
                self._grasp_checked = attempt
                self.miss_at_grasp, self.hook_error_at_grasp = miss, miss.distance
                self.planned_grasp_at = grasp_at
                self.log.note(now, f"plan {active.plan_id}: hook's cup {100 * miss.distance:.1f} "
                                   f"cm from the payload's ring at the planned grasp (along "
                                   f"{100 * miss.along:+.1f}, across {100 * miss.across:+.1f}, "
                                   f"up {100 * miss.up:+.1f} cm)")  # fmt: skip
        return error

    def _check_drift(self, now: float) -> None:
        """Replan when the payload left the flying plan's forecast; not while a replan is on
        its way (it answers a newer measurement than that forecast, and it will fly), nor
        once the planned grasp has passed (grasped, missed, or being seen)."""
        flown = self._active(now)
        payload = self.tracks.get(self.options.bodies.payload)
        grasp_at = None if self.machine.active is None else self.machine.active.grasp_at
        if (
            flown is None
            or payload is None
            or grasp_at is None
            or now > grasp_at
            or self.machine.replanning
        ):
            return
        outcome, tau = flown
        forecast = outcome.forecast
        expected = np.array([np.interp(tau, forecast.times, c) for c in forecast.position.T])
        drift = float(np.linalg.norm(ring_centre(payload) - expected))
        if drift > self.options.drift_threshold_m and now - self._last_drift > 2.0:
            self._last_drift = now
            self.feed(sm.WorldChanged(f"payload {100 * drift:.1f} cm from its forecast"))

    def _check_landed(self, now: float, drone: BodyTrack | None) -> None:
        if self.machine.phase is not sm.Phase.LAND or drone is None:
            self._landed_since = None
            return
        down = self.rod is not None and self.hook()[2] < self.options.landed_height_m
        still = np.linalg.norm(drone.velocity) < 0.1 and now - drone.time < 0.2
        if not (down and still):
            self._landed_since = None
        elif self._landed_since is None:
            self._landed_since = now
        elif now - self._landed_since > 0.5:
            self.feed(sm.Landed())

    def _measure_delivery(self) -> None:
        payload = self.tracks.get(self.options.bodies.payload)
        if payload is None or self.machine.grasped_at is None:
            return
        # The plan holds the hook's rod end at the target (r_L,f, paper Sec. III-B); the
        # payload hangs below it (about 10 cm for the ring), so it is judged across the ground.
        target = np.asarray(self.options.mission.target.position_m)
        self.delivery_error = float(np.linalg.norm(ring_centre(payload)[:2] - target[:2]))
