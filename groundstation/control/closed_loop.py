"""The tracking closed loop on the CasADi model: truth dynamics, 500 Hz law, estimate noise.

The truth is the nonlinear drone-form model (eq. 6) of a :class:`HookedQuadrotor` whose
parameters may differ from the nominal ones the reference and the gains were made with
(:func:`perturbed_params`), integrated by RK4 at ``physics_step`` (1–2 ms). The onboard law
(:class:`~groundstation.control.onboard.OnboardController`) runs every controller period on a
state estimate, truth plus optional seeded Gaussian noise, and its input is held until the
next tick (zero-order hold). The truth's load mass is a function of time, evaluated at the
start of every physics step, so the payload mass of the truth may differ from the plan's
and switch at its own time.

The figure of merit is the hook position error e = r + L q − (r* + L* q*) (eq. 2a), truth
hook minus planned hook, at the planned grasp time (paper Sec. V: it must stay inside the
hook's radius, 2.3 cm).
"""

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from groundstation.checks import as_array
from groundstation.control.onboard import OnboardController
from groundstation.control.reference import ControlError, Reference
from groundstation.geometry import hook_positions
from groundstation.model.dynamics import N_STATE, HookedQuadrotor, rk4
from groundstation.model.params import AerialManipulator


def perturbed_params(
    params: AerialManipulator,
    inertia_x: float = 1.0,
    inertia_y: float = 1.0,
    friction: float = 1.0,
) -> AerialManipulator:
    """``params`` with J_x, J_y and the joint friction b multiplied by the given factors."""
    quad, hook = params.quadrotor, params.hook
    return replace(
        params,
        quadrotor=replace(
            quad, inertia_x=quad.inertia_x * inertia_x, inertia_y=quad.inertia_y * inertia_y
        ),
        hook=replace(hook, friction=hook.friction * friction),
    )


@dataclass(frozen=True)
class ClosedLoopOptions:
    """How the closed loop is simulated."""

    physics_step: float = 1e-3
    """RK4 step of the truth [s]; must divide the controller period."""
    estimate_noise: tuple[float, ...] | None = None
    """Standard deviation of the state-estimate noise per state (16,) [unit of each state],
    or None for a perfect estimate."""
    seed: int = 0
    """Seed of the noise generator."""

    def __post_init__(self) -> None:
        if not 0 < self.physics_step <= 0.01:
            raise ControlError(f"physics_step: must lie in (0, 0.01] s, got {self.physics_step}")
        if self.estimate_noise is not None:
            noise = as_array("estimate_noise", self.estimate_noise, (N_STATE,))
            if np.any(noise < 0):
                raise ControlError("estimate_noise: standard deviations must be ≥ 0")
            object.__setattr__(self, "estimate_noise", tuple(float(v) for v in noise))


@dataclass(frozen=True)
class ClosedLoopResult:
    """The simulated flight, sampled at the controller's ticks."""

    times: np.ndarray = field(repr=False)
    """Controller tick times (K + 1,) [s, plan time], the last one the end of the run."""
    states: np.ndarray = field(repr=False)
    """Truth ξ at those times (K + 1, 16), drone form."""
    inputs: np.ndarray = field(repr=False)
    """Input applied from each tick to the next (K, 4) [N, N m]."""
    hook_errors: np.ndarray = field(repr=False)
    """Truth hook minus planned hook at the ticks (K + 1, 3) [m, inertial]."""
    grasp_time: float | None
    """The planned grasp time [s], if the reference has one."""

    def hook_error_at(self, t: float) -> np.ndarray:
        """Hook error (3,) [m] at plan time ``t``, linear between ticks.

        Between two 2 ms ticks the hook moves on a curve whose deviation from the chord is
        at most a·Δt²/8 (a few μm for a ≈ 10 m/s²).
        """
        if not self.times[0] <= t <= self.times[-1]:
            raise ControlError(f"t: {t} s is outside the run [{self.times[0]}, {self.times[-1]}]")
        return np.array([np.interp(t, self.times, self.hook_errors[:, j]) for j in range(3)])

    @property
    def grasp_error(self) -> float | None:
        """|e| at the planned grasp time [m], or None without a grasp."""
        if self.grasp_time is None:
            return None
        return float(np.linalg.norm(self.hook_error_at(self.grasp_time)))


def simulate_closed_loop(
    truth: HookedQuadrotor,
    controller: OnboardController,
    reference: Reference,
    initial_state,
    truth_load_mass: Callable[[float], float] | None = None,
    options: ClosedLoopOptions | None = None,
    duration: float | None = None,
) -> ClosedLoopResult:
    """Fly ``reference`` with ``controller`` on the truth model, from ``initial_state``.

    Parameters
    ----------
    truth
        The plant; its parameters may differ from the nominal model's.
    controller
        The onboard law with its source of reference and gains (plan time).
    reference
        The reference flown; its span is the run's span and it gives the planned hook.
    initial_state
        Truth ξ at the reference's start (16,), drone form.
    truth_load_mass
        The truth's m_L(t) [kg]; by default the reference's own (the plan's masses and
        switch time).
    options
        Physics step, estimate noise, seed.
    duration
        How long to fly from the reference's start [s]; the whole reference by default.

    Returns
    -------
    ClosedLoopResult

    Raises
    ------
    ControlError
        If the physics step does not divide the controller period, or the duration is not
        positive.
    ModelDomainError
        If the truth leaves the model's valid domain (the loop diverged).
    """
    options = options or ClosedLoopOptions()
    load_mass = truth_load_mass or reference.load_mass
    period = controller.period
    substeps = round(period / options.physics_step)
    if substeps < 1 or abs(substeps * options.physics_step - period) > 1e-12:
        raise ControlError(
            f"physics_step {options.physics_step} s must divide the controller period {period} s"
        )
    span = reference.duration if duration is None else min(duration, reference.duration)
    if not span > 0:
        raise ControlError(f"duration: must be > 0 s, got {duration}")
    ticks = int(np.floor(span / period + 1e-9))
    times = reference.start_time + period * np.arange(ticks + 1)
    stepper = rk4(truth.drone_dynamics, options.physics_step).mapaccum(substeps)
    offsets = options.physics_step * np.arange(substeps)
    rng = np.random.default_rng(options.seed)
    noise = None if options.estimate_noise is None else np.asarray(options.estimate_noise)
    state = truth.check_state("initial_state", initial_state)
    states, inputs = [state], []
    for k in range(ticks):
        estimate = state if noise is None else state + noise * rng.standard_normal(N_STATE)
        u = controller.command(float(times[k]), estimate)
        masses = np.array([load_mass(float(times[k] + dt)) for dt in offsets])
        trajectory = stepper(state, np.tile(u[:, None], substeps), masses[None, :])
        state = truth.check_state(
            f"state at {times[k + 1]:.3f} s", np.asarray(trajectory[:, -1]).ravel()
        )
        states.append(state)
        inputs.append(u)
    states = np.array(states)
    hooks = hook_positions(states[:, 0:3], states[:, 12:14], truth.params.hook.length)
    errors = hooks - reference.hook_position(times)
    return ClosedLoopResult(
        times=times,
        states=states,
        inputs=np.array(inputs),
        hook_errors=errors,
        grasp_time=reference.grasp_time,
    )
