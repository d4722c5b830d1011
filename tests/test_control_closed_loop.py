"""The tracking closed loop on the CasADi model: convergence and the hook error at the grasp.

The hook radius is 2.3 cm (paper Sec. VI); a grasp needs the hook error well inside it.
"""

import numpy as np
import pytest
from test_control_cases import feasible_plan, make_bundle

from drivers.protocol.bundle import decode_bundle, encode_bundle
from groundstation.bundling import bundle_tracking_source
from groundstation.control.closed_loop import (
    ClosedLoopOptions,
    perturbed_params,
    simulate_closed_loop,
)
from groundstation.control.lqr import Linearization, solve_lqr
from groundstation.control.onboard import OnboardController, TrackingSource
from groundstation.control.reference import ControlError, reference_from_plan
from groundstation.model.dynamics import HookedQuadrotor

PAYLOAD_MASS = 0.1
NOISE = (1e-3,) * 3 + (5e-3,) * 3 + (2e-3,) * 3 + (1e-2,) * 3 + (5e-3,) * 2 + (2e-2,) * 2
"""Estimate noise: 1 mm, 5 mm/s, 2 mrad, 10 mrad/s, 5 mrad on the rod, 20 mrad/s on its rates."""


@pytest.fixture(scope="module")
def nominal():
    return HookedQuadrotor()


@pytest.fixture(scope="module")
def flight(nominal):
    plan = feasible_plan(nominal, payload_mass=PAYLOAD_MASS)
    reference = reference_from_plan(
        nominal, plan.times, plan.hook_states, plan.inputs, plan.load_masses
    )
    solution = solve_lqr(reference, Linearization(nominal))
    controller = OnboardController(
        TrackingSource.from_schedule(reference, solution.schedule), nominal.params.limits
    )
    return reference, controller, solution.schedule


def perturbed_start(reference):
    """5 cm / −4 cm / 3 cm off in position, 0.1 rad in yaw, 0.05 rad on the rod."""
    xi = reference.state(reference.start_time).copy()
    xi[0:3] += [0.05, -0.04, 0.03]
    xi[8] += 0.1
    xi[12] += 0.05
    return xi


def payload_mass_schedule(nominal, reference, scale):
    hook = nominal.params.hook.hook_mass
    t_g = reference.grasp_time
    return lambda t: hook if t < t_g else hook + scale * PAYLOAD_MASS


def test_on_the_reference_the_loop_stays_on_it(nominal, flight):
    reference, controller, _ = flight
    result = simulate_closed_loop(nominal, controller, reference, reference.state(0.0))
    error = result.grasp_error
    worst = np.linalg.norm(result.hook_errors, axis=1).max()
    print(
        f"\nnominal, exact start: hook error at grasp {error * 1e3:.3f} mm, "
        f"worst {worst * 1e3:.3f} mm"
    )
    assert error < 2e-4
    assert worst < 1e-3


@pytest.fixture(scope="module")
def perturbed_run(nominal, flight):
    reference, controller, _ = flight
    return simulate_closed_loop(nominal, controller, reference, perturbed_start(reference))


def test_perturbed_start_converges_and_grasps(flight, perturbed_run):
    reference, _, _ = flight
    result = perturbed_run
    norms = np.linalg.norm(result.hook_errors, axis=1)
    late = norms[result.times > reference.end_time - 0.5].max()
    print(
        f"\nnominal, perturbed start ({norms[0] * 100:.1f} cm): hook error at grasp "
        f"{result.grasp_error * 1e3:.2f} mm, over the last 0.5 s ≤ {late * 1e3:.2f} mm"
    )
    assert norms[0] > 0.05
    assert result.grasp_error < 0.01
    assert late < 0.1 * norms[0]
    assert result.times[-1] == pytest.approx(reference.end_time)
    assert result.inputs.shape == (result.times.size - 1, 4)


@pytest.mark.parametrize(
    ("inertia_x", "inertia_y", "friction", "payload"),
    [(1.2, 1.2, 1.35, 1.0), (0.8, 0.8, 0.65, 1.0), (1.2, 0.8, 0.65, 1.2), (0.8, 1.2, 1.35, 0.8)],
)
def test_grasp_under_parameter_mismatch(nominal, flight, inertia_x, inertia_y, friction, payload):
    reference, controller, _ = flight
    truth = HookedQuadrotor(perturbed_params(nominal.params, inertia_x, inertia_y, friction))
    result = simulate_closed_loop(
        truth,
        controller,
        reference,
        perturbed_start(reference),
        truth_load_mass=payload_mass_schedule(nominal, reference, payload),
    )
    final = np.linalg.norm(result.hook_errors[-1])
    print(
        f"\nJ_x ×{inertia_x}, J_y ×{inertia_y}, b ×{friction}, payload ×{payload}: hook error at "
        f"grasp {result.grasp_error * 1e3:.2f} mm, at the end {final * 1e3:.2f} mm"
    )
    assert result.grasp_error < 0.01
    # no integral action: a payload off by ±20 % leaves a steady offset of about
    # Δm g / K_z after the grasp (the paper's controller has none either)
    assert final < (0.02 if payload == 1.0 else 0.2)


def test_estimate_noise_is_seeded_and_tolerated(nominal, flight):
    reference, controller, _ = flight
    start = perturbed_start(reference)

    def run(seed, duration=None):
        options = ClosedLoopOptions(estimate_noise=NOISE, seed=seed)
        return simulate_closed_loop(
            nominal, controller, reference, start, options=options, duration=duration
        )

    first, again, other = run(4, 0.3), run(4, 0.3), run(5, 0.3)
    assert np.array_equal(first.states, again.states)
    assert not np.array_equal(first.states, other.states)
    assert first.grasp_time == reference.grasp_time and first.times[-1] == pytest.approx(0.3)
    error = run(6).grasp_error
    print(f"\nwith estimate noise: hook error at grasp {error * 1e3:.2f} mm")
    assert error < 0.01


def test_physics_step_must_divide_the_controller_period(nominal, flight):
    reference, controller, _ = flight
    with pytest.raises(ControlError, match="divide"):
        simulate_closed_loop(
            nominal,
            controller,
            reference,
            reference.state(0.0),
            options=ClosedLoopOptions(physics_step=0.0015),
        )
    with pytest.raises(ControlError, match="estimate_noise"):
        ClosedLoopOptions(estimate_noise=(-1.0,) * 16)


def test_two_millisecond_physics_gives_the_same_grasp(nominal, flight, perturbed_run):
    reference, controller, _ = flight
    coarse = simulate_closed_loop(
        nominal,
        controller,
        reference,
        perturbed_start(reference),
        options=ClosedLoopOptions(physics_step=0.002),
    )
    assert abs(perturbed_run.grasp_error - coarse.grasp_error) < 1e-5


def test_flying_the_uploaded_bundle_grasps_like_the_schedule(nominal, flight, perturbed_run):
    """The fake firmware's path: bytes → bundle → the same law; the grasp error barely moves."""
    reference, _, schedule = flight
    uploaded = decode_bundle(encode_bundle(make_bundle(reference, schedule)))
    controller = OnboardController(bundle_tracking_source(uploaded), nominal.params.limits)
    result = simulate_closed_loop(nominal, controller, reference, perturbed_start(reference))
    change = abs(result.grasp_error - perturbed_run.grasp_error)
    print(
        f"\nfrom the bundle: hook error at grasp {result.grasp_error * 1e3:.2f} mm "
        f"(schedule: {perturbed_run.grasp_error * 1e3:.2f} mm)"
    )
    assert change < 2e-4
