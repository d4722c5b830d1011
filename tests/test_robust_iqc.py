"""IQC routes on a small LTV system whose worst case is computable exactly.

The plant is a lightly damped oscillator with a time-varying stiffness, a ±30 % uncertain
stiffness δ·k̄ (one channel), a force disturbance and the position as the output. For a
constant δ the worst-case ‖e(T)‖ over the initial ellipse and ‖d‖₂ ≤ β is exact for a
scalar output: |e| ≤ (C Φ_δ A_0⁻¹ Φ_δᵀ Cᵀ)^{1/2} + β (C W_δ Cᵀ)^{1/2}, attained; its maximum
over a fine grid of δ is a lower bound of the true robust radius.
"""

import time
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from groundstation.robust.iqc import AnalysisError, Multiplier, extended_system, initial_set_bound
from groundstation.robust.lft import UncertainClosedLoop
from groundstation.robust.riccati import integrate_storage, nominal_gain, riccati_radius
from groundstation.robust.sdp import sdp_radius
from groundstation.robust.sweep import GridRiccati

HORIZON = 2.0
BETA = 0.1
ELLIPSOID = np.diag([100.0, 100.0])


def oscillator(uncertain: bool = True) -> UncertainClosedLoop:
    times = np.linspace(0.0, HORIZON, 201)
    a = np.array([[[0.0, 1.0], [-(4.0 + 2.0 * np.sin(3.0 * t)), -0.8]] for t in times])
    channels = 1 if uncertain else 0
    return UncertainClosedLoop(
        times=times,
        state_matrix=a,
        uncertainty_input=np.array([[0.0], [1.0]])[:, :channels],
        uncertainty_output=np.tile([[-1.2, 0.0]], (times.size, 1, 1))[:, :channels],
        disturbance_input=np.tile([[0.0], [1.0]], (times.size, 1, 1)),
        error_output=np.array([[1.0, 0.0]]),
        channel_sizes=(1,) if uncertain else (),
        reference_forcing=False,
        factor_residual=0.0,
    )


def two_parameter_oscillator() -> UncertainClosedLoop:
    """The oscillator with a second uncertain parameter: the damping, ±50 %."""
    plant = oscillator()
    count = plant.times.size
    return replace(
        plant,
        uncertainty_input=np.array([[0.0, 0.0], [1.0, 1.0]]),
        uncertainty_output=np.concatenate(
            [plant.uncertainty_output, np.tile([[0.0, -0.4]], (count, 1, 1))], axis=1
        ),
        channel_sizes=(1, 1),
    )


def exact_radius(plant: UncertainClosedLoop, delta, ellipsoid=ELLIPSOID) -> float:
    """Worst ‖e(T)‖ for a constant δ (module docstring) [m]."""
    n = plant.state_size

    def rate(t, y):
        a, c1, b2 = plant.sample(t)
        if plant.channel_count:
            a = a + plant.uncertainty_input @ np.diag(np.atleast_1d(delta)) @ c1
        phi, w = y[: n * n].reshape(n, n), y[n * n :].reshape(n, n)
        aw = a @ w
        return np.concatenate([(a @ phi).ravel(), (aw + aw.T + b2 @ b2.T).ravel()])

    y0 = np.concatenate([np.eye(n).ravel(), np.zeros(n * n)])
    end = solve_ivp(rate, (0.0, HORIZON), y0, rtol=1e-9, atol=1e-12).y[:, -1]
    phi, w = end[: n * n].reshape(n, n), end[n * n :].reshape(n, n)
    c = plant.error_output
    initial = c @ phi @ np.linalg.inv(ellipsoid) @ phi.T @ c.T
    return float(np.sqrt(initial[0, 0]) + BETA * np.sqrt((c @ w @ c.T)[0, 0]))


def test_nominal_riccati_and_sdp_match_the_gramian():
    plant = oscillator(uncertain=False)
    gain = nominal_gain(plant)
    system = extended_system(plant, 1.0, BETA)
    tiny_set = np.eye(2) * 1e12  # the initial set shrinks to the origin: γ_0 → 0
    started = time.perf_counter()
    riccati = riccati_radius(system, tiny_set, False, multiplier=Multiplier(1.0, (), ()))
    riccati_time = time.perf_counter() - started
    small_set = ELLIPSOID * 100.0
    exact = exact_radius(plant, 0.0, small_set)
    with_set = riccati_radius(system, small_set, False, multiplier=Multiplier(1.0, (), ()))
    sdp = sdp_radius(system, small_set, False, points=40)
    print(
        f"\nnominal L2-to-E: Gramian {BETA * gain:.6f} m, Riccati {riccati.radius:.6f} m "
        f"({riccati_time:.2f} s); with an initial set: exact {exact:.6f} m, Riccati "
        f"{with_set.radius:.6f} m, SDP(N=40) {sdp.radius:.6f} m ({sdp.solve_time:.2f} s)"
    )
    assert riccati.radius >= BETA * gain * (1 - 1e-4)
    assert riccati.radius == pytest.approx(BETA * gain, rel=1e-2)
    assert with_set.radius >= exact * (1 - 1e-4)
    assert with_set.radius == pytest.approx(exact, rel=1e-2)
    assert sdp.radius == pytest.approx(exact, rel=3e-2)


def test_bounds_cover_the_exact_worst_case_and_the_routes_agree():
    plant = oscillator()
    worst = max(exact_radius(plant, d) for d in np.linspace(-1.0, 1.0, 21))
    nominal = exact_radius(plant, 0.0)
    system = extended_system(plant, 1.0, BETA)
    sdp = sdp_radius(system, ELLIPSOID, False, points=20)
    checked = riccati_radius(system, ELLIPSOID, False, multiplier=sdp.multiplier)
    tuned = riccati_radius(system, ELLIPSOID, False, iterations=30)
    print(
        f"\nexact worst {worst:.5f} m (nominal {nominal:.5f}); SDP(N=20) {sdp.radius:.5f} m "
        f"in {sdp.solve_time:.2f} s; Riccati with the SDP's M {checked.radius:.5f} m in "
        f"{checked.solve_time:.2f} s; Riccati tuned {tuned.radius:.5f} m in "
        f"{tuned.solve_time:.2f} s ({tuned.riccati_solves} solves)"
    )
    assert worst > nominal
    assert checked.radius >= worst
    assert tuned.radius >= worst
    # The Riccati check holds on the whole interval, the SDP only at its 20 points: with the
    # same multiplier it may be higher, by the gap between the grid points, but not much.
    assert checked.radius == pytest.approx(sdp.radius, rel=0.1)
    # The tuned Riccati bound searches every multiplier of eq. (20) itself.
    assert tuned.radius <= 1.1 * checked.radius
    assert tuned.radius <= 1.5 * worst


def test_two_parameters_bounds_cover_the_worst_case_on_a_grid():
    plant = two_parameter_oscillator()
    grid = np.linspace(-1.0, 1.0, 5)
    worst = max(exact_radius(plant, (a, b)) for a in grid for b in grid)
    system = extended_system(plant, 1.0, BETA)
    sdp = sdp_radius(system, ELLIPSOID, False, points=15)
    checked = riccati_radius(system, ELLIPSOID, False, multiplier=sdp.multiplier)
    tuned = riccati_radius(system, ELLIPSOID, False, iterations=30)
    print(
        f"\ntwo parameters: grid worst {worst:.5f} m; SDP(N=15) {sdp.radius:.5f} m; Riccati "
        f"with its M {checked.radius:.5f} m; tuned {tuned.radius:.5f} m"
    )
    assert checked.radius >= worst and tuned.radius >= worst
    assert checked.radius == pytest.approx(sdp.radius, rel=0.1)
    assert tuned.radius <= 1.1 * checked.radius


def test_dropping_the_uncertainty_lowers_the_bound():
    plant = oscillator()
    nominal_plant = replace(
        plant,
        uncertainty_input=plant.uncertainty_input[:, :0],
        uncertainty_output=plant.uncertainty_output[:, :0],
        channel_sizes=(),
    )
    robust = riccati_radius(extended_system(plant, 1.0, BETA), ELLIPSOID, False, iterations=10)
    nominal = riccati_radius(
        extended_system(nominal_plant, 1.0, BETA),
        ELLIPSOID,
        False,
        multiplier=Multiplier(1.0, (), ()),
    )
    assert nominal.radius >= exact_radius(plant, 0.0) * (1 - 1e-3)
    assert robust.radius > nominal.radius


def test_initial_set_bound_is_the_maximum_over_the_ellipsoid():
    rng = np.random.default_rng(3)
    root = rng.standard_normal((4, 4))
    storage = root @ root.T
    ellipsoid = np.diag([2.0, 5.0, 10.0])
    value, eta = initial_set_bound(storage, ellipsoid, reference_forcing=True)
    assert eta @ ellipsoid @ eta == pytest.approx(1.0, rel=1e-6)
    x = np.r_[eta, 1.0]
    assert x @ storage @ x == pytest.approx(value, rel=1e-6)
    samples = rng.standard_normal((2000, 3))
    samples /= np.sqrt(np.einsum("ij,jk,ik->i", samples, ellipsoid, samples))[:, None]
    samples *= rng.uniform(0, 1, (2000, 1)) ** (1 / 3)
    lifted = np.hstack([samples, np.ones((2000, 1))])
    assert np.max(np.einsum("ij,jk,ik->i", lifted, storage, lifted)) <= value * (1 + 1e-9)


def test_multiplier_refuses_a_wrong_structure():
    with pytest.raises(AnalysisError):
        Multiplier(1.0, (-np.eye(2),), (np.zeros((2, 2)),))
    with pytest.raises(AnalysisError):
        Multiplier(1.0, (np.eye(2),), (np.eye(2),))
    with pytest.raises(AnalysisError):
        Multiplier(0.0, (np.eye(2),), (np.zeros((2, 2)),))


def test_the_fast_sweep_matches_the_adaptive_integration_and_its_gradient():
    system = extended_system(oscillator(), 1.0, BETA)
    tuned = riccati_radius(system, ELLIPSOID, False, knots=3, iterations=10)
    multiplier, weight = tuned.multiplier, 1.2 * tuned.disturbance_term  # off the boundary
    assert multiplier.weight_times is not None
    grid = GridRiccati(system, ELLIPSOID, False)
    profile = multiplier.time_weight(grid.fine_times)
    found = grid.sweep(multiplier, weight, gradient=True, profile=profile)
    storage = integrate_storage(system, multiplier, weight, rtol=1e-10)
    exact = initial_set_bound(storage[:2, :2], ELLIPSOID, False)[0]
    assert found.initial_term == pytest.approx(exact, rel=1e-4)
    # the envelope gradient against central differences: one entry of X, γ_d, one knot
    h = 1e-5
    bump = np.zeros((2, 2))
    bump[0, 1] = bump[1, 0] = 1.0
    shifted = [
        replace(multiplier, scalings=(multiplier.scalings[0] + sign * h * bump,))
        for sign in (1, -1)
    ]
    values = [grid.sweep(m, weight, profile=profile).initial_term for m in shifted]
    assert (values[0] - values[1]) / (2 * h) == pytest.approx(
        found.outer[0, 1] + found.outer[1, 0] - found.outer[2, 3] - found.outer[3, 2], rel=1e-3
    )
    values = [grid.sweep(multiplier, weight + s * h, profile=profile).initial_term for s in (1, -1)]
    assert (values[0] - values[1]) / (2 * h) == pytest.approx(-found.disturbance_energy, rel=1e-3)
    values = [
        grid.sweep(multiplier, weight, profile=profile * (1 + s * h * (grid.fine_times < 0.5)))
        for s in (1, -1)
    ]
    change = np.sum(found.profile_gradient * profile * (grid.fine_times < 0.5))
    assert (values[0].initial_term - values[1].initial_term) / (2 * h) == pytest.approx(
        change, rel=1e-3
    )


def test_time_weighted_multipliers_stay_sound_and_a_warm_start_is_cheaper():
    plant = oscillator()
    worst = max(exact_radius(plant, d) for d in np.linspace(-1.0, 1.0, 21))
    system = extended_system(plant, 1.0, BETA)
    constant = riccati_radius(system, ELLIPSOID, False, knots=1)
    weighted = riccati_radius(system, ELLIPSOID, False, knots=6)
    warm = riccati_radius(system, ELLIPSOID, False, knots=6, start=weighted.search_point)
    print(
        f"\nexact worst {worst:.5f} m; constant M {constant.radius:.5f} m "
        f"({constant.riccati_solves} solves); weighted {weighted.radius:.5f} m "
        f"({weighted.riccati_solves}); warm-started {warm.radius:.5f} m "
        f"({warm.riccati_solves})"
    )
    assert constant.multiplier.weight_times is None
    assert weighted.multiplier.weight_times is not None
    for result in (constant, weighted, warm):
        assert result.radius >= worst
    assert weighted.radius <= constant.radius * 1.01
    assert warm.radius <= weighted.radius * 1.01
    assert warm.riccati_solves < weighted.riccati_solves


def test_a_time_weight_needs_knots_and_logs_together():
    x, y = (np.eye(2),), (np.zeros((2, 2)),)
    with pytest.raises(AnalysisError):
        Multiplier(1.0, x, y, np.array([0.0, 1.0]), None)
    with pytest.raises(AnalysisError):
        Multiplier(1.0, x, y, np.array([1.0, 0.0]), np.array([0.0, 0.0]))
    weighted = Multiplier(1.0, x, y, np.array([0.0, 1.0]), np.array([-1.0, 0.0]))
    assert weighted.time_weight([-1.0, 0.5, 2.0]) == pytest.approx(np.exp([-1.0, -0.5, 0.0]))
    assert Multiplier(1.0, x, y).time_weight([0.3]) == pytest.approx([1.0])
