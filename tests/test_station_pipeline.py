"""The station's pure core: trackers, the state ξ from mocap, the dolly estimate, the grasp test."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.config.mission_file import default_mission
from groundstation.errors import ConfigError
from groundstation.estimate.tracks import (
    BodyTrack,
    GraspCriteria,
    GraspWatch,
    TrackingFilter,
    dolly_from_drawbar,
    drone_state,
    grasp_step,
    ring_centre,
    track_body,
    track_rod,
)
from groundstation.geometry import (
    hook_position,
    quaternion_from_matrix,
    roll_pitch_yaw,
    rotation_matrix,
)
from groundstation.model.dynamics import HookedQuadrotor
from groundstation.scenario import Scenario
from groundstation.twin.predictor import measure
from groundstation.twin.world import UGV

FILTER = TrackingFilter()
RATE = 240.0


def yaw_quaternion(yaw: float) -> np.ndarray:
    return np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])


def test_a_noisy_constant_velocity_is_recovered_by_filtering():
    rng = np.random.default_rng(1)
    velocity, rate = np.array([0.5, -0.2, 0.1]), 0.8
    track = None
    for k in range(480):
        t = k / RATE
        position = velocity * t + rng.normal(0, 0.0005, 3)
        track = track_body(track, position, yaw_quaternion(rate * t), t, FILTER)
    raw = np.diff(rng.normal(0, 0.0005, (2, 3)), axis=0)[0] * RATE  # what a difference gives
    assert np.linalg.norm(track.velocity - velocity) < 0.02 < np.linalg.norm(raw)
    assert track.angular_velocity == pytest.approx([0, 0, rate], abs=1e-3)


def test_a_gap_restarts_the_track_at_rest():
    track = track_body(None, [0, 0, 0], [0, 0, 0, 1], 0.0, FILTER)
    track = track_body(track, [0.01, 0, 0], [0, 0, 0, 1], 0.01, FILTER)
    assert np.linalg.norm(track.velocity) > 0
    later = track_body(track, [1.0, 0, 0], [0, 0, 0, 1], 5.0, FILTER)
    assert np.all(later.velocity == 0) and np.all(later.position == [1.0, 0, 0])


def test_filter_gains_are_checked():
    with pytest.raises(ConfigError):
        TrackingFilter(position_gain=0.1, velocity_gain=0.2)


@settings(max_examples=50, deadline=None)
@given(st.floats(-1.2, 1.2), st.floats(-0.5, 0.5), st.floats(-3.0, 3.0))
def test_rpy_of_a_quaternion_inverts_the_models_rotation(roll, pitch, yaw):
    import casadi as ca

    from groundstation.model.dynamics import rotation_matrix as model_rotation

    matrix = np.asarray(ca.DM(model_rotation([roll, pitch, yaw])))
    quaternion = quaternion_from_matrix(matrix, "xyzw")
    assert rotation_matrix(quaternion, "xyzw") == pytest.approx(matrix, abs=1e-9)
    assert roll_pitch_yaw(quaternion, "xyzw") == pytest.approx([roll, pitch, yaw], abs=1e-9)


def test_drone_state_and_hook_position_agree_with_the_model():
    model = HookedQuadrotor()
    alpha, beta = 0.2, -0.3
    # the rod's body z axis points from the hook to the joint: q = −R e3
    q = np.array([-math.cos(alpha) * math.sin(beta), math.sin(alpha),
                  -math.cos(alpha) * math.cos(beta)])  # fmt: skip
    z_axis = -q
    x_axis = np.cross([0, 1.0, 0], z_axis)
    x_axis /= np.linalg.norm(x_axis)
    rod_axes = np.column_stack([x_axis, np.cross(z_axis, x_axis), z_axis])
    rod_quaternion = quaternion_from_matrix(rod_axes, "xyzw")
    drone = BodyTrack(0.0, np.array([1.0, 1.0, 1.1]), np.zeros(3), yaw_quaternion(0.4),
                      np.zeros(3))  # fmt: skip
    rod = track_rod(None, rod_quaternion, 0.0, FILTER)
    xi = drone_state(drone, rod)
    assert xi[12:14] == pytest.approx([alpha, beta])
    assert xi[8] == pytest.approx(0.4)
    hook = model.hook_state(xi)[0:3]
    assert hook_position(drone.position, rod.angles, model.params.hook.length) == pytest.approx(
        hook
    )


def _track(body, t=0.0) -> BodyTrack:
    w, x, y, z = body.quaternion
    return BodyTrack(t, body.position, body.velocity, np.array([x, y, z, w]),
                     body.angular_velocity)  # fmt: skip


def test_the_dolly_estimate_matches_the_twins_dolly():
    scenario = Scenario.from_mission(default_mission())
    scenario.drive(3.0)
    truth = measure(scenario.world, scenario.controller)
    hitch = scenario.world.model.body(UGV + "drawbar").pos
    dolly = dolly_from_drawbar(_track(truth.car), _track(truth.trailer), hitch)
    true_dolly = _track(truth.dolly)
    assert dolly.position == pytest.approx(true_dolly.position, abs=1e-6)
    assert rotation_matrix(dolly.quaternion_xyzw, "xyzw") == pytest.approx(
        rotation_matrix(true_dolly.quaternion_xyzw, "xyzw"), abs=0.02
    )
    assert dolly.angular_velocity[2] == pytest.approx(true_dolly.angular_velocity[2], abs=0.05)


def test_the_grasp_needs_lift_hook_and_common_motion_held_for_a_while():
    criteria = GraspCriteria()
    rest = 0.2
    hook = np.array([0.0, 0.0, 0.3 + ring_centre(_payload(0.0)).tolist()[2] - 0.0])
    watch = GraspWatch()
    for k in range(100):
        t = k * 0.01
        payload = _payload(0.05, t)
        hook = ring_centre(payload)
        watch = grasp_step(watch, t, hook, payload.velocity, payload, rest, criteria)
    assert watch.grasped_at == pytest.approx(0.0)
    resting = _payload(0.0)
    assert grasp_step(GraspWatch(), 0.0, ring_centre(resting), np.zeros(3), resting, rest,
                      criteria) == GraspWatch()  # fmt: skip
    far = grasp_step(GraspWatch(), 0.0, ring_centre(payload) + np.array([0.3, 0, 0]), np.zeros(3),
                     payload, rest, criteria)  # fmt: skip
    assert far == GraspWatch()


def test_a_payload_carried_off_low_counts_as_off_the_trailer():
    """Carried away below the plate's height: not lifted, but far from its seat."""
    criteria, rest, seat = GraspCriteria(), 0.2, np.array([0.0, 0.0, 0.2])
    watch = GraspWatch()
    for k in range(100):
        t = k * 0.01
        payload = BodyTrack(t, np.array([0.3 + 0.3 * t, 0.0, 0.15]), np.array([0.3, 0, 0]),
                            np.array([0.0, 0, 0, 1]), np.zeros(3))  # fmt: skip
        watch = grasp_step(watch, t, ring_centre(payload), payload.velocity, payload, rest,
                           criteria, seat)  # fmt: skip
    assert watch.grasped_at == pytest.approx(0.0)
    on_seat = BodyTrack(0.0, seat.copy(), np.zeros(3), np.array([0.0, 0, 0, 1]), np.zeros(3))
    assert grasp_step(GraspWatch(), 0.0, ring_centre(on_seat), np.zeros(3), on_seat, rest,
                      criteria, seat) == GraspWatch()  # fmt: skip


def test_a_payload_raised_by_the_terrain_on_its_seat_is_not_grasped():
    """The trailer on a 10 cm bump lifts the payload with it: the seat rose too."""
    criteria, rest = GraspCriteria(), 0.2
    seat = np.array([0.0, 0.0, 0.3])
    watch = GraspWatch()
    for k in range(100):
        t = k * 0.01
        payload = BodyTrack(t, seat + np.array([0.0, 0.0, 0.005]), np.array([0.3, 0, 0]),
                            np.array([0.0, 0, 0, 1]), np.zeros(3))  # fmt: skip
        watch = grasp_step(watch, t, ring_centre(payload), payload.velocity, payload, rest,
                           criteria, seat)  # fmt: skip
    assert watch == GraspWatch()
    lifted = BodyTrack(0.0, seat + np.array([0.0, 0.0, 0.05]), np.array([0.3, 0, 0]),
                       np.array([0.0, 0, 0, 1]), np.zeros(3))  # fmt: skip
    watch = GraspWatch()
    for k in range(30):
        watch = grasp_step(watch, k * 0.01, ring_centre(lifted), lifted.velocity, lifted, rest,
                           criteria, seat)  # fmt: skip
    assert watch.grasped_at == pytest.approx(0.0)


def _payload(lift: float, t: float = 0.0) -> BodyTrack:
    return BodyTrack(t, np.array([0.0, 0.0, 0.2 + lift]), np.array([0.3, 0, 0]),
                     np.array([0.0, 0, 0, 1]), np.zeros(3))  # fmt: skip


def test_the_numeric_cup_is_the_planner_s_cup():
    """The mocap path's cup (numbers) and the planner's (CasADi) are one geometry."""
    import casadi as ca

    from groundstation.geometry import hook_cup_position
    from groundstation.plan.problem import GraspTask, cup_position

    rng = np.random.default_rng(4)
    for _ in range(20):
        state = np.zeros(16)
        state[0:3] = rng.uniform(-1, 1, 3)
        state[8] = rng.uniform(-np.pi, np.pi)
        state[12:14] = rng.uniform(-0.6, 0.6, 2)
        planned = np.asarray(cup_position(ca.DM(state), GraspTask.hook_cup_m)).ravel()
        measured = hook_cup_position(state[0:3], state[12:14], state[8], GraspTask.hook_cup_m)
        assert measured == pytest.approx(planned, abs=1e-12)
