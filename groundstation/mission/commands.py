"""What the station does when the mission machine asks: each command a coroutine.

The preflight (the checks, then one plan against a forecast in the worker), take-off, a
plan from the worker (the job made from the state estimate now), the upload of its bundle
into a slot, its start at the agreed time, the landing and the release at the target. Each
runs as a task of its own (:meth:`groundstation.station.Station._command`); its outcome goes
back to the machine as an event, its failure as one too.
"""

import asyncio
import math

import numpy as np

from drivers.errors import LinkError
from groundstation.estimate.tracks import drone_state
from groundstation.mission import state_machine as sm
from groundstation.mission.release import ReleaseError, release_payload
from groundstation.plan_jobs import PlanJob, PlanOutcome
from groundstation.worker import check_job, run_job, run_tail_job

COMMAND_RETRY_S = 1.0
"""A take-off or land whose climb or descent the mocap does not show this long after it was
sent is sent again: the high-level commander's packets get no reply, and a burst of radio
loss can take all three copies."""
MOVED_M = 0.05
"""The least climb or drop of the drone [m] over ``COMMAND_RETRY_S`` that shows the command
was heard."""
ARRIVED_M = 0.1
"""A drone this close to the take-off's height [m] needs no take-off again."""
REFINE_LEAD_S = 10.0
"""A replan with more time than this before its switch may take ``EARLY_REPLAN_ITERATIONS``
SQP iterations, one with less ``SOON_REPLAN_ITERATIONS`` (about 0.1 s each here; the
planner stops as soon as it has converged)."""
SOON_REPLAN_ITERATIONS = 8
"""SQP iterations of a replan switching in within ``REFINE_LEAD_S``."""
EARLY_REPLAN_ITERATIONS = 20
"""SQP iterations of a replan with more time than that."""


class StationCommands:
    """Mixed into :class:`groundstation.station.Station`, whose state (options, machine,
    tracks, link, log, executor, clock) they use."""

    async def _preflight(self) -> None:
        """The checks of :meth:`preflight_problems`, then the task against a forecast."""
        problems = list(self.preflight_problems())
        if not problems:
            job = self._job(0, self.clock() + self.options.timing.first_plan_lead_s)
            loop = asyncio.get_running_loop()
            reason = await loop.run_in_executor(self._executor, check_job, job)
            if reason:
                problems.append(f"the mission is infeasible: {reason}")
        self.feed(sm.PreflightChecked(tuple(problems)))

    def _job(self, plan_id: int, start_time: float, request: sm.RequestPlan | None = None):
        """A job for the worker from the state estimate now (KeyError: a body is missing).

        A cold plan starts from the hover at the start pose (where the take-off brings the
        drone); a replan from the measured state, or from the flown plan's own moved by the
        shift asked of it (where the drone's reference is; the bundle carries the shift)."""
        names = self.options.bodies
        first = request is not None and request.previous_plan_id is None
        if request is None or request.previous_plan_id is None:
            xi = np.zeros(16)
            xi[0:3] = self.options.mission.drone_start.position_m
            xi[8] = self.options.mission.drone_start.yaw_rad
        else:
            xi = drone_state(self.tracks[names.drone], self.rod)
        from_flight = request is not None and request.from_flight
        shifted_plan, shift, _ = self._shift
        carried = from_flight and shifted_plan == request.previous_plan_id
        soon = start_time - self.clock() < REFINE_LEAD_S
        return PlanJob(
            plan_id=plan_id,
            start_time=start_time,
            hook_state=self.model.hook_state(xi),
            previous_plan_id=None if request is None else request.previous_plan_id,
            from_flight=from_flight,
            carried_shift=tuple(float(v) for v in shift) if carried else (0.0, 0.0, 0.0),
            iterations=SOON_REPLAN_ITERATIONS if soon else EARLY_REPLAN_ITERATIONS,
            start_window_s=self.options.timing.start_window_s if first else 0.0,
            requested_at=self.clock(),
            new_attempt=request is not None and request.new_attempt,
            window_lead_s=0.0 if request is None else request.window_lead_s,
            grasp_by=math.inf if request is None else request.grasp_by,
            **self.ugv_snapshot(),
        )

    def ugv_snapshot(self) -> dict:
        """What the twin starts from, as the worker's jobs take it (KeyError: a body is
        missing): the car, trailer, payload (and dolly) tracks, the mocap's exposure time
        of the oldest, the terrain parts revealed so far, the UGV's steering command as its
        shadow has it."""
        names = self.options.bodies
        car, trailer = self.tracks[names.ugv], self.tracks[names.trailer]
        payload = self.tracks[names.payload]
        return dict(
            measured_at=min(car.time, trailer.time, payload.time),
            car=car,
            trailer=trailer,
            payload=payload,
            dolly=self.tracks.get(names.dolly) if names.dolly else None,
            revealed_parts=tuple(sorted(self.revealed)),
            steer=self.ugv_shadow.steer,
        )

    async def plan_once(self) -> PlanOutcome:
        """The mission's first plan from the state measured now, as the machine asks for it
        after take-off (a cold plan from the hover at the start pose, ``first_plan_lead_s``
        ahead, free to start within ``start_window_s``), made in the worker; nothing is
        uploaded (the dry run's plan; KeyError: a UGV body is not tracked)."""
        start = self.clock() + self.options.timing.first_plan_lead_s
        job = self._job(1, start, sm.RequestPlan(1, start, None, False, "dry run"))
        loop = asyncio.get_running_loop()
        return await loop.run_in_executor(self._executor, run_job, job)

    async def _takeoff(self, action: sm.TakeOff) -> None:
        height = float(self.options.mission.drone_start.position_m[2])
        drone = self.tracks.get(self.options.bodies.drone)
        ground = None if drone is None else float(drone.position[2])

        async def arm_and_take_off() -> None:
            await self.link.arm()
            await self.link.takeoff(height, action.duration_s)

        def heard(before, after) -> bool:
            """Risen from where the take-off was sent, or up: only a drone still on the
            ground gets it again (in the air a second one would restart the climb, or end a
            failsafe's hover)."""
            z = float(after.position[2])
            return ground is None or z - ground >= MOVED_M or abs(height - z) <= ARRIVED_M

        await self._until_heard(arm_and_take_off, sm.Phase.TAKEOFF, heard)

    async def _land(self) -> None:
        def heard(before, after) -> bool:
            """Descending, or down as the landed check has it (the hook near the ground)."""
            down = self.rod is not None and self.hook()[2] < self.options.landed_height_m
            return down or float(before.position[2] - after.position[2]) >= MOVED_M

        await self._until_heard(self.link.land, sm.Phase.LAND, heard)

    async def _until_heard(self, send, phase: sm.Phase, heard) -> None:
        """``send()`` a take-off or land, and again each ``COMMAND_RETRY_S`` while the machine
        is in ``phase`` and ``heard(track a period ago, track now)`` says the mocap shows no
        sign of it: a lost command, not a slow one."""
        await send()
        drone = self.options.bodies.drone
        while self.machine.phase is phase:
            before = self.tracks.get(drone)
            await asyncio.sleep(COMMAND_RETRY_S)
            after = self.tracks.get(drone)
            if self.machine.phase is not phase or before is None or after is None:
                continue
            if not heard(before, after):
                self.log.note(self.clock(), f"the drone did not move {COMMAND_RETRY_S:.1f} s "
                                            f"after the {phase} command (lost on the radio?): "
                                            "sending it again", "warning")  # fmt: skip
                await send()

    async def _plan(self, action: sm.RequestPlan) -> None:
        try:
            job = self._job(action.plan_id, action.start_time, action)
        except (KeyError, AttributeError, ValueError) as error:
            self.feed(sm.PlanReady(action.plan_id, False, f"no state estimate: {error!r}"))
            return
        loop = asyncio.get_running_loop()
        started = self.clock()
        outcome: PlanOutcome = await loop.run_in_executor(self._executor, run_job, job)
        self.log.outcome(outcome, self.clock() - started, self.clock())
        self.outcomes[outcome.plan_id] = outcome
        self.feed(
            sm.PlanReady(
                outcome.plan_id,
                outcome.success,
                outcome.reason,
                outcome.duration_s,
                outcome.grasp_time_s,
                outcome.start_time,
                outcome.tail_offset_s,
                outcome.success and outcome.tail_pending,
            )
        )
        if outcome.success and outcome.tail_pending:  # its gains, while the head goes up
            tail = await loop.run_in_executor(self._executor, run_tail_job, outcome.plan_id)
            self.log.tail(tail, self.clock())
            if tail.success:
                self.outcomes[outcome.plan_id] = outcome.with_tail(tail)
            self.feed(sm.TailReady(outcome.plan_id, tail.success, tail.reason))

    async def _upload(self, action: sm.Upload) -> None:
        outcome = self.outcomes[action.plan_id]
        data = outcome.tail if action.tail else outcome.bundle
        try:
            report = await self.link.upload(data, action.slot)
        except LinkError as error:
            self.feed(sm.Uploaded(action.plan_id, action.slot, False, str(error), action.tail))
            return
        if not action.tail:  # the reaction waits on the head; a tail goes up while it flies
            self.uploads.append(report.duration)
        self.log.upload(outcome, action.slot, report, self.clock(), action.tail)
        self.feed(sm.Uploaded(action.plan_id, action.slot, True, tail=action.tail))

    async def _start(self, action: sm.Start) -> None:
        try:
            await self.link.start(action.slot, action.at_time)
        except LinkError as error:
            self.feed(
                sm.StartAcknowledged(action.plan_id, action.slot, False, str(error), action.tail)
            )
            return
        if self.first_start is None:
            self.first_start = action.at_time
        self.feed(sm.StartAcknowledged(action.plan_id, action.slot, True, tail=action.tail))

    async def _release(self) -> None:
        """Set the payload down at the target, back the hook out of its loop, move clear
        (:func:`groundstation.mission.release.release_payload`); the machine hears how."""
        try:
            attempts = await release_payload(
                self, self.options.release, lambda text: self.log.note(self.clock(), text)
            )
        except ReleaseError as error:
            self.feed(sm.Released(False, str(error)))
        except LinkError as error:
            self.feed(sm.Released(False, f"link: {error}"))
        else:
            tries = "" if attempts == 1 else f" at back-out try {attempts}"
            self.feed(sm.Released(True, f"payload set down, hook backed out of the loop{tries}"))
