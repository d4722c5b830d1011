"""The fake firmware flying a short plan in the MuJoCo world, and its state estimate.

The plan is the control tests' dynamically feasible one (hook 1.2 m forward with a sideways
S and a 0.6 rad yaw turn, a payload-mass switch at 3.5 s), moved to the mission's start
pose; no payload is picked up (the hook stays 30 cm above the payload's loop), so after the
switch the firmware's model carries 0.1 kg that is not there. The world has the UGV driving,
a 2 ms physics step, motor lag, IMU noise, and drone and rod poses delayed 8 ms with noise.
"""

import numpy as np
import pytest
from test_control_cases import feasible_plan
from test_sim_cases import make_bundle

from groundstation.config.mission_file import load_mission, shipped_missions
from groundstation.control.lqr import Linearization, solve_lqr
from groundstation.control.reference import reference_from_plan
from groundstation.geometry import wrap_angle
from groundstation.model.dynamics import HookedQuadrotor
from sim_bridge.firmware import DroneFirmware, Mode
from sim_bridge.firmware_interface import DroneCommand
from sim_bridge.world_runner import MocapFeed, WorldRunner, scenario_with_drone

BOUNDS = {
    "position": 0.005,
    "velocity": 0.05,
    "attitude": np.deg2rad(1.0),
    "rod": np.deg2rad(1.5),
    "rod rate": np.deg2rad(15.0),
}
"""Largest estimate error per group [m, m/s, rad, rad, rad/s] over the flight."""


@pytest.fixture(scope="module")
def flown():
    model = HookedQuadrotor()
    mission = load_mission(shipped_missions()["flight_3"])
    plan = feasible_plan(model)
    start = np.array(mission.drone_start.position_m)
    hook_states = plan.hook_states.copy()
    hook_states[:, 0:2] += start[0:2]
    reference = reference_from_plan(model, plan.times, hook_states, plan.inputs, plan.load_masses)
    schedule = solve_lqr(reference, Linearization(model)).schedule
    bundle = make_bundle(reference, schedule)
    scenario = scenario_with_drone(mission)
    firmware = DroneFirmware(model)
    runner = WorldRunner(scenario, firmware, mocap=MocapFeed(), seed=3)
    runner.advance(0.2)
    firmware.on_command(DroneCommand("takeoff", start[2], 0.5), runner.time)
    runner.advance(1.8)
    t0 = runner.time
    firmware.on_start(1, bundle, t0)
    rows = []
    while runner.time < t0 + reference.duration + 0.5:
        runner.step()
        tau = runner.time - t0
        hook_error = runner.hook_end() - reference.hook_position(min(tau, reference.duration))
        rows.append(
            (
                tau,
                runner.truth_state(),
                firmware.estimator.state(),
                hook_error,
                firmware.load_mass,
                firmware.mode,
            )
        )
    return reference, firmware, rows


def test_the_plan_is_tracked_in_the_world_until_the_mass_switch(flown):
    reference, _, rows = flown
    t_g = reference.grasp_time
    errors = np.array([np.linalg.norm(r[3]) for r in rows if r[0] < t_g])
    at_switch = np.linalg.norm(rows[int(np.argmin([abs(r[0] - t_g) for r in rows]))][3])
    print(
        f"\nshort plan in the world: hook error worst {errors.max() * 1e3:.1f} mm before the "
        f"switch, {at_switch * 1e3:.1f} mm at it ({t_g:.2f} s)"
    )
    assert errors.max() < 0.03
    assert at_switch < 0.023


def test_the_payload_mass_switches_at_the_bundles_switch_time(flown):
    reference, _, rows = flown
    t_g = reference.grasp_time
    before = {r[4] for r in rows if 0.005 <= r[0] < t_g - 0.005}
    after = {r[4] for r in rows if t_g + 0.005 < r[0] < reference.duration}
    assert np.allclose(sorted(before), [reference.load_mass(0.0)])
    assert np.allclose(sorted(after), [reference.load_mass(t_g)])
    assert rows[-1][5] is Mode.HOVER  # the plan ended; the drone holds its last point


def test_the_state_estimate_stays_within_its_bounds_of_the_truth(flown):
    _, _, rows = flown
    error = np.array([r[2] - r[1] for r in rows])
    error[:, 6:9] = wrap_angle(error[:, 6:9])
    worst = {
        "position": np.abs(error[:, 0:3]).max(),
        "velocity": np.abs(error[:, 3:6]).max(),
        "attitude": np.abs(error[:, 6:9]).max(),
        "rod": np.abs(error[:, 12:14]).max(),
        "rod rate": np.abs(error[:, 14:16]).max(),
    }
    rms = {
        "position": np.sqrt(np.mean(error[:, 0:3] ** 2)),
        "velocity": np.sqrt(np.mean(error[:, 3:6] ** 2)),
        "attitude": np.sqrt(np.mean(error[:, 6:9] ** 2)),
        "rod": np.sqrt(np.mean(error[:, 12:14] ** 2)),
        "rod rate": np.sqrt(np.mean(error[:, 14:16] ** 2)),
    }
    figures = {k: f"{v:.4f} ({rms[k]:.4f})" for k, v in worst.items()}
    print("\nestimate error, worst (rms) [m, m/s, rad, rad, rad/s]:", figures)
    for name, bound in BOUNDS.items():
        assert worst[name] < bound, name
