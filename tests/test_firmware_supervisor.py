"""The onboard core's flight supervisor (``firmware/src/hg_supervise.c``) on its own.

Its inputs are the time, the age of the last drone pose and radio packet, and the position
and yaw estimate; its outputs the mode, the failsafe and the set point. Every transition of
the fake firmware's failsafes is driven here tick by tick: pose watchdog and link watchdog →
hover → land, geofence → land, touchdown, a stall near the ground (cut) and high above it
(hover, then descend again), stop, and the plans' switch.
"""

import zlib

import numpy as np
import pytest
from link_fixtures import mission_bundle_bytes

from groundstation.model.dynamics import HookedQuadrotor
from sim_bridge.firmware_config import FirmwareConfig, supervisor_config
from sim_bridge.onboard_app import (
    FAILSAFE,
    STALL_HOLD,
    SWITCHED,
    TOUCHDOWN,
    Mode,
    OnboardApp,
    Supervisor,
)

MODEL = HookedQuadrotor()
CONFIG = FirmwareConfig()
PERIOD = 1.0 / CONFIG.rate_hz
HOVER = np.array([0.0, 0.0, 1.5])


class Flight:
    """A supervisor ticked at 500 Hz with a drone wherever ``position`` says."""

    def __init__(self, config: FirmwareConfig = CONFIG, app: OnboardApp | None = None):
        self.config = supervisor_config(config, MODEL)
        self.supervisor = Supervisor(self.config, app)
        self.time = 0.0
        self.last_pose = 0.0
        self.position = HOVER.copy()

    def tick(self, poses: bool = True, link_age: float = 0.0) -> int:
        self.time += PERIOD
        if poses:
            self.last_pose = self.time
        age = self.time - self.last_pose
        return self.supervisor.step(self.time, age, link_age, self.position, 0.3)

    def run(self, seconds: float, **inputs) -> list[tuple[float, Mode, int, float]]:
        """Tick for ``seconds``: (time, mode, events, set point height) of each tick."""
        rows = []
        for _ in range(round(seconds / PERIOD)):
            events = self.tick(**inputs)
            rows.append((self.time, self.supervisor.mode, events, self.supervisor.setpoint[2]))
        return rows

    def take_off(self) -> None:
        assert self.supervisor.takeoff(self.time, self.position, 0.3, 1.5, 0.5)


def test_take_off_moves_the_set_point_and_a_goto_only_while_hovering():
    flight = Flight()
    flight.position[2] = 0.0
    assert flight.supervisor.mode is Mode.OFF
    assert not flight.supervisor.goto(0.0, (1.0, 0.0, 1.0), None, 1.0)
    flight.take_off()
    flight.run(0.25)
    assert flight.supervisor.setpoint[2] == pytest.approx(0.75, abs=0.01)
    flight.run(0.5)
    assert flight.supervisor.setpoint == pytest.approx([0.0, 0.0, 1.5])
    assert flight.supervisor.goto(flight.time, (1.0, 0.0, 1.5), 1.0, 1.0)
    flight.run(0.5)
    assert flight.supervisor.setpoint[0] == pytest.approx(0.5, abs=0.01)
    assert flight.supervisor.yaw == pytest.approx(1.0)


def test_no_pose_for_the_timeout_hovers_then_lands_and_stays_latched():
    flight = Flight()
    flight.take_off()
    flight.run(0.2)
    rows = flight.run(2.0, poses=False)
    fired = next(t for t, _, events, _ in rows if events & FAILSAFE)
    landing = next(t for t, mode, _, _ in rows if mode is Mode.LAND)
    assert flight.supervisor.failsafe == "pose"
    assert fired == pytest.approx(0.2 + CONFIG.pose_timeout, abs=2 * PERIOD)
    assert landing - fired == pytest.approx(CONFIG.failsafe_hover, abs=2 * PERIOD)
    flight.run(0.2)  # poses again: the failsafe holds
    assert flight.supervisor.mode is Mode.LAND and flight.supervisor.failsafe == "pose"


def test_link_silence_is_a_failsafe_too():
    flight = Flight()
    flight.take_off()
    flight.run(0.1, link_age=0.4)
    assert flight.supervisor.failsafe is None
    flight.run(0.01, link_age=0.6)
    assert flight.supervisor.failsafe == "link" and flight.supervisor.mode is Mode.HOVER


def test_leaving_the_geofence_lands_at_once():
    flight = Flight()
    flight.take_off()
    flight.run(0.1)
    flight.position[0] = CONFIG.geofence_max[0] + CONFIG.geofence_margin + 0.01
    flight.run(PERIOD)
    assert flight.supervisor.failsafe == "geofence" and flight.supervisor.mode is Mode.LAND
    assert flight.supervisor.setpoint[0] == pytest.approx(flight.position[0])


def test_the_landing_descends_and_cuts_at_touchdown():
    flight = Flight()
    flight.take_off()
    flight.run(0.6)
    assert flight.supervisor.land(flight.position, 0.3)
    start = flight.supervisor.setpoint[2]
    flight.run(1.0)
    descent = start - flight.supervisor.setpoint[2]
    assert descent == pytest.approx(CONFIG.landing_speed, rel=0.01)
    height = flight.config.touchdown_height
    flight.position[2] = height + CONFIG.touchdown_tolerance / 2
    rows = flight.run(5.0)
    assert flight.supervisor.mode is Mode.LANDED
    assert sum(1 for _, _, events, _ in rows if events & TOUCHDOWN) == 1
    assert flight.supervisor.setpoint[2] <= height  # the set point reached the touchdown


def test_a_stall_near_the_ground_cuts_and_high_above_it_hovers_and_tries_again():
    high = Flight()
    high.take_off()
    high.run(0.6)
    high.position[2] = high.config.touchdown_height + 0.3  # the hook rests on the payload
    high.supervisor.land(high.position, 0.3)
    rows = high.run(6.0)
    holds = [t for t, _, events, _ in rows if events & STALL_HOLD]
    assert holds and high.supervisor.mode is not Mode.LANDED
    low = Flight()
    low.take_off()
    low.run(0.6)
    low.position[2] = low.config.touchdown_height + 0.1  # on a bump of the ground
    low.supervisor.land(low.position, 0.3)
    rows = low.run(6.0)
    cut = next(t for t, _, events, _ in rows if events & TOUCHDOWN)
    reached = next(t for t, _, _, z in rows if z <= low.config.touchdown_height)
    assert cut - reached == pytest.approx(CONFIG.stall_time, abs=2 * PERIOD)


def test_stop_cuts_the_motors_and_take_off_is_refused_while_landing():
    flight = Flight()
    flight.supervisor.stop()
    assert flight.supervisor.mode is Mode.OFF  # never flown
    flight.take_off()
    flight.supervisor.land(flight.position, 0.3)
    assert not flight.supervisor.takeoff(flight.time, flight.position, 0.0, 1.0, 1.0)
    flight.supervisor.stop()
    assert flight.supervisor.mode is Mode.LANDED
    assert flight.supervisor.takeoff(flight.time, flight.position, 0.0, 1.0, 1.0)


def test_the_pending_plan_switches_in_at_its_time_and_a_failsafe_abandons_it():
    blob = mission_bundle_bytes(plan_id=6)
    app = OnboardApp()
    assert app.load(0, blob).name == "VERIFIED"
    assert app.start(0, zlib.crc32(blob), 0.5).accepted
    flight = Flight(app=app)
    flight.take_off()
    rows = flight.run(1.0)
    switched = [t for t, _, events, _ in rows if events & SWITCHED]
    assert switched == [pytest.approx(0.5, abs=PERIOD)]
    assert flight.supervisor.mode is Mode.PLAN and app.flying_slot == 0
    flight.run(1.0, poses=False)
    assert flight.supervisor.mode is Mode.HOVER and app.flying_slot is None


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_take_off_go_to_land_and_hold_refuse_numbers_that_are_not_finite(bad):
    """The supervisor took them as they came: a NaN take-off height went into the set point's
    move, a NaN yaw into the set point. On the drone nothing checks them before the core."""
    flight = Flight()
    flight.position[2] = 0.0
    s, at = flight.supervisor, flight.position
    takeoffs = [
        s.takeoff(bad, at, 0.3, 1.5, 0.5),
        s.takeoff(0.0, (0.0, bad, 0.0), 0.3, 1.5, 0.5),
        s.takeoff(0.0, at, bad, 1.5, 0.5),
        s.takeoff(0.0, at, 0.3, bad, 0.5),
        s.takeoff(0.0, at, 0.3, 1.5, bad),
    ]
    assert not any(takeoffs) and s.mode is Mode.OFF
    flight.take_off()  # the next good one works
    flight.run(0.6)
    hover = s.setpoint
    t, target = flight.time, (1.0, 0.0, 1.5)
    refused = [
        s.goto(bad, target, 1.0, 1.0),
        s.goto(t, (1.0, bad, 1.5), 1.0, 1.0),
        s.goto(t, target, 1.0, bad),
        s.land((bad, 0.0, 1.5), 0.3),
        s.land(flight.position, bad),
    ]
    if np.isinf(bad):  # a NaN yaw keeps the set point's
        refused.append(s.goto(t, target, bad, 1.0))
    assert not any(refused)
    flight.run(0.1)
    assert s.mode is Mode.HOVER and s.setpoint == pytest.approx(hover)
    assert s.yaw == pytest.approx(0.3)
    assert s.goto(flight.time, target, 1.0, 1.0)
    assert not s.hold((0.0, bad, 1.5), 0.3)
    assert not s.hold(hover, bad)
    assert not s.hold(hover, 0.3, np.nan)  # each refused: the move goes on
    flight.run(0.5)
    assert s.setpoint == pytest.approx([0.5, 0.0, 1.5], abs=0.01) and s.yaw == pytest.approx(1)
    assert s.land(flight.position, 0.3) and s.mode is Mode.LAND


def test_hold_says_whether_it_took_the_set_point():
    """hg_supervisor_hold refuses (False) a number that is not finite."""
    supervisor = Supervisor(supervisor_config(CONFIG, MODEL))
    assert not supervisor.hold((0.0, np.nan, 1.0), 0.0)
    assert not supervisor.hold((0.0, 0.0, 1.0), np.inf)
    assert not supervisor.hold((0.0, 0.0, 1.0), 0.0, np.nan) and supervisor.mode is Mode.OFF
    assert supervisor.hold((0.0, 0.0, 1.0), 0.2) and supervisor.mode is Mode.HOVER
    assert supervisor.setpoint == pytest.approx([0.0, 0.0, 1.0])


def test_an_estimate_or_a_clock_not_finite_never_makes_the_set_point_so():
    """A failsafe holds or lands from the estimate; one that is not a number keeps the set
    point instead. A tick at a time that is not a number leaves a move at its start."""
    flight = Flight()
    flight.take_off()
    flight.run(0.6)
    s, hover = flight.supervisor, flight.supervisor.setpoint
    assert s.goto(flight.time, (1.0, 0.0, 1.5), 1.0, 1.0)
    s.step(np.nan, 0.0, 0.0, flight.position, 0.3)
    assert s.setpoint == pytest.approx(hover)
    rows = []
    for _ in range(round((CONFIG.pose_timeout + CONFIG.failsafe_hover + 0.5) / PERIOD)):
        flight.time += PERIOD
        s.step(flight.time, flight.time - flight.last_pose, 0.0, [np.nan] * 3, np.nan)
        rows.append((s.mode, s.setpoint, s.yaw))
    assert s.failsafe == "pose" and s.mode is Mode.LAND
    assert all(np.isfinite(setpoint).all() and np.isfinite(yaw) for _, setpoint, yaw in rows)
    assert {mode for mode, _, _ in rows} == {Mode.HOVER, Mode.LAND}
