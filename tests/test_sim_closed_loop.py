"""The closed loop in the MuJoCo world: a real plan flown by the fake firmware, grasp by contact.

No radio here: the firmware object is driven directly by the world runner, on the same code
path as behind the fake Crazyflie (IMU from the world with noise, drone and rod poses
delayed 8 ms with mocap noise, 500 Hz law, 2 ms physics step, motor lag, mixer saturation).
The station's part (forecast, plan, reference, LQR, bundle) is done on the world while the
world waits for the planner. The grasp is physical: the hook's contact with the loop lifts
the payload; the detector decides from the state alone.

The figure reported is the hook position error at the planned grasp time: the rod end
(the model's hook point r + L q) minus the planned one; the hook radius is 2.3 cm.
"""

from dataclasses import replace

import numpy as np
import pytest
from test_sim_cases import plan_from_state

from groundstation.config.mission_file import load_mission, shipped_missions
from groundstation.model.dynamics import HookedQuadrotor
from groundstation.model.params import AerialManipulator
from groundstation.twin.world import LOAD
from sim_bridge.firmware import DroneFirmware, FirmwareConfig, Mode
from sim_bridge.firmware_interface import DroneCommand
from sim_bridge.world_runner import MocapFeed, WorldRunner, scenario_with_drone

HOOK_RADIUS = 0.023
TRACKING_FROM = 2.5
"""Plan time [s] after which the opening yaw turn (beyond the rotors' yaw authority) is over."""
SETTLE = 2.5
"""Hover before planning [s]: the UGV comes up to speed, the drone settles after take-off."""


def fly_mission(name: str, inertia_scale: float = 1.0, seed: int = 0) -> dict:
    mission = load_mission(shipped_missions()[name])
    nominal = AerialManipulator()
    quad = nominal.quadrotor
    jx, jy, jz = (quad.inertia_x * inertia_scale, quad.inertia_y * inertia_scale, quad.inertia_z)
    if jx + jy < jz:  # no rigid body has that inertia (MuJoCo refuses it): scale J_z too
        jz *= inertia_scale
    truth = replace(nominal, quadrotor=replace(quad, inertia_x=jx, inertia_y=jy, inertia_z=jz))
    scenario = scenario_with_drone(mission, timestep=0.002, truth=truth)
    for part in range(scenario.terrain.n_parts):  # terrain known in advance here
        scenario.world.reveal(part)
    arena = mission.arena
    firmware = DroneFirmware(
        HookedQuadrotor(nominal),
        FirmwareConfig(geofence_min=arena.min_m, geofence_max=(*arena.max_m[:2], 2.6)),
    )
    runner = WorldRunner(scenario, firmware, mocap=MocapFeed(), seed=seed)
    runner.advance(0.2)
    height = mission.drone_start.position_m[2]
    firmware.on_command(DroneCommand("takeoff", height, 0.5), runner.time)
    runner.advance(SETTLE)
    assert firmware.mode is Mode.HOVER
    flight = plan_from_state(scenario, firmware.model, firmware.estimator.state())
    reference = flight.reference
    start = runner.time
    firmware.on_start(0, flight.bundle, start)
    assert not firmware.refused
    taus, errors, lifted, contact, rings, cups, frames = [], [], [], None, [], [], []
    touching = None
    model, data = scenario.world.model, scenario.world.data
    hook_geoms = {g for g in range(model.ngeom) if model.geom(g).name.startswith("drone/hook")}
    load_geoms = {g for g in range(model.ngeom) if model.geom(g).name.startswith(LOAD)}
    load0 = scenario.world.body_pose(LOAD + "body")[0]
    while runner.time < start + reference.duration:
        runner.step()
        tau = runner.time - start
        taus.append(tau)
        errors.append(runner.hook_end() - reference.hook_position(min(tau, reference.duration)))
        lifted.append(runner.grasp.lifted and runner.grasp.with_hook)
        rings.append(data.site(LOAD + "ring_centre").xpos.copy())
        cups.append(runner.hook_cup())
        frames.append(data.site(LOAD + "ring_centre").xmat.reshape(3, 3).copy())
        if contact is None:
            pairs = {(int(c.geom1), int(c.geom2)) for c in data.contact[: data.ncon]}
            touching = [
                (model.geom(a).name, model.geom(b).name)
                for a, b in pairs
                if {a, b} & hook_geoms and {a, b} & load_geoms
            ]
            if touching:
                contact = tau
    taus, errors = np.array(taus), np.array(errors)
    t_g = reference.grasp_time
    at_grasp = np.array([np.interp(t_g, taus, errors[:, j]) for j in range(3)])
    k_g = int(np.argmin(np.abs(taus - t_g)))
    forecast_error = rings[k_g] - reference.hook_position(t_g)
    cup_to_ring = cups[k_g] - rings[k_g]
    target = np.array(mission.target.position_m)
    load1 = scenario.world.body_pose(LOAD + "body")[0]
    result = {
        "grasp_error": float(np.linalg.norm(at_grasp)),
        "grasp_error_xyz": at_grasp,
        "planned_grasp": t_g,
        "detected": runner.grasp.grasped,
        "detected_time": None if runner.grasp.time is None else runner.grasp.time - start,
        "carried_s": float(np.sum(lifted) * runner.period),
        "target_distance_before": float(np.linalg.norm(load0[:2] - target[:2])),
        "target_distance_after": float(np.linalg.norm(load1[:2] - target[:2])),
        "worst_before_grasp": float(np.linalg.norm(errors[taus < t_g], axis=1).max()),
        "first_contact": contact,
        "forecast_error": forecast_error,
        "cup_to_ring": cup_to_ring,
        "worst_before_contact": float(
            np.linalg.norm(errors[(taus > TRACKING_FROM) & (taus < (contact or t_g))], axis=1).max()
        ),
        "worst_last_second": float(
            np.linalg.norm(
                errors[(taus > (contact or t_g) - 1.0) & (taus < (contact or t_g))], axis=1
            ).max()
        ),
        "plan_message": flight.plan.message,
        "first_contact_geoms": touching,
        "trace": {
            "time": taus,
            "cup": np.array(cups),
            "ring": np.array(rings),
            "ring_frame": np.array(frames),
            "reference": reference,
            "flight": flight,
        },
    }
    print(
        f"\n{name} (inertia × {inertia_scale}): hook error at the planned grasp "
        f"{result['grasp_error'] * 1e3:.1f} mm {np.round(at_grasp * 1e3, 1)} at {t_g:.2f} s; "
        f"worst before it {result['worst_before_grasp'] * 1e3:.0f} mm; first hook-payload "
        f"contact at {contact} s, worst error from {TRACKING_FROM} s to then "
        f"{result['worst_before_contact'] * 1e3:.1f} mm, in its last second "
        f"{result['worst_last_second'] * 1e3:.1f} mm; detector: grasped "
        f"{result['detected']} at {result['detected_time']} s, payload with the hook "
        f"{result['carried_s']:.2f} s; payload to target {result['target_distance_before']:.2f}"
        f" → {result['target_distance_after']:.2f} m; at the planned grasp the ring centre "
        f"minus the planned hook point {np.round(forecast_error * 1e3, 1)} mm, the hook cup "
        f"minus the ring centre {np.round(cup_to_ring * 1e3, 1)} mm"
    )
    return result


def check_tracking(result: dict) -> None:
    """What the firmware answers for: tracking the plan until the hook touches the payload."""
    assert result["worst_last_second"] < 0.01
    assert result["worst_before_contact"] < 0.03


def check(result: dict) -> None:
    assert result["grasp_error"] < HOOK_RADIUS
    # the hook meets the payload at the planned grasp, not on the way (flight 2 touched the
    # loop's post 2 s early while the plan's Phase 2 sat on the payload, see
    # GraspTask.phase2_standoff_m)
    assert result["first_contact"] is not None
    assert result["first_contact"] >= result["planned_grasp"] - 0.2
    assert result["detected"]
    assert result["detected_time"] >= result["planned_grasp"] - 0.2
    assert result["carried_s"] > 0.5
    assert result["target_distance_after"] < 0.3 * result["target_distance_before"]


MISSIONS = ("flight_1", "flight_2", "flight_3", "rough_terrain")
"""Every shipped mission; the rough terrain is revealed in advance here."""

_flights: dict = {}


def flown(name: str, inertia_scale: float = 1.0) -> dict:
    """``fly_mission`` once per mission and inertia, shared by the tests of this module."""
    key = (name, inertia_scale)
    if key not in _flights:
        _flights[key] = fly_mission(name, inertia_scale)
    return _flights[key]


@pytest.mark.slow
@pytest.mark.parametrize("name", MISSIONS)
def test_the_firmware_tracks_the_plan_until_the_hook_touches_the_payload(name):
    """Measured (2 ms step, seed 0, nominal inertia), the worst hook error from 2.5 s to the
    first hook-payload contact and in its last second: flight_1 2.4 / 2.1 mm, flight_2
    3.7 / 2.4 mm, flight_3 6.1 / 3.5 mm, rough_terrain 2.6 / 1.9 mm."""
    check_tracking(flown(name))


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "scale"),
    [
        ("flight_1", 1.0),
        ("flight_1", 0.8),
        ("flight_1", 1.2),
        ("flight_2", 1.0),
        ("flight_2", 0.8),
        ("flight_2", 1.2),
        ("flight_3", 1.0),
        ("flight_3", 0.8),
        ("flight_3", 1.2),
        ("rough_terrain", 1.0),
        ("rough_terrain", 0.8),
        ("rough_terrain", 1.2),
    ],
)
def test_the_hook_grasps_physically_and_carries_the_payload_to_the_target(name, scale):
    """J_x, J_y × scale; at 0.8, J_z × 0.8 as well (J_x + J_y ≥ J_z must hold).

    Measured (hook error at the planned grasp; first hook-payload contact; grasp detected;
    payload with the hook; payload to target, start → end), scales 1.0 / 0.8 / 1.2:

    - flight_1 (grasp at 6.10 s): 0.9 / 1.0 / 0.9 mm; contact 6.118 s; detected 6.50 s;
      7.68 s carried; 0.54 → 0.02 m. When the plan's thrust reference was the unloaded
      hover up to the window's end, the plan grasped at 8.15 s and turned to the target at
      once: the J slid sideways out of the ring, the payload stayed on the trailer at 1.0
      and 0.8 (see ``GraspProblem.input_reference``);
    - flight_2 (6.65 s): 1.9 / 1.9 / 2.0 mm; contact 6.664 s; detected 7.23 s; 6.37 s
      carried; 0.41 → 0.01 m. With the paper's Phase 2 reference (phase2_standoff_m = 0) the
      J touched the loop's post 2 s before the grasp and was 30 mm off at it;
    - flight_3 (4.55 s): 3.3 / 3.7 / 3.1 mm; contact 4.572 s; detected 4.96 s; 7.66 s;
      0.41 → 0.00 m;
    - rough_terrain (8.70 s): 1.7 / 1.7 / 1.8 mm; contact 8.74 s; detected 9.10 s; 7.45 s;
      1.23 → 0.01 m.
    """
    check(flown(name, scale))
