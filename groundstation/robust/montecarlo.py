"""Monte-Carlo check of the bound on the NONLINEAR closed loop (numerics.md, last IQC item).

Every sample flies the reference with the LQR schedule on the truth model with
(J_x, J_y, b) = φ_0 + diag(φ̄) δ, from ξ*(t_0) + η_0, with a thrust disturbance d (added to
the thrust before saturation, held over each 2 ms controller tick, ‖d‖₂ = β on the ticks),
and records ‖e(t_g)‖, the hook position error at the planned grasp time.

Samples:

* adversarial: δ at each of the 8 corners of the box (a constant real δ is often worst at a
  vertex), both signs s = ±1, η_0 = s η_v on the ellipsoid's boundary and d = s β d_v(t), the
  worst-case pair of the nominal linear loop for the output direction v (below);
* random: δ uniform in the box, η_0 uniform in direction on the boundary, d a random smooth
  signal (a few sinusoids) scaled to ‖d‖₂ = β.

The direction v is the top eigenvector of (C_eΦA_0⁻¹ΦᵀC_eᵀ)^{1/2} + β (C_eWC_eᵀ)^{1/2} (the
two reachable ellipsoids of the nominal loop, Φ = Φ(T, t_0), W the Gramian). With the adjoint
λ̇ = −A_Gᵀλ, λ(T) = C_eᵀv: d_v(t) = B_2ᵀλ(t)/‖B_2ᵀλ‖₂ (numerics.md's d*) and
η_v = A_0⁻¹λ(t_0)/(λ(t_0)ᵀA_0⁻¹λ(t_0))^{1/2}, which maximize vᵀe(T) of the nominal loop.
"""

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import sqrtm

from groundstation.control.closed_loop import (
    ClosedLoopOptions,
    perturbed_params,
    simulate_closed_loop,
)
from groundstation.control.lqr import GainSchedule
from groundstation.control.onboard import OnboardController, TrackingSource
from groundstation.control.reference import Reference
from groundstation.model.dynamics import N_STATE, HookedQuadrotor
from groundstation.robust.iqc import AnalysisError
from groundstation.robust.lft import UncertainClosedLoop
from groundstation.robust.riccati import controllability_gramian


@dataclass(frozen=True)
class MonteCarloOptions:
    """How many samples and how they are flown."""

    random_samples: int = 8
    """Random samples besides the 16 adversarial ones."""
    seed: int = 0
    physics_step: float = 1e-3
    """RK4 step of the truth [s]."""

    def __post_init__(self) -> None:
        if self.random_samples < 0:
            raise AnalysisError(f"random_samples must be ≥ 0, got {self.random_samples}")


@dataclass(frozen=True)
class MonteCarloSample:
    """One nonlinear flight."""

    uncertainty: tuple[float, float, float]
    """δ ∈ [−1, 1]³ (J_x, J_y, b)."""
    kind: str
    """"adversarial" or "random"."""
    initial_error: np.ndarray = field(repr=False)
    """η_0 (16,) [SI units of ξ]."""
    hook_error: float
    """‖e(t_g)‖ [m]."""


@dataclass(frozen=True)
class MonteCarloResult:
    samples: tuple[MonteCarloSample, ...]
    solve_time: float
    """Wall time of all flights [s]."""

    @property
    def worst(self) -> float:
        """max ‖e(t_g)‖ over the samples [m]."""
        return max(s.hook_error for s in self.samples)


def adversarial_direction(
    plant: UncertainClosedLoop, ellipsoid: np.ndarray, disturbance_bound: float, ticks: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(d_v at ``ticks`` with unit L2 norm on them [1/√s], η_v (16,), v (3,)), see the
    module docstring."""
    c = plant.error_output
    n = plant.state_size
    end, span = plant.end_time, plant.end_time - plant.start_time

    def rate(s: float, y: np.ndarray) -> np.ndarray:
        a = plant.sample(end - s)[0]
        if y.size == n:
            return a.T @ y
        phi = y.reshape(n, n)  # Φ(T, t)ᵀ columns, backwards
        return (a.T @ phi).ravel()

    transition = solve_ivp(rate, (0.0, span), np.eye(n).ravel(), rtol=1e-7, atol=1e-10)
    phi_t = transition.y[:, -1].reshape(n, n)  # Φ(T, t_0)ᵀ
    inverse = np.linalg.inv(ellipsoid)
    image = c @ phi_t.T[:, :N_STATE] @ inverse @ phi_t[:N_STATE, :] @ c.T
    gramian = c @ controllability_gramian(plant, rtol=1e-7) @ c.T
    combined = np.real(sqrtm(image)) + disturbance_bound * np.real(sqrtm(gramian))
    v = np.linalg.eigh(0.5 * (combined + combined.T))[1][:, -1]
    adjoint = solve_ivp(rate, (0.0, span), c.T @ v, rtol=1e-8, atol=1e-11, dense_output=True)
    lam = adjoint.sol(np.clip(end - ticks, 0.0, span)).T
    shape = np.array([plant.sample(t)[2][:, 0] @ x for t, x in zip(ticks, lam, strict=True)])
    step = ticks[1] - ticks[0]
    norm = np.sqrt(np.sum(shape**2) * step)
    if not norm > 0:
        raise AnalysisError("the thrust disturbance does not reach the hook error at t_g")
    lam0 = adjoint.sol(span)[:N_STATE]
    eta = inverse @ lam0
    return shape / norm, eta / np.sqrt(lam0 @ eta), v


class _DisturbedSource:
    """t ↦ (ξ*(t), u*(t) + [d(t), 0, 0, 0]) with d held per controller tick."""

    def __init__(self, reference: Reference, disturbance: np.ndarray, start: float, period: float):
        self.reference, self.disturbance = reference, disturbance
        self.start, self.period = start, period

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        k = min(max(round((t - self.start) / self.period), 0), self.disturbance.size - 1)
        u = self.reference.input(float(t)).copy()
        u[0] += self.disturbance[k]
        return self.reference.state(float(t)), u


def fly(
    model: HookedQuadrotor,
    reference: Reference,
    schedule: GainSchedule,
    uncertainty,
    initial_error: np.ndarray,
    disturbance: np.ndarray,
    physics_step: float = 1e-3,
    rate_hz: float = 500.0,
) -> float:
    """‖e(t_g)‖ [m] of one nonlinear flight (module docstring) with δ = ``uncertainty``.

    ``disturbance`` holds d [N] on the controller ticks t_0 + k/rate from the start.
    """
    params = model.params
    spread, nominal = (
        params.uncertainty,
        (
            params.quadrotor.inertia_x,
            params.quadrotor.inertia_y,
            params.hook.friction,
        ),
    )
    halves = (spread.inertia_x, spread.inertia_y, spread.friction)
    factors = [1.0 + d * h / n for d, h, n in zip(uncertainty, halves, nominal, strict=True)]
    truth = HookedQuadrotor(perturbed_params(params, *factors))
    period = 1.0 / rate_hz
    source = TrackingSource(
        _DisturbedSource(reference, disturbance, reference.start_time, period), schedule.gain
    )
    controller = OnboardController(source, params.limits, rate_hz)
    t_g = reference.grasp_time
    result = simulate_closed_loop(
        truth,
        controller,
        reference,
        reference.state(reference.start_time) + initial_error,
        options=ClosedLoopOptions(physics_step=physics_step),
        duration=min(t_g - reference.start_time + 2 * period, reference.duration),
    )
    return float(np.linalg.norm(result.hook_error_at(t_g)))


def _random_disturbance(rng: np.random.Generator, ticks: np.ndarray) -> np.ndarray:
    t = ticks - ticks[0]
    signal = np.zeros_like(t)
    for _ in range(5):
        frequency = rng.uniform(0.1, 5.0)
        signal += rng.standard_normal() * np.sin(2 * np.pi * frequency * t + rng.uniform(0, 6.3))
    return signal / np.sqrt(np.sum(signal**2) * (t[1] - t[0]))


def monte_carlo(
    model: HookedQuadrotor,
    reference: Reference,
    schedule: GainSchedule,
    plant: UncertainClosedLoop,
    ellipsoid: np.ndarray,
    disturbance_bound: float,
    options: MonteCarloOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
    rate_hz: float = 500.0,
) -> MonteCarloResult:
    """Fly the adversarial and random samples of the module docstring.

    Parameters
    ----------
    model
        The nominal model (its ``params.uncertainty`` gives the box).
    reference, schedule
        The flown reference and LQR gains; the grasp time is the check time.
    plant
        The LFT of the same case (for the adversarial directions).
    ellipsoid
        A_0 (16, 16) of the initial set.
    disturbance_bound
        β, the L2 norm of every disturbance [N √s].
    options
        Sample counts, seed, physics step.
    progress
        Called with (samples done, samples in all) after each flight.
    """
    options = options or MonteCarloOptions()
    started = time.perf_counter()
    period = 1.0 / rate_hz
    count = int(np.floor((reference.grasp_time - reference.start_time) / period + 1e-9)) + 3
    ticks = reference.start_time + period * np.arange(count)
    beta = float(disturbance_bound)
    shape, eta_v, _ = adversarial_direction(plant, ellipsoid, beta, ticks)
    plan: list[tuple[tuple[float, float, float], str, np.ndarray, np.ndarray]] = []
    for corner in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3):
        for sign in (1.0, -1.0):
            plan.append(
                (tuple(float(c) for c in corner), "adversarial", sign * eta_v, sign * beta * shape)
            )
    rng = np.random.default_rng(options.seed)
    root = np.linalg.cholesky(np.linalg.inv(ellipsoid))
    for _ in range(options.random_samples):
        direction = rng.standard_normal(N_STATE)
        eta = root @ (direction / np.linalg.norm(direction))
        plan.append(
            (tuple(rng.uniform(-1, 1, 3)), "random", eta, beta * _random_disturbance(rng, ticks))
        )
    samples = []
    for i, (delta, kind, eta, disturbance) in enumerate(plan):
        error = fly(
            model, reference, schedule, delta, eta, disturbance, options.physics_step, rate_hz
        )
        samples.append(MonteCarloSample(delta, kind, eta, error))
        if progress is not None:
            progress(i + 1, len(plan))
    return MonteCarloResult(tuple(samples), time.perf_counter() - started)
