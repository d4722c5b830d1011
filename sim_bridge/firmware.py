"""The fake drone firmware: estimator, 500 Hz controller, around the onboard core in C.

It implements :class:`~sim_bridge.firmware_interface.Firmware` (the fake radio end calls
``on_app``, ``on_pose``, ``on_command``, ``on_param``, ``log_values``) and is driven by the
world (:mod:`sim_bridge.world_runner`), which feeds the IMU with :meth:`DroneFirmware.imu`
and asks for the rotor thrusts with :meth:`DroneFirmware.tick` every controller period. The same
object runs behind the fake Crazyflie and, without any radio, in the closed-loop tests.

What would fly on the drone is the onboard core (``firmware/src``, through ctypes):

- the mission app (:class:`~sim_bridge.onboard_app.OnboardApp`): every app-channel packet,
  the chunked upload into two slots, the START verdicts (``INVALID_BUNDLE`` if the core's
  decoder refuses the bytes, ``EXPIRED`` for a plan over before now, ``GEOFENCE`` for a
  reference leaving the fence, ``UNFLYABLE`` for one not finite, or for one that borrows its
  gains with no plan flying), the pending plan switching in at its start time (atomic: one
  slot flies, the other waits or takes the next upload); a plan that borrows its gains (a
  replan's head) flies those of the plan it took over from, copied onboard at the switch,
  and with no plan flying then it is dropped and the drone hovers on;
- the supervisor (:class:`~sim_bridge.onboard_app.Supervisor`): the modes, the set point,
  and the failsafes: no drone pose for ``pose_timeout`` or no radio packet for
  ``link_timeout`` while flying → hover at the estimated position for ``failsafe_hover``,
  then land (latched: a returning link does not resume the plan); the estimate outside the
  geofence (with ``geofence_margin``) → land; the motors cut only after touchdown (the set
  point at the touchdown height and the estimate below it plus ``touchdown_tolerance``, or
  the height stalled for ``stall_time`` within ``stall_hold_above`` of it: the hook rests on
  higher ground), or on a stop; a stall higher up (the hook on the payload) hovers and
  descends again;
- the law of every mode, u = sat(u* − K (ξ̂ − ξ*)), float32 like a Cortex-M4F; in PLAN the
  whole tick (flown reference, K(t), law) is ``hg_track``
  (:class:`~sim_bridge.onboard_tracking.CoreTracker`);
- the shift (``hg_shift``, :class:`~sim_bridge.onboard_tracking.CoreShift`): the station's SHIFT
  (:class:`~drivers.crazyflie.commands.ShiftCommand`) names the flying plan and moves its
  reference positions by up to ``shift_limit`` per axis; the applied shift follows the asked
  one through a critically damped second-order filter (``shift_bandwidth``, its rate capped
  at ``shift_speed_limit``), stepped every tick, and its rate goes into the reference
  velocity. At a switch to another plan the applied shift loses the new bundle's carried
  shift (the part of it the new reference already includes, so the reference flown stays
  continuous), and the rest decays to zero unless the station asks again for the new plan
  (a plan's tail, the same plan id, keeps the shift);
- "no payload" (the shift's flag): the hook alone's weight in the feed-forward thrust and
  the load mass flown (``hg_flown_load_mass``) from the plan's switch time on (a missed
  grasp), through the plan's tail, until a shift of the same plan says the payload is on the
  hook after all (a grasp seen late);
- the mixer (``hg_mix``, :class:`~sim_bridge.onboard_core.CoreMixer`): the rotor thrusts of
  the law's input, each in [0, the rotor's largest thrust]; when they do not all fit, the
  yaw torque is given up first, then roll and pitch, the total thrust kept where the rotors
  can give it.

Modes (``mission.state`` in the log): OFF 0, HOVER 2 (hold the set point with the constant
LQR gain of the model linearized at hover, scipy's continuous ARE with the paper's weights,
feed-forward (m + m_L) g), PLAN 3, LAND 4 (hover gains on the drone states only: the hook
touches the ground first), LANDED 5.

Still in Python here (the drone's would be fixed tables or its own code): the estimator and
the hover gains (an ARE per load mass and yaw). When a plan ends the drone hovers at its
last point; the hover after it uses the load mass last flown (the hook's alone after "no
payload"), and a "no payload" shift of that plan in the hover says the payload was set
down.

Times are the drone clock [s since boot]; in the radio-less tests the world's time.
"""

import logging
import zlib
from collections.abc import Callable, Mapping

import numpy as np

from drivers.protocol.bundle import Bundle, encode_bundle
from drivers.protocol.chunking import Status
from drivers.protocol.start import StartStatus, StartVerdict
from groundstation.model.dynamics import HookedQuadrotor
from groundstation.model.rotors import allocation_matrix
from sim_bridge.estimator import StateEstimator
from sim_bridge.firmware_config import (
    FirmwareConfig,
    geofence,
    supervisor_config,
    touchdown_height,
)
from sim_bridge.hover_gain import hover_gain
from sim_bridge.onboard_app import (
    DROPPED,
    STALL_HOLD,
    SWITCHED,
    TOUCHDOWN,
    AppAnswer,
    AppEvent,
    Mode,
    OnboardApp,
    Supervisor,
)
from sim_bridge.onboard_core import CoreMixer, control_law
from sim_bridge.onboard_tracking import CoreBundle, CoreShift, CoreTracker

logger = logging.getLogger(__name__)

__all__ = ["DroneFirmware", "FirmwareConfig", "Mode", "hover_gain"]

HOOK_STATES = slice(12, 16)
"""Columns of α, β, α̇, β̇ in the gain (zeroed while landing)."""


class DroneFirmware:
    """The fake firmware (module docstring).

    Parameters
    ----------
    model
        The nominal model the firmware believes in (masses, rod length, limits).
    config
        Failsafes, landing and estimator settings.
    link_time
        Drone-clock time of the last radio packet (``lambda: fake.last_packet``), or None
        when no radio is watched (the radio-less tests).

    Raises
    ------
    OnboardCoreMissingError
        If the onboard core (``firmware/``) was not built with the package.
    """

    def __init__(
        self,
        model: HookedQuadrotor | None = None,
        config: FirmwareConfig | None = None,
        link_time: Callable[[], float] | None = None,
    ) -> None:
        self.model = model or HookedQuadrotor()
        self.config = config or FirmwareConfig()
        self.link_time = link_time
        self.app = OnboardApp(geofence(self.config))
        """The mission app in C: reception, slots, START verdicts."""
        self.supervisor = Supervisor(supervisor_config(self.config, self.model), self.app)
        """The modes, set points and failsafes in C."""
        self.estimator = StateEstimator(self.config.estimator)
        self.limits = self.model.params.limits
        self._allocation = allocation_matrix(self.model.params.quadrotor)
        self._mixer = CoreMixer(np.linalg.inv(self._allocation), self.config.rotors.thrust_max)
        """The mixer in C: the rotor thrusts of the law's input, saturation priorities."""
        self.refused: list[tuple[int, str]] = []
        """(slot, reason) of every plan refused."""
        self.params: dict[str, float] = {}
        self.load_mass = self.model.params.hook.hook_mass
        """The modelled lumped load mass m_L [kg] now."""
        self.input = np.zeros(4)
        """The last commanded u = [F, τ] [N, N m] (zeros with the motors off)."""
        self.last_pose = -np.inf
        """Drone clock of the last drone pose [s]."""
        self._flying: CoreBundle | None = None
        """The plan flying (the core's view of its slot), None outside PLAN."""
        self._flying_start = 0.0
        self._controller: CoreTracker | None = None
        self._flown_plan_id: int | None = None
        """The plan last flown to its end (the hover after it is that plan's)."""
        self._gains: dict[tuple[float, float], np.ndarray] = {}
        c = self.config
        self._shift = CoreShift(
            c.shift_bandwidth, c.shift_speed_limit, c.shift_limit, 1.0 / c.rate_hz
        )
        """The station's shift and the "no payload" flag, in C."""

    @property
    def shift(self) -> np.ndarray:
        """The reference shift applied now (3,) [m, world]."""
        return self._shift.shift

    @property
    def mode(self) -> Mode:
        return self.supervisor.mode

    @property
    def failsafe(self) -> str | None:
        """Why the failsafe fired ("pose", "link", "geofence"), or None."""
        return self.supervisor.failsafe

    @property
    def motors_on(self) -> bool:
        return self.mode in (Mode.HOVER, Mode.PLAN, Mode.LAND)

    @property
    def touchdown_height(self) -> float:
        """Drone height [m] at which the hook end is ``touchdown_clearance`` above ground."""
        return touchdown_height(self.config, self.model)

    # -- Firmware protocol ----------------------------------------------------------------

    def on_app(self, packet: bytes, time: float) -> AppAnswer:
        """An app-channel packet at drone clock ``time`` [s]: to the onboard app."""
        answer = self.app.handle(packet, time)
        if answer.event is AppEvent.START:
            status, reason = StartStatus(answer.reply[2]), answer.reply[3:].decode()
            self._record(packet[2], StartVerdict(status, reason))
        elif answer.event is AppEvent.SHIFT:
            self.on_shift(*self.app.shift, time)
        return answer

    def on_start(self, slot: int, bundle: Bundle, start_time: float) -> StartVerdict:
        """Fly ``bundle`` in ``slot`` from ``start_time`` [s, drone clock] without a radio
        (the simulation's own tests): the bytes go into the slot as a verified upload and
        the onboard app gives its START verdict (a refusal carries a reason ≤ 27 bytes)."""
        blob = encode_bundle(bundle)
        if self.app.load(slot, blob) is not Status.VERIFIED:
            verdict = StartVerdict(StartStatus.UNFLYABLE, "slot flying or too small")
        else:
            verdict = self.app.start(slot, zlib.crc32(blob), start_time)
        return self._record(slot, verdict)

    def _record(self, slot: int, verdict: StartVerdict) -> StartVerdict:
        if not verdict.accepted:
            self.refused.append((slot, verdict.reason))
            logger.warning(
                "plan of slot %d refused (%s): %s", slot, verdict.status.name, verdict.reason
            )
        return verdict

    def flying_slot(self, time: float) -> int | None:
        """The slot of the plan flying now (``time`` is the drone clock [s])."""
        return self.app.flying_slot

    def on_pose(self, body, position, quaternion, time) -> None:
        """External pose of ``"drone"`` or ``"rod"`` (quaternion x, y, z, w).

        The arrival is stamped on the firmware's own clock (the 500 Hz task's): ``time``,
        but never later than one period after the last tick (the radio end's clock may run
        ahead of a world that steps in bursts).
        """
        last = self.estimator.time
        stamp = time if last is None else min(time, last + 1.0 / self.config.rate_hz)
        if body == "drone":
            self.estimator.drone_pose(position, quaternion, stamp)
            if self.estimator.initialized:
                self.last_pose = stamp
        elif body == "rod" and quaternion is not None:
            self.estimator.rod_pose(quaternion, stamp)

    def on_command(self, command, time) -> None:
        """Take-off, go-to, land, stop, emergency stop; arm and disarm are accepted silently."""
        xi = self.estimator.state()
        if command.kind == "takeoff":
            self.takeoff(command.height, command.duration, time, command.yaw)
        elif command.kind == "goto":
            moved = command.position is not None and self.supervisor.goto(
                time, command.position, command.yaw, command.duration
            )
            if not moved:
                logger.warning("go-to refused in mode %s", self.mode.name)
        elif command.kind == "land":
            self.supervisor.land(xi[0:3], float(xi[8]))
        elif command.kind in ("stop", "emergency_stop"):
            self.supervisor.stop()
            self.input = np.zeros(4)

    def on_param(self, name: str, value: float) -> None:
        self.params[name] = value

    def on_shift(self, plan_id: int, shift, unloaded: bool, time: float) -> None:
        """The station's shift of the flying plan ``plan_id`` (module docstring); ignored
        for any other plan."""
        if self.mode is Mode.HOVER and plan_id == self._flown_plan_id and unloaded:
            self.load_mass = self.model.params.hook.hook_mass  # the payload was set down
            return
        flying = self._flying
        if self.mode is not Mode.PLAN or flying is None or flying.plan_id != plan_id:
            return
        self._shift.ask(shift, unloaded)  # the station's latest word: a late grasp undoes it

    def log_values(self, time) -> Mapping[str, float]:
        xi = self.estimator.state()
        names = ("x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw")
        out = {f"stateEstimate.{n}": float(v) for n, v in zip(names, xi[:9], strict=True)}
        out |= {"hook.alpha": float(xi[12]), "hook.beta": float(xi[13]), "pm.vbat": 3.9}
        slot = self.app.flying_slot
        slot = self.app.pending_slot if slot is None else slot
        plan = self.app.plan(slot)
        out |= {"mission.state": int(self.mode), "mission.slot": slot or 0}
        return out | {"mission.plan_id": plan.plan_id if plan is not None else 0}

    # -- inputs from the world -------------------------------------------------------------

    def imu(self, gyro, accelerometer) -> None:
        """Gyro [rad/s] and accelerometer [m/s²], body frame, (3,) each, sampled now."""
        self.estimator.imu(gyro, accelerometer)

    def takeoff(self, height: float, duration: float, time: float, yaw: float | None = None):
        """Hover at the present (x, y), climbing to ``height`` [m] over ``duration`` [s]."""
        xi = self.estimator.state()
        yaw = float(xi[8]) if yaw is None else float(yaw)
        if not (
            self.estimator.initialized
            and self.supervisor.takeoff(time, xi[0:3], yaw, float(height), float(duration))
        ):
            logger.warning("take-off refused in mode %s", self.mode.name)

    # -- the 500 Hz task --------------------------------------------------------------------

    def tick(self, time: float) -> np.ndarray:
        """Estimate, supervise and control at drone time ``time``; returns the rotor thrusts
        (4,) [N], mixer order (zeros with the motors off)."""
        self.estimator.predict(time)
        xi = self.estimator.state()
        failsafe = self.failsafe
        link_age = 0.0 if self.link_time is None else time - self.link_time()
        waiting = self.app.pending_slot
        events = self.supervisor.step(time, time - self.last_pose, link_age, xi[0:3], xi[8])
        self._report(events, failsafe, time, xi)
        if events & DROPPED:
            logger.warning(
                "plan %d of slot %d dropped at %.3f s: it borrows gains and no flying plan can"
                " lend them; %s goes on", self.app.plan(waiting).plan_id, waiting, time,
                self.mode.name,
            )  # fmt: skip
        if events & SWITCHED:
            self._switch_plans()
        mode = self.mode
        if mode is not Mode.PLAN:
            self._flying = self._controller = None
        if mode is Mode.PLAN:
            u = self._fly_plan(time, xi)
        elif mode is Mode.HOVER:
            u = self._hover(xi)
        elif mode is Mode.LAND:
            u = self._descend(xi)
        else:
            u = np.zeros(4)
        if not self.motors_on:
            self.input = np.zeros(4)
            return np.zeros(4)
        thrusts = self._mixer(u)
        self.input = self._allocation @ thrusts
        return thrusts

    def _report(self, events: int, failsafe: str | None, time: float, xi: np.ndarray) -> None:
        if self.failsafe != failsafe and self.failsafe is not None:
            logger.warning("failsafe (%s) at %.3f s", self.failsafe, time)
        if events & STALL_HOLD:
            logger.warning(
                "descent stalled %.2f m above touchdown: hovering, then again",
                xi[2] - self.touchdown_height,
            )
        if events & TOUCHDOWN:
            logger.info("touchdown at %.3f s, z %.3f m", time, xi[2])

    def _switch_plans(self) -> None:
        """The onboard app's pending plan has just become the flying one."""
        plan = self.app.plan(self.app.flying_slot)
        same_plan = self._flying is not None and self._flying.plan_id == plan.plan_id
        if not same_plan:  # a plan's tail keeps what the station said of its head
            # the new reference already includes the shift it carries: take it off, so
            # the reference flown stays continuous; the rest decays unless asked again
            self._shift.switch(plan.carried_shift)
        self._flying, self._flying_start = plan, self.app.flying_start
        self._controller = self._tracker(plan)
        logger.info("plan %d of slot %d started", plan.plan_id, self.app.flying_slot)

    def _tracker(self, plan: CoreBundle) -> CoreTracker:
        """The onboard core's tracking of ``plan``: the feed-forward read ``feedforward_lead``
        ahead, the reference moved by this firmware's shift, and the payload's weight out of
        the feed-forward while it says "no payload" (module docstring)."""
        params = self.model.params
        return CoreTracker(
            plan,
            self.limits,
            self.config.feedforward_lead,
            params.hook.hook_mass,
            params.gravity,
            self._shift.modifiers,
        )

    def _fly_plan(self, time: float, xi: np.ndarray) -> np.ndarray:
        plan = self._flying
        plan_time = time - self._flying_start
        self._shift.step()
        self.load_mass = self._controller.load_mass(plan_time)
        if plan_time >= plan.duration:
            end, _ = plan.reference_at(plan.duration)
            end[0:3] += self.shift
            self.app.finish()
            self._flying = self._controller = None
            self._shift.reset()
            self._flown_plan_id = plan.plan_id
            self.supervisor.hold(end[0:3], float(end[8]))
            return self._hover(xi)
        return self._controller.command(plan_time, xi)

    def _gain(self) -> np.ndarray:
        key = (round(self.load_mass, 6), round(float(np.mod(self.supervisor.yaw, 2 * np.pi)), 2))
        if key not in self._gains:
            self._gains[key] = hover_gain(self.model, key[0], key[1])
        return self._gains[key]

    def _hover_reference(self) -> tuple[np.ndarray, np.ndarray]:
        xi_ref = np.zeros(16)
        xi_ref[0:3], xi_ref[8] = self.supervisor.setpoint, self.supervisor.yaw
        return xi_ref, np.array([self.model.params.hover_thrust(self.load_mass), 0.0, 0.0, 0.0])

    def _hover(self, xi: np.ndarray) -> np.ndarray:
        xi_ref, u_ref = self._hover_reference()
        return control_law(xi, xi_ref, u_ref, self._gain(), self.limits)

    def _descend(self, xi: np.ndarray) -> np.ndarray:
        """The landing law: hover gains on the drone's states, the hook's left free."""
        gain = self._gain().copy()
        gain[:, HOOK_STATES] = 0.0
        xi_ref, u_ref = self._hover_reference()
        xi_ref[HOOK_STATES] = xi[HOOK_STATES]
        return control_law(xi, xi_ref, u_ref, gain, self.limits)
