"""The tracking error compares the hook with the plan at the mocap frame's exposure."""

from types import SimpleNamespace

import numpy as np

from groundstation.config.mocap_axes import BodyNames
from groundstation.estimate.tracks import BodyTrack
from groundstation.mission import state_machine as sm
from groundstation.mission.watch import PlanWatch

START = 10.0  # [s, station clock] the flying plan's start
SPEED = 1.0  # [m/s] the planned hook's speed along x


def station_at(exposed: float) -> SimpleNamespace:
    """The part of a station the tracking error reads: a plan whose hook moves at ``SPEED``
    along x, and a drone pose exposed at ``exposed`` with the hook exactly on that plan."""
    times = np.linspace(0.0, 5.0, 501)
    outcome = SimpleNamespace(times=times, hook_path=np.column_stack(
        [SPEED * times, np.zeros_like(times), np.ones_like(times)]))  # fmt: skip
    on_plan = np.array([SPEED * (exposed - START), 0.0, 1.0])
    drone = BodyTrack(exposed, on_plan, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3))
    logged = []
    active = SimpleNamespace(plan_id=1, start_time=START, grasp_at=None)
    station = SimpleNamespace(
        tracks={"drone": drone}, rod=object(), options=SimpleNamespace(bodies=BodyNames()),
        machine=SimpleNamespace(active=active, phase=sm.Phase.TRACK, attempt=0),
        outcomes={1: outcome}, logged=logged, _tracked_exposure=-np.inf,
        _shift=(0, np.zeros(3), False),
        log=SimpleNamespace(tracking=lambda e, v, t: logged.append((e, v, t))),
    )  # fmt: skip
    station.hook = lambda: drone.position
    for name in ("_active", "_tracking_error"):
        setattr(station, name, getattr(PlanWatch, name).__get__(station))
    return station


def test_a_hook_on_its_plan_has_no_error_however_old_its_pose():
    exposed, age = START + 2.0, 0.02  # a pose 20 ms old when the supervision reads it
    station = station_at(exposed)
    error = station._tracking_error(exposed + age)
    assert error is not None and error < 1e-9  # the old way read SPEED · age = 2 cm
    ((_, vector, stamp),) = station.logged
    assert stamp == exposed and np.allclose(vector, 0.0)
    assert station._tracking_error(exposed + 2 * age) == error  # no new frame: the same,
    assert len(station.logged) == 1  # and not logged twice


def test_no_error_for_a_pose_exposed_before_the_plan_started():
    station = station_at(START - 0.01)
    assert station._tracking_error(START + 0.01) is None
    assert station.logged == []


def test_the_alarm_reads_the_shifted_reference_and_the_log_the_plan():
    """Guidance moved the flying plan by 10 cm: a hook there is where the drone was told to
    bring it (no error for the safety monitor); the log keeps the offset from the plan."""
    exposed = START + 2.0
    station = station_at(exposed)
    shift = np.array([0.0, 0.1, 0.0])
    station.tracks["drone"] = BodyTrack(
        exposed, np.array([2.0, 0.1, 1.0]), np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]),
        np.zeros(3),
    )  # fmt: skip
    station.hook = lambda: station.tracks["drone"].position
    station._shift = (1, shift, False)
    assert station._tracking_error(exposed) < 1e-9
    ((error, vector, _),) = station.logged
    assert np.isclose(error, 0.1) and np.allclose(vector, shift)
    station._shift = (2, shift, False)  # a shift asked of another plan does not move this one
    station._tracked_exposure = -np.inf
    assert np.isclose(station._tracking_error(exposed), 0.1)
