"""The LTV-LQR (paper eqs. 16–17): linearization, one Riccati pass, the gain schedule."""

import itertools
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.linalg import expm, solve_continuous_are, solve_discrete_are
from test_control_cases import feasible_plan, hover_plan

from groundstation.config.mission_file import load_mission
from groundstation.config.mission_schema import ControllerSpec
from groundstation.control.lqr import (
    PAPER_INPUT_WEIGHTS,
    PAPER_STATE_WEIGHTS,
    GainSchedule,
    Linearization,
    LqrWeights,
    discretize,
    solve_lqr,
)
from groundstation.control.reference import ControlError, reference_from_plan
from groundstation.errors import ShapeError
from groundstation.model.dynamics import HookedQuadrotor

PERIOD = 0.002
SCENARIOS = Path(__file__).parents[1] / "groundstation" / "scenarios"


@pytest.fixture(scope="module")
def model():
    return HookedQuadrotor()


@pytest.fixture(scope="module")
def linearization(model):
    return Linearization(model)


@pytest.fixture(scope="module")
def reference(model):
    plan = feasible_plan(model)
    return reference_from_plan(model, plan.times, plan.hook_states, plan.inputs, plan.load_masses)


@pytest.fixture(scope="module")
def solution(reference, linearization):
    result = solve_lqr(reference, linearization, period=PERIOD)
    ticks = result.tick_times.size
    print(f"\nsampled-data Riccati, 7 s at 2 ms ({ticks} ticks): {result.solve_time:.2f} s")
    return result


def _grasp_ticks(solution):
    """Indices of the two ticks at the grasp time (left segment's end, right one's start)."""
    left = int(np.flatnonzero(np.diff(solution.tick_times) == 0)[0])
    return left, left + 1


def test_jacobians_match_finite_differences(model, reference, linearization):
    eps = 1e-6
    for t in (0.3, 2.1, 3.5, 5.9):
        xi, u, m_l = reference.state(t), reference.input(t), reference.load_mass(t)
        a, b = linearization.along(reference, t)
        a_fd = np.column_stack(
            [
                (
                    model.drone_derivative(xi + eps * e, u, m_l)
                    - model.drone_derivative(xi - eps * e, u, m_l)
                )
                / (2 * eps)
                for e in np.eye(16)
            ]
        )
        b_fd = np.column_stack(
            [
                (
                    model.drone_derivative(xi, u + eps * e, m_l)
                    - model.drone_derivative(xi, u - eps * e, m_l)
                )
                / (2 * eps)
                for e in np.eye(4)
            ]
        )
        assert np.max(np.abs(a - a_fd)) < 1e-6 * max(1.0, np.abs(a).max())
        assert np.max(np.abs(b - b_fd)) < 1e-6 * max(1.0, np.abs(b).max())
    many_a, many_b = linearization.along_many(reference, np.array([0.3, 5.9]))
    assert np.allclose(many_a[1], linearization.along(reference, 5.9)[0], rtol=0, atol=1e-12)
    assert np.allclose(many_b[0], linearization.along(reference, 0.3)[1], rtol=0, atol=1e-12)


def test_b_changes_at_the_grasp(reference, linearization):
    t_g = reference.grasp_time
    _, b_before = linearization.along(reference, t_g, segment=0)
    _, b_after = linearization.along(reference, t_g, segment=1)
    assert np.max(np.abs(b_after - b_before)) > 0.05  # the thrust column: 1/(m + m_L)


def test_riccati_solution_is_symmetric_positive_semidefinite(solution):
    p = solution.cost_to_go
    assert np.max(np.abs(p - np.swapaxes(p, 1, 2))) == 0.0
    smallest = np.linalg.eigvalsh(p).min()
    assert smallest > -1e-9 * np.abs(p).max()
    assert np.array_equal(p[-1], LqrWeights().F)


def test_cost_to_go_is_continuous_across_the_grasp(solution):
    left, right = _grasp_ticks(solution)
    p = solution.cost_to_go
    assert np.array_equal(p[left], p[right])
    steps = np.linalg.norm(np.diff(p, axis=0), axis=(1, 2))  # steps[j] = |P_{j+1} − P_j|
    across = max(steps[left - 1], steps[right])
    nearby = np.r_[steps[left - 25 : left - 1], steps[right + 1 : right + 25]].max()
    reset = np.linalg.norm(p[left] - LqrWeights().F)
    print(
        f"\n|ΔP| per tick next to the grasp {across:.2e}, elsewhere within 50 ms "
        f"{nearby:.2e}; a restart from 𝒲_F would jump by {reset:.2e}"
    )
    assert across < 2 * nearby
    assert reset > 100 * across


def test_gain_jump_at_the_grasp_is_what_b_implies(reference, linearization, solution):
    left, right = _grasp_ticks(solution)
    t_g = reference.grasp_time
    jump = solution.tick_gains[right] - solution.tick_gains[left]
    _, b_before = linearization.along(reference, t_g, segment=0)
    _, b_after = linearization.along(reference, t_g, segment=1)
    r = LqrWeights().R
    predicted = np.linalg.solve(r, (b_after - b_before).T @ solution.cost_to_go[left])
    error = np.abs(jump - predicted).max() / np.abs(predicted).max()
    ticks = np.abs(np.diff(solution.tick_gains, axis=0)).max(axis=(1, 2))
    ticks[left] = 0.0
    interior = ticks[(solution.tick_times[1:] > 0.1) & (solution.tick_times[1:] < 6.8)].max()
    print(
        f"\nK jump at the grasp {np.abs(jump).max():.3f}, predicted by ΔB "
        f"{np.abs(predicted).max():.3f} (mismatch {error:.1%}); largest other tick change "
        f"{interior:.4f}"
    )
    assert error < 0.05
    assert np.abs(jump).max() > 20 * interior
    # the schedule keeps both one-sided gains at the break
    schedule = solution.schedule
    assert np.array_equal(schedule.gain(t_g), solution.tick_gains[right])
    assert np.allclose(schedule.gain(t_g - 1e-12), solution.tick_gains[left], atol=1e-9)


def _hover(model, duration):
    plan = hover_plan(model, duration)
    return reference_from_plan(model, plan.times, plan.hook_states, plan.inputs, plan.load_masses)


def _discrete_are_gain(a, b, weights, period):
    a_d, b_d, cost = (x[0] for x in discretize(a[None], b[None], weights, period))
    q_d, n_d, r_d = cost[:16, :16], cost[:16, 16:], cost[16:, 16:]
    p = solve_discrete_are(a_d, b_d, q_d, r_d, s=n_d)
    return np.linalg.solve(r_d + b_d.T @ p @ b_d, b_d.T @ p @ a_d + n_d.T)


def test_hover_gains_converge_to_the_infinite_horizon_lqr(model, linearization):
    """Away from the horizon's end the LTV gains are the ARE gain of the same problem."""
    reference = _hover(model, 12.0)
    result = solve_lqr(reference, linearization, period=PERIOD)
    weights = LqrWeights()
    a, b = linearization.along(reference, 0.0)
    k_dare = _discrete_are_gain(a, b, weights, PERIOD)
    distance = [
        np.abs(result.schedule.gain(12.0 - back) - k_dare).max() / np.abs(k_dare).max()
        for back in (1.0, 4.0, 8.0, 12.0)
    ]
    print(
        "\nhover: |K(T − s) − K_DARE| / max|K| for s = 1, 4, 8, 12 s: "
        + ", ".join(f"{d:.1e}" for d in distance)
    )
    assert all(later < earlier for earlier, later in itertools.pairwise(distance))
    assert distance[-1] < 1e-4


def test_sampled_data_gains_tend_to_the_continuous_are_as_the_period_shrinks(model, linearization):
    """The second route: as δ → 0 the sampled-data gains approach scipy's continuous ARE."""
    reference = _hover(model, 3.0)
    weights = LqrWeights()
    a, b = linearization.along(reference, 0.0)
    k_care = np.linalg.solve(weights.R, b.T @ solve_continuous_are(a, b, weights.Q, weights.R))
    gaps = []
    for period in (0.004, 0.002, 0.001):
        k0 = solve_lqr(reference, linearization, period=period).tick_gains[0]
        gaps.append(np.abs(k0 - k_care).max() / np.abs(k_care).max())
    print(
        "\nhover: sampled-data K vs continuous ARE at δ = 4, 2, 1 ms: "
        + ", ".join(f"{g:.2%}" for g in gaps)
    )
    assert 1.7 < gaps[0] / gaps[1] < 2.3 and 1.7 < gaps[1] / gaps[2] < 2.3  # first order in δ
    assert gaps[2] < 0.05


def _continuous_riccati(reference, linearization, weights):
    """Eq. (17) by the Riccati ODE with solve_ivp (RK45), restarted at t_g without a reset."""
    r_inv = np.linalg.inv(weights.R)
    solutions, p_end = [None, None], weights.F.ravel()
    for s in (1, 0):
        segment = reference.segments[s]

        def rhs(t, p_flat, s=s):
            p = p_flat.reshape(16, 16)
            a, b = linearization.along(reference, t, s)
            pb = p @ b
            return -(a.T @ p + p @ a - pb @ r_inv @ pb.T + weights.Q).ravel()

        result = solve_ivp(
            rhs, (segment.end, segment.start), p_end, rtol=1e-6, atol=1e-8, dense_output=True
        )
        assert result.success
        solutions[s], p_end = result.sol, result.y[:, -1]

    def gain(t, s):
        _, b = linearization.along(reference, t, s)
        return np.linalg.solve(weights.R, b.T @ solutions[s](t).reshape(16, 16))

    return gain


def test_continuous_and_sampled_data_routes_agree(reference, linearization, solution):
    weights = LqrWeights()
    started = time.perf_counter()
    continuous = _continuous_riccati(reference, linearization, weights)
    elapsed = time.perf_counter() - started
    left, _ = _grasp_ticks(solution)
    segment = (np.arange(solution.tick_times.size) > left).astype(int)
    scale = np.abs(solution.tick_gains).max()
    inside = np.flatnonzero(solution.tick_times < reference.end_time - 0.2)[::5]
    # the sampled-data gain held over [τ, τ + δ) is closest to the continuous one at τ + δ/2
    error = (
        max(
            np.abs(
                solution.tick_gains[j] - continuous(solution.tick_times[j] + PERIOD / 2, segment[j])
            ).max()
            for j in inside
            if j != left
        )
        / scale
    )
    end_continuous = continuous(reference.end_time, 1)
    end_sampled = solution.tick_gains[-1]
    print(
        f"\nRiccati ODE (solve_ivp RK45) {elapsed:.2f} s; sampled-data vs "
        f"continuous K up to T − 0.2 s: {error:.2%} of max|K|; at T: max|K| continuous "
        f"{np.abs(end_continuous).max():.1f}, sampled-data {np.abs(end_sampled).max():.2f}"
    )
    assert error < 0.08  # the sampled-data effect of 2 ms, as at hover (first order in δ)
    # at the horizon's end the continuous gains cannot be flown at 500 Hz, the sampled ones can
    a, b = linearization.along_many(reference, np.array([reference.end_time - PERIOD / 2]), 1)
    a_d, b_d, _ = (x[0] for x in discretize(a, b, weights, PERIOD))
    rho_continuous = np.abs(np.linalg.eigvals(a_d - b_d @ end_continuous)).max()
    rho_sampled = np.abs(np.linalg.eigvals(a_d - b_d @ end_sampled)).max()
    print(
        f"spectral radius of the 500 Hz loop at T: continuous K {rho_continuous:.1f}, "
        f"sampled-data K {rho_sampled:.4f}"
    )
    assert rho_continuous > 2.0
    assert rho_sampled < 1.001


def test_schedule_reproduces_the_tick_gains(reference, solution):
    schedule = solution.schedule
    left, _ = _grasp_ticks(solution)
    scale = np.abs(solution.tick_gains).max()
    last_sample = schedule.times[-2]
    errors = np.array(
        [
            np.abs(schedule.gain(t) - k).max()
            for j, (t, k) in enumerate(zip(solution.tick_times, solution.tick_gains, strict=True))
            if j != left
        ]
    )
    times = np.delete(solution.tick_times, left)
    body = errors[times <= last_sample].max() / scale
    tail = errors.max() / scale
    print(
        f"\nschedule: {schedule.times.size} samples ≤ 25 ms apart; error at the 2 ms ticks "
        f"{body:.2%} of max|K|, {tail:.1%} in the final sample interval (terminal layer)"
    )
    assert body < 0.005
    assert schedule.breaks == reference.breaks
    assert np.array_equal(schedule.gain(reference.end_time), solution.tick_gains[-1])


def _synthetic_schedule():
    times = np.array([0.0, 1.0, 2.0, 2.0, 3.0, 4.0])
    gains = np.zeros((6, 4, 16))
    for i, value in enumerate([1.0, 3.0, 5.0, -5.0, -3.0, -1.0]):
        gains[i] = value
    return GainSchedule(times, gains, break_time=2.0)


@pytest.mark.parametrize(
    ("t", "expected"),
    [
        (0.0, 1.0),  # a sample
        (1.0, 3.0),  # a sample
        (0.5, 2.0),  # midway, linear
        (1.75, 4.5),  # three quarters to the left limit
        (2.0, -5.0),  # the break: right-continuous
        (2.0 - 1e-9, 5.0 - 2e-9),  # just before the break: towards the left limit
        (2.5, -4.0),  # midway after the break
        (4.0, -1.0),  # the last sample, not past it
        (3.9999, -1.0002),  # within the last interval
        (10.0, -1.0),  # past the end: clamped
        (-3.0, 1.0),  # before the start: clamped
    ],
)
def test_gain_interpolation_rule(t, expected):
    k = _synthetic_schedule().gain(t)
    assert k.shape == (4, 16)
    assert np.allclose(k, expected, rtol=0, atol=1e-9)


def test_schedule_without_a_break_and_bad_tables():
    times = np.linspace(0.0, 1.0, 5)
    gains = np.arange(5.0)[:, None, None] * np.ones((5, 4, 16))
    schedule = GainSchedule(times, gains)
    assert np.allclose(schedule.gain(0.6), 2.4)
    assert schedule.breaks == (0.0, 1.0)
    with pytest.raises(ControlError, match="repeat"):
        GainSchedule(np.array([0.0, 0.5, 0.5, 1.0]), np.zeros((4, 4, 16)))
    with pytest.raises(ControlError, match="non-decreasing"):
        GainSchedule(np.array([0.0, 0.6, 0.5, 1.0]), np.zeros((4, 4, 16)))
    with pytest.raises(ControlError, match="break_time"):
        GainSchedule(times, gains, break_time=1.0)
    with pytest.raises(ShapeError, match=r"gains: expected \(5, 4, 16\)"):
        GainSchedule(times, np.zeros((5, 16, 4)))
    assert not schedule.gains.flags.writeable
    with pytest.raises(ControlError, match="finite"):
        schedule.gain(float("nan"))


def test_weights_default_to_the_paper_and_come_from_the_mission():
    weights = LqrWeights()
    assert weights.state == PAPER_STATE_WEIGHTS == weights.terminal
    assert weights.input == PAPER_INPUT_WEIGHTS
    assert np.array_equal(
        np.diag(weights.Q), [10, 10, 10, 1, 1, 10] + [0.1] * 3 + [1] * 3 + [0.1] * 4
    )
    assert LqrWeights.from_controller_spec(ControllerSpec()) == weights
    mission = load_mission(SCENARIOS / "flight_1.toml")
    assert LqrWeights.from_controller_spec(mission.controller) == weights
    with pytest.raises(ControlError, match="input"):
        LqrWeights(input=(5, 40, 0, 40))
    with pytest.raises(ShapeError):
        LqrWeights(state=(1.0,) * 15)


def test_the_casadi_route_computes_what_the_numpy_route_does(reference, linearization, solution):
    """The per-tick CasADi function (compiled, run by mapaccum in power-of-two chunks) against
    the batched numpy discretization and the Python recursion: equal to 1e-12 of the largest
    entry (rounding; measured ~2e-15), on every tick and in the schedule."""
    assert solution.implementation == "casadi"
    started = time.perf_counter()
    numpy = solve_lqr(reference, linearization, period=PERIOD, implementation="numpy")
    print(
        f"\nnumpy route {time.perf_counter() - started:.2f} s, casadi {solution.solve_time:.2f} s"
    )
    assert numpy.implementation == "numpy"
    assert np.array_equal(solution.tick_times, numpy.tick_times)
    assert np.array_equal(solution.schedule.times, numpy.schedule.times)
    for name in ("tick_gains", "cost_to_go"):
        ours, theirs = getattr(solution, name), getattr(numpy, name)
        error = np.abs(ours - theirs).max() / np.abs(theirs).max()
        print(f"{name}: largest difference {error:.1e} of the largest entry")
        assert error < 1e-12
    gains = numpy.schedule.gains
    assert np.abs(solution.schedule.gains - gains).max() < 1e-12 * np.abs(gains).max()


def test_an_unconverged_series_falls_back_to_the_numpy_route(reference, linearization):
    """At a 20 ms period ‖A δ/2‖ is ten times larger: seven Taylor terms do not reach 1e-16,
    so the CasADi route hands over and the result is the numpy route's, bit for bit."""
    coarse = solve_lqr(reference, linearization, period=0.02)
    assert coarse.implementation == "numpy"
    numpy = solve_lqr(reference, linearization, period=0.02, implementation="numpy")
    assert np.array_equal(coarse.tick_gains, numpy.tick_gains)
    with pytest.raises(ControlError, match="implementation"):
        solve_lqr(reference, linearization, implementation="fortran")


def test_discretization_matches_van_loan(reference, linearization):
    """ZOH by series and the interval cost by Simpson against Van Loan's exact exponential."""
    weights = LqrWeights()
    times = np.array([0.4, 3.49, 6.2])
    a, b = linearization.along_many(reference, times)
    a_d, b_d, cost = discretize(a, b, weights, PERIOD)
    worst_dynamics, worst_cost = 0.0, 0.0
    for j in range(times.size):
        augmented = np.zeros((20, 20))
        augmented[:16, :16], augmented[:16, 16:] = a[j], b[j]
        weight = np.zeros((20, 20))
        weight[:16, :16], weight[16:, 16:] = weights.Q, weights.R
        van_loan = np.zeros((40, 40))
        van_loan[:20, :20], van_loan[:20, 20:], van_loan[20:, 20:] = -augmented.T, weight, augmented
        exp = expm(van_loan * PERIOD)
        phi = exp[20:, 20:]
        exact_cost = phi.T @ exp[:20, 20:]
        worst_dynamics = max(
            worst_dynamics,
            np.abs(a_d[j] - phi[:16, :16]).max(),
            np.abs(b_d[j] - phi[:16, 16:]).max() / np.abs(phi[:16, 16:]).max(),
        )
        worst_cost = max(worst_cost, np.abs(cost[j] - exact_cost).max() / np.abs(exact_cost).max())
    print(f"\nZOH vs expm: {worst_dynamics:.1e}; Simpson cost vs Van Loan: {worst_cost:.1e}")
    assert worst_dynamics < 1e-12
    assert worst_cost < 1e-8


@given(
    st.integers(2, 12),
    st.integers(2, 12),
    st.floats(0.1, 5.0),
    st.floats(0.1, 5.0),
    st.integers(0, 2**32 - 1),
    st.floats(-1.0, 11.0),
)
def test_gain_rule_properties(left_pieces, right_pieces, t_g, tail, seed, u):
    """Any schedule: samples reproduced, values between the bracketing samples, clamped ends."""
    times = np.concatenate(
        [np.linspace(0.0, t_g, left_pieces + 1), np.linspace(t_g, t_g + tail, right_pieces + 1)]
    )
    gains = np.random.default_rng(seed).normal(size=(times.size, 4, 16))
    schedule = GainSchedule(times, gains, break_time=t_g)
    for i in (0, left_pieces + 1, times.size - 1):
        assert np.array_equal(schedule.gain(times[i]), gains[i])
    t = u / 10 * (t_g + tail)
    k = schedule.gain(t)
    clamped = min(max(t, 0.0), t_g + tail)
    i = min(int(np.searchsorted(times, clamped, side="right")) - 1, times.size - 2)
    low = np.minimum(gains[i], gains[i + 1]) - 1e-12
    high = np.maximum(gains[i], gains[i + 1]) + 1e-12
    assert np.all((low <= k) & (k <= high))
    if t >= t_g + tail:
        assert np.array_equal(k, gains[-1])
    if t <= 0.0:
        assert np.array_equal(k, gains[0])
