"""The SQP's pieces: HPIPM's direct interface, hot starts, Hessian reuse, node predictions."""

from dataclasses import replace

import numpy as np
import pytest
from plan_fixtures import hook_start, short_task, straight_forecast

from groundstation.errors import ConfigError
from groundstation.plan.hpipm import OcpQp
from groundstation.plan.options import PlannerOptions, QpSettings, SqpOptions
from groundstation.plan.planner import GraspPlanner
from groundstation.plan.solve import initial_guess
from groundstation.plan.sqp import SqpSolver


def test_hpipm_solves_a_small_ocp_qp_and_reports_multipliers_as_casadi_does():
    """min ½Σ(x² + u²) over x_{k+1} = x_k + u_k + 1 from x_0 fixed (nx_0 = 0), u ≥ −0.3 on
    stage 1: its solution, and λ with L = f + Σλ_kᵀ(x_k + u_k + 1 − x_{k+1}) stationary."""
    n = 3
    qp = OcpQp(nx=[0, 1, 1, 1], nu=[1, 1, 1, 0], ng=[0, 0, 0, 0])
    qp.A[:n] = 1.0
    qp.B[:n] = 1.0
    qp.b[:n] = 1.0
    qp.Q[:] = 1.0
    qp.R[:] = 1.0
    qp.lbx[:], qp.ubx[:] = -10.0, 10.0
    qp.lbu[:], qp.ubu[:] = -10.0, 10.0
    qp.lbu[1] = -0.3
    assert qp.solve("speed", ric_alg=0)
    x, u, lam = qp.x[1:, 0], qp.u[:n, 0], qp.pi[:n, 0]
    np.testing.assert_allclose(x, [1 + u[0], x[0] + u[1] + 1, x[1] + u[2] + 1], atol=1e-8)
    assert u[1] == pytest.approx(-0.3, abs=1e-6)  # the bound is active
    # stationarity in the free variables: u_0, x_1, u_2, x_2, x_3 (u_1 is at its bound)
    np.testing.assert_allclose(u[0] + lam[0], 0.0, atol=1e-6)
    np.testing.assert_allclose(x[0] + lam[1] - lam[0], 0.0, atol=1e-6)
    np.testing.assert_allclose(u[2] + lam[2], 0.0, atol=1e-6)
    np.testing.assert_allclose(x[1] + lam[2] - lam[1], 0.0, atol=1e-6)
    np.testing.assert_allclose(x[2] - lam[2], 0.0, atol=1e-6)
    assert u[1] + lam[1] > 0  # the lower bound's multiplier holds u_1 up


@pytest.fixture(scope="module")
def planner() -> GraspPlanner:
    return GraspPlanner(short_task())


@pytest.fixture(scope="module")
def problem(planner):
    return planner.problem(straight_forecast(8.0), hook_start())


def _solve(planner, problem, node, solver=None, **options):
    tr = planner.transcription
    lbw, ubw = tr.bounds(problem, node)
    guess = options.pop("guess", None)
    guess = initial_guess(problem, tr, node) if guess is None else guess
    solver = planner.sqp if solver is None else solver
    return solver.solve(guess, tr.parameters(problem), lbw, ubw, node, **options)


def test_hot_starts_and_hessian_reuse_change_no_iterate(planner, problem):
    node = sum(problem.window) // 2
    fast = _solve(planner, problem, node, tolerance=1e-8)
    options = replace(planner.sqp.options, hot_start=False, reuse_step=0.0)
    plain_solver = SqpSolver(planner.transcription, options)
    plain = _solve(planner, problem, node, plain_solver, tolerance=1e-8)
    assert fast.converged and plain.converged
    assert fast.iterations == plain.iterations
    assert fast.qp_iterations < plain.qp_iterations
    assert fast.objective == pytest.approx(plain.objective, rel=1e-9)
    np.testing.assert_allclose(fast.w, plain.w, atol=1e-6)


def test_predictions_rank_the_neighbours_as_their_solves_do(planner, problem):
    """Differences of predictions one node away match the solved objectives' differences."""
    tr = planner.transcription
    params = tr.parameters(problem)
    node = sum(problem.window) // 2
    base = _solve(planner, problem, node, tolerance=1e-9)
    predicted = {
        k: planner.sqp.predict(base, params, *tr.bounds(problem, k), k).objective
        for k in (node - 1, node, node + 1)
    }
    for k in (node - 1, node + 1):
        moved = _solve(planner, problem, k, guess=base.w, lam_g0=base.lam_g, tolerance=1e-9)
        solved_difference = moved.objective - base.objective
        predicted_difference = predicted[k] - predicted[node]
        assert abs(predicted_difference - solved_difference) < 0.2 * abs(solved_difference)


def test_predictions_share_the_results_derivatives_and_their_steps_start_the_solve(
    planner, problem
):
    """Predictions from one result reuse its first derivatives and Hessian blocks: the same
    as evaluated afresh. The prediction's step is a start at the predicted node from which
    the solve there converges to the same point in no more SQP iterations, and fewer
    interior-point ones, than from the result with its grasp moved (on this short task; on
    rough terrain 2 SQP iterations instead of 3-4)."""
    tr = planner.transcription
    params = tr.parameters(problem)
    node = sum(problem.window) // 2
    base = _solve(planner, problem, node, tolerance=1e-9)
    target = node + 2
    for k in (node, node + 1, target):
        shared = planner.sqp.predict(base, params, *tr.bounds(problem, k), k)
    planner.sqp._probed = None  # evaluated afresh
    fresh = planner.sqp.predict(base, params, *tr.bounds(problem, target), target)
    assert shared.objective == pytest.approx(fresh.objective, rel=1e-12)
    np.testing.assert_allclose(shared.w, fresh.w, atol=1e-12)
    options = {"lam_g0": base.lam_g, "hessian": base.hessian, "tolerance": 1e-9}
    moved = _solve(planner, problem, target, guess=base.w, **options)
    started = _solve(planner, problem, target, guess=shared.w, **options)
    assert moved.converged and started.converged
    assert started.iterations <= moved.iterations
    assert started.qp_iterations < moved.qp_iterations
    assert started.objective == pytest.approx(moved.objective, rel=1e-8)


def test_the_planner_hands_its_options_down(planner):
    assert planner.sqp.options is planner.options.sqp
    assert planner.nodes.options is planner.options
    assert planner.options == PlannerOptions()


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: SqpOptions(merit_memory=0), "SqpOptions.merit_memory"),
        (lambda: SqpOptions(cost_scale=0.0), "SqpOptions.cost_scale"),
        (lambda: SqpOptions(reuse_step=-0.1), "SqpOptions.reuse_step"),
        (lambda: SqpOptions(hot_start=1), "SqpOptions.hot_start"),
        (lambda: SqpOptions(fixed_state_room=float("nan")), "SqpOptions.fixed_state_room"),
        (lambda: SqpOptions(qp_cache=2.0), "SqpOptions.qp_cache"),
        (lambda: SqpOptions(clipped_qps=[("robust", 100)]), "SqpOptions.clipped_qps"),
        (lambda: QpSettings("fast", iter_max=5), "QpSettings.mode"),
        (lambda: QpSettings("speed", iter_max=0), "QpSettings.iter_max"),
        (lambda: QpSettings("speed", iter_max=5, ric_alg=2), "QpSettings.ric_alg"),
        (lambda: PlannerOptions(replan_iterations=0), "PlannerOptions.replan_iterations"),
        (lambda: PlannerOptions(globalized_iterations=-1), "PlannerOptions.globalized_iterations"),
        (lambda: PlannerOptions(first_nodes=(0.5, 1.5)), "PlannerOptions.first_nodes"),
        (lambda: PlannerOptions(first_nodes=()), "PlannerOptions.first_nodes"),
        (lambda: PlannerOptions(final_tolerance=0.0), "PlannerOptions.final_tolerance"),
        (lambda: PlannerOptions(sqp={"hot_start": False}), "PlannerOptions.sqp"),
    ],
)
def test_options_out_of_range_or_of_the_wrong_type_are_refused_by_name(make, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        make()


def test_options_are_frozen_and_hold_plain_values():
    options = PlannerOptions(first_nodes=[0.5, 0], ranking_iterations=np.int64(8))
    assert options.first_nodes == (0.5, 0)
    assert type(options.ranking_iterations) is int
    assert type(SqpOptions(probe_penalty=10**6).probe_penalty) is float
    with pytest.raises(AttributeError):
        options.sqp = SqpOptions()  # type: ignore[misc]
    assert hash(options) == hash(PlannerOptions(first_nodes=(0.5, 0), ranking_iterations=8))
