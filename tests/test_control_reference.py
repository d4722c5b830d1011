"""The reference ξ*(t), u*(t), m_L(t) of a plan in the drone's representation (Sec. IV)."""

import numpy as np
import pytest
from test_control_cases import STEP, feasible_plan

from groundstation.control.reference import ControlError, reference_from_plan
from groundstation.errors import ShapeError
from groundstation.model.dynamics import HookedQuadrotor, rk4


@pytest.fixture(scope="module")
def model():
    return HookedQuadrotor()


@pytest.fixture(scope="module")
def plan(model):
    return feasible_plan(model)


@pytest.fixture(scope="module")
def reference(model, plan):
    return reference_from_plan(model, plan.times, plan.hook_states, plan.inputs, plan.load_masses)


def test_reference_reproduces_the_plan_nodes(model, plan, reference):
    drone_nodes = np.array([model.drone_state(x) for x in plan.hook_states])
    assert np.max(np.abs(reference.state(plan.times) - drone_nodes)) < 1e-12
    assert np.max(np.abs(reference.hook_position(plan.times) - plan.hook_states[:, 0:3])) < 1e-12
    midpoints = plan.times[:-1] + STEP / 2
    assert np.max(np.abs(reference.input(midpoints) - plan.inputs)) < 1e-12
    # scalar and vector calls agree
    t = 1.2345
    assert np.array_equal(reference.state(t), reference.state(np.array([t]))[0])
    assert np.array_equal(reference.input(t), reference.input(np.array([t]))[0])


def test_grasp_is_a_break_with_a_continuous_state(plan, reference):
    t_g = plan.times[plan.grasp_index]
    assert reference.grasp_time == t_g
    assert reference.breaks == (0.0, t_g, plan.times[-1])
    assert np.max(np.abs(reference.state(t_g, segment=0) - reference.state(t_g, segment=1))) < 1e-12
    # the input jumps from the last pre-grasp stage to the first post-grasp one
    assert np.allclose(reference.input(t_g, segment=0), plan.inputs[plan.grasp_index - 1])
    assert np.allclose(reference.input(t_g), plan.inputs[plan.grasp_index])
    thrust_jump = reference.input(t_g)[0] - reference.input(t_g, segment=0)[0]
    assert thrust_jump > 0.5  # the payload's weight, 0.1 kg × g, minus feedback
    # the mass is right-continuous at the grasp
    before, after = plan.load_masses[0], plan.load_masses[-1]
    assert reference.load_mass(t_g - 1e-9) == before
    assert reference.load_mass(t_g) == after
    assert np.array_equal(reference.load_mass(np.array([0.0, t_g, 7.0])), [before, after, after])


def test_reference_slope_is_the_model_at_the_nodes(model, plan, reference):
    for k in (0, 17, plan.grasp_index - 1, plan.grasp_index + 3, len(plan.times) - 1):
        t = plan.times[k]
        slope = reference.state_rate(t)
        f = model.drone_derivative(reference.state(t), reference.input(t), reference.load_mass(t))
        assert np.max(np.abs(slope - f)) < 1e-12


def test_reference_follows_the_true_motion_between_nodes(model, plan, reference):
    """Integrate the model inside stages at 5 ms and compare with the spline."""
    fine = rk4(model.hook_dynamics, STEP / 10)
    worst = np.zeros(16)
    for k in range(0, len(plan.inputs), 9):
        x = plan.hook_states[k]
        for j in range(1, 10):
            x = np.asarray(fine(x, plan.inputs[k], plan.load_masses[k])).ravel()
            t = plan.times[k] + j * STEP / 10
            worst = np.maximum(worst, np.abs(model.drone_state(x) - reference.state(t)))
    print(
        f"\nspline vs model inside stages: position {worst[0:3].max():.1e} m, "
        f"velocity {worst[3:6].max():.1e} m/s, attitude {worst[6:9].max():.1e} rad, "
        f"body rates {worst[9:12].max():.1e} rad/s, rod {worst[12:14].max():.1e} rad"
    )
    assert worst[0:3].max() < 1e-6
    assert worst[3:6].max() < 1e-4
    assert worst[6:9].max() < 1e-4
    assert worst[9:12].max() < 5e-3
    assert worst[12:16].max() < 1e-3


def test_reference_holds_its_end_values(plan, reference):
    assert np.array_equal(reference.state(-1.0), reference.state(0.0))
    assert np.array_equal(reference.state(100.0), reference.state(plan.times[-1]))
    assert np.array_equal(reference.input(100.0), plan.inputs[-1])
    assert np.array_equal(reference.input(-5.0), plan.inputs[0])
    assert reference.duration == pytest.approx(7.0)


def test_yaw_through_pi_is_unwrapped(model):
    plan = feasible_plan(model, start_yaw=np.pi - 0.3)
    wrapped = plan.hook_states.copy()
    wrapped[:, 8] = np.pi - np.mod(np.pi - wrapped[:, 8], 2 * np.pi)
    assert np.max(np.abs(np.diff(wrapped[:, 8]))) > 6.0, "the plan must cross ±π"
    reference = reference_from_plan(model, plan.times, wrapped, plan.inputs, plan.load_masses)
    yaw = reference.state(np.linspace(0, 7, 1401))[:, 8]
    assert np.max(np.abs(np.diff(yaw))) < 0.01
    assert np.allclose(reference.state(plan.times)[:, 8], plan.hook_states[:, 8])


def test_constant_mass_gives_one_segment(model, plan):
    masses = np.full(len(plan.inputs), plan.load_masses[0])
    reference = reference_from_plan(model, plan.times, plan.hook_states, plan.inputs, masses)
    assert reference.grasp_time is None
    assert len(reference.segments) == 1


def test_one_stage_segment_after_a_late_grasp(model, plan):
    masses = plan.load_masses.copy()
    masses[:] = masses[0]
    masses[-1] += 0.1
    reference = reference_from_plan(model, plan.times, plan.hook_states, plan.inputs, masses)
    assert reference.grasp_index == len(plan.inputs) - 1
    assert np.array_equal(reference.input(reference.end_time), plan.inputs[-1])
    assert np.array_equal(reference.input(np.array([6.96, 7.0])), plan.inputs[[-1, -1]])
    assert np.allclose(reference.state(plan.times[-2:]), reference.node_states[-2:], atol=1e-12)


def test_bad_plans_are_refused(model, plan):
    args = (plan.times, plan.hook_states, plan.inputs, plan.load_masses)
    with pytest.raises(ShapeError, match=r"inputs: expected \(140, 4\)"):
        reference_from_plan(model, *args[:2], plan.inputs[:-1], args[3])
    twice = plan.load_masses.copy()
    twice[100:] = 0.5
    with pytest.raises(ControlError, match="at most once"):
        reference_from_plan(model, *args[:3], twice)
    uneven = plan.times.copy()
    uneven[5] += 0.01
    with pytest.raises(ControlError, match="uniform"):
        reference_from_plan(model, uneven, *args[1:])
    with pytest.raises(ControlError, match="positive"):
        reference_from_plan(model, *args[:3], -plan.load_masses)
    reference = reference_from_plan(model, *args)
    with pytest.raises(ControlError, match="segment"):
        reference.state(1.0, segment=2)
    with pytest.raises(ShapeError):
        reference.state(np.nan)
