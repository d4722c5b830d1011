"""The robustness analysis on the quadrotor: LFT checks, ρ* against nonlinear Monte-Carlo.

The reference is a dynamically feasible plan made by simulating the model
(``test_control_cases.feasible_plan``), with the grasp in the middle.
"""

import time
from dataclasses import replace

import numpy as np
import pytest
from test_control_cases import feasible_plan

from groundstation.control import Linearization, perturbed_params, reference_from_plan, solve_lqr
from groundstation.model.dynamics import HookedQuadrotor
from groundstation.model.params import JointFriction
from groundstation.robust.analysis import (
    AnalysisSettings,
    Route,
    analyze_reference,
)
from groundstation.robust.lft import ParameterSensitivity, uncertain_closed_loop
from groundstation.robust.montecarlo import MonteCarloOptions


def case(duration: float = 3.0, grasp_time: float = 1.5):
    model = HookedQuadrotor()
    plan = feasible_plan(model, duration=duration, grasp_time=grasp_time)
    reference = reference_from_plan(
        model, plan.times, plan.hook_states, plan.inputs, plan.load_masses
    )
    schedule = solve_lqr(reference, Linearization(model)).schedule
    return model, reference, schedule


def test_parameter_sensitivity_matches_finite_differences():
    model, reference, _ = case()
    t = np.array([0.7])
    sensitivity = ParameterSensitivity(model).along_many(reference, t, 0)
    xi, u, m_l = reference.state(0.7, 0), reference.input(0.7, 0), reference.load_mass(0.7, 0)
    for i, name in enumerate(("inertia_x", "inertia_y", "friction")):
        h = 1e-5
        up = HookedQuadrotor(perturbed_params(model.params, **{name: 1 + h}))
        down = HookedQuadrotor(perturbed_params(model.params, **{name: 1 - h}))
        step = 2 * h * ParameterSensitivity(model).nominal[i]
        df = (up.drone_derivative(xi, u, m_l) - down.drone_derivative(xi, u, m_l)) / step
        a_up, b_up = Linearization(up).jacobians(xi, u, m_l)
        a_down, b_down = Linearization(down).jacobians(xi, u, m_l)
        da, db, dfs = sensitivity[i]
        scale = max(1.0, np.abs(da).max())
        assert np.abs(dfs[0] - df).max() <= 1e-5 * max(1.0, np.abs(df).max())
        assert np.abs(da[0] - (a_up - a_down) / step).max() <= 1e-5 * scale
        assert np.abs(db[0] - (b_up - b_down) / step).max() <= 1e-5 * max(1.0, np.abs(db).max())


def test_lft_channels_are_exact_and_sized_like_the_paper():
    model, reference, schedule = case()
    plant = uncertain_closed_loop(model, reference, schedule)
    assert plant.channel_sizes[:2] == (3, 3)  # J_x and J_y act through the three rows of ω̇
    assert plant.factor_residual < 1e-9
    k = 40
    t = plant.times[k]
    gain = schedule.gain(float(t))
    widths = (3e-4, 3e-4, 0.1)
    sensitivity = ParameterSensitivity(model).along_many(reference, np.array([t]), 0)
    edges = np.cumsum((0, *plant.channel_sizes))
    for i, (da, db, df) in enumerate(sensitivity):
        expected = widths[i] * np.hstack([da[0] - db[0] @ gain, df[0][:, None]])
        block = slice(edges[i], edges[i + 1])
        rebuilt = plant.uncertainty_input[:16, block] @ plant.uncertainty_output[k, block]
        assert np.allclose(rebuilt, expected, atol=1e-9 * np.abs(expected).max())

    paper = HookedQuadrotor(
        replace(model.params, hook=replace(model.params.hook, friction_model=JointFriction.PAPER))
    )
    plan = feasible_plan(model, duration=3.0, grasp_time=1.5)
    paper_reference = reference_from_plan(
        paper, plan.times, plan.hook_states, plan.inputs, plan.load_masses
    )
    paper_plant = uncertain_closed_loop(paper, paper_reference, schedule)
    assert paper_plant.channel_sizes == (3, 3, 2)  # the paper's n_1 = n_2 = 3, n_3 = 2


def test_bound_covers_the_nonlinear_monte_carlo():
    model, reference, schedule = case()
    settings = AnalysisSettings(iterations=12, monte_carlo=MonteCarloOptions(random_samples=2))
    started = time.perf_counter()
    result = analyze_reference(model, reference, schedule, settings)
    total = time.perf_counter() - started
    flights = result.monte_carlo
    adversarial = [s.hook_error for s in flights.samples if s.kind == "adversarial"]
    print(
        f"\nrealistic case (t_g = {result.grasp_time:.2f} s, channels {result.channel_sizes}): "
        f"rho* = {100 * result.radius:.3f} cm in {result.bound_time:.1f} s (Riccati route); "
        f"Monte-Carlo worst {100 * result.monte_carlo_worst:.3f} cm over "
        f"{len(flights.samples)} flights ({100 * max(adversarial):.3f} cm adversarial) in "
        f"{flights.solve_time:.1f} s; ratio {result.ratio:.3f}; total {total:.1f} s"
    )
    assert result.monte_carlo_worst <= result.radius
    assert max(adversarial) >= max(s.hook_error for s in flights.samples if s.kind == "random")


@pytest.mark.slow
def test_sdp_route_at_the_papers_lft_size_against_the_riccati_route():
    """The gridded SDP on the quadrotor at a size it can solve here: the paper's LFT (joint
    friction of the paper, channels (3, 3, 2), no reference forcing: 32 extended states)
    and N = 5 points (minutes with Clarabel; N = 50 on the default 45-state LFT does not
    finish in hours). At so coarse a grid the SDP's own value and the Riccati check of its
    multiplier on the whole interval may differ either way (here 18.4 and 11.9 cm; on
    flight_1 3.5 and 8.4 cm), and the Riccati route's own search is no worse than that
    check."""
    model = HookedQuadrotor()
    paper = HookedQuadrotor(
        replace(model.params, hook=replace(model.params.hook, friction_model=JointFriction.PAPER))
    )
    plan = feasible_plan(model, duration=3.0, grasp_time=1.5)
    reference = reference_from_plan(
        paper, plan.times, plan.hook_states, plan.inputs, plan.load_masses
    )
    schedule = solve_lqr(reference, Linearization(paper)).schedule
    settings = AnalysisSettings(
        route=Route.SDP, points=5, reference_forcing=False, monte_carlo=None
    )
    sdp = analyze_reference(paper, reference, schedule, settings)
    riccati = analyze_reference(paper, reference, schedule, replace(settings, route=Route.RICCATI))
    print(
        f"\nSDP(N=5): rho* = {100 * sdp.grid_radius:.3f} cm at the grid points; Riccati "
        f"check with its multiplier {100 * sdp.radius:.3f} cm ({sdp.bound_time:.0f} s); "
        f"Riccati route {100 * riccati.radius:.3f} cm ({riccati.bound_time:.0f} s)"
    )
    assert sdp.channel_sizes == (3, 3, 2)
    assert riccati.radius <= sdp.radius * (1 + 1e-3)
