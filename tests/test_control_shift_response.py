"""The shift response M(τ): the hook's displacement at the grasp per unit shift of the reference.

Checked against the nonlinear closed loop on the CasADi model, flown by the onboard law with
its reference shifted as the firmware shifts it (a critically damped filter from τ on).
"""

import math

import numpy as np
import pytest
from test_control_cases import feasible_plan

from groundstation.control.closed_loop import simulate_closed_loop
from groundstation.control.lqr import Linearization, solve_lqr
from groundstation.control.onboard import OnboardController, TrackingSource
from groundstation.control.reference import ControlError, reference_from_plan
from groundstation.control.shift_response import (
    SHIFT_BANDWIDTH_RAD_S,
    ShiftResponse,
    shift_response,
)
from groundstation.model.dynamics import HookedQuadrotor


@pytest.fixture(scope="module")
def flight():
    model = HookedQuadrotor()
    plan = feasible_plan(model, duration=5.0, grasp_time=3.5)
    reference = reference_from_plan(
        model, plan.times, plan.hook_states, plan.inputs, plan.load_masses
    )
    linearization = Linearization(model)
    schedule = solve_lqr(reference, linearization).schedule
    response = shift_response(reference, schedule, linearization, grasp_time=reference.grasp_time)
    return model, reference, schedule, response


def shifted_source(reference, schedule, asked, from_time):
    """The firmware's reference: shifted by the filter's step response to ``asked`` from
    ``from_time`` on, its rate added to the reference velocity."""
    w = SHIFT_BANDWIDTH_RAD_S

    def reference_of(t):
        xi, u = reference.state(float(t)).copy(), reference.input(float(t))
        age = max(0.0, t - from_time)
        xi[0:3] += asked * (1 - (1 + w * age) * math.exp(-w * age))
        xi[3:6] += asked * w * w * age * math.exp(-w * age)
        return xi, u

    return TrackingSource(reference_of, schedule.gain)


def hook_at_grasp(model, reference, source):
    """The rod end's error at the grasp (the response is computed for it: c = 0)."""
    controller = OnboardController(source, model.params.limits)
    result = simulate_closed_loop(model, controller, reference, reference.state(0.0))
    return result.hook_error_at(reference.grasp_time)


@pytest.mark.parametrize("ahead", [0.5, 1.0, 1.3, 2.0])
def test_the_response_predicts_the_nonlinear_loop(flight, ahead):
    model, reference, schedule, response = flight
    asked = np.array([0.02, -0.015, 0.01])
    grasp = reference.grasp_time
    base = hook_at_grasp(model, reference, TrackingSource.from_schedule(reference, schedule))
    moved = hook_at_grasp(
        model, reference, shifted_source(reference, schedule, asked, grasp - ahead)
    )
    predicted = response.at(ahead) @ asked
    print(f"\n{ahead} s ahead: hook moved {1e3 * (moved - base)} mm, predicted {1e3 * predicted}")
    assert np.linalg.norm(moved - base - predicted) < 0.02 * np.linalg.norm(asked)


def test_the_pendulum_overshoots_then_the_hook_cannot_follow(flight):
    _, _, _, response = flight
    horizontal = [response.at(a)[0, 0] for a in (0.3, 0.6, 1.3, 2.5)]
    assert abs(horizontal[0]) < 0.1  # too late: the hook no longer moves across
    assert horizontal[1] < 0.6
    assert horizontal[2] > 1.2  # a shift asked about one swing before overshoots
    assert response.at(0.0) == pytest.approx(np.zeros((3, 3)))
    assert response.at(10.0) == pytest.approx(response.response[-1])


def test_bad_inputs_are_refused(flight):
    _, reference, schedule, _ = flight
    with pytest.raises(ControlError, match="window_s"):
        shift_response(
            reference, schedule, Linearization(HookedQuadrotor()),
            grasp_time=reference.grasp_time, window_s=0.0,
        )  # fmt: skip
    with pytest.raises(ControlError, match="ahead_s"):
        ShiftResponse(np.array([0.1, 0.2]), np.zeros((2, 3, 3)))


def test_the_response_is_taken_at_the_plans_grasp_node(flight):
    """A plan's mass switches one stage after its grasp node; the response is taken at the
    node, where the guidance aims the cup."""
    model, reference, schedule, _ = flight
    node = reference.grasp_time - 0.05
    response = shift_response(reference, schedule, Linearization(model), grasp_time=node)
    asked, ahead = np.array([0.02, -0.015, 0.01]), 0.6
    source = TrackingSource.from_schedule(reference, schedule)
    shifted = shifted_source(reference, schedule, asked, node - ahead)

    def hook_at_node(source):
        controller = OnboardController(source, model.params.limits)
        result = simulate_closed_loop(model, controller, reference, reference.state(0.0))
        return result.hook_error_at(node)

    moved = hook_at_node(shifted) - hook_at_node(source)
    assert np.linalg.norm(moved - response.at(ahead) @ asked) < 0.02 * np.linalg.norm(asked)
    with pytest.raises(ControlError, match="first segment"):
        shift_response(reference, schedule, Linearization(model),
                       grasp_time=reference.grasp_time + 0.05)  # fmt: skip
