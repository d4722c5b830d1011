"""The LTV-LQR along the reference (paper Sec. IV, eqs. 16–17) and its gain schedule K(t).

Linearizing eq. (6) along ξ*(t), u*(t) with the load mass m_L(t) inside gives the error
dynamics η̇ = A(t) η + B(t) v (eq. 16), η = ξ − ξ*, v = u − u*. The finite-horizon problem
(eq. 17) with weights 𝒲_Q, 𝒲_R, 𝒲_F is solved as the firmware uses its answer: the input is
held for one controller period δ (2 ms at 500 Hz), so the problem is discretized exactly on
the firmware's ticks τ_j (lab §16 pitfall 6). On each interval [τ_j, τ_j + δ] the system is
frozen at the interval's midpoint and

* the dynamics are discretized by zero-order hold: [A_d B_d; 0 I] = exp([A B; 0 0] δ);
* the cost ∫ ηᵀ𝒲_Qη + vᵀ𝒲_Rv dt over the interval becomes [η; v]ᵀ [Q_d N_d; N_dᵀ R_d] [η; v]
  with the integral of Φ(s)ᵀ diag(𝒲_Q, 𝒲_R) Φ(s) by Simpson's rule, Φ(s) = exp([A B; 0 0] s);

and ONE backward recursion runs over the whole horizon, P_J = 𝒲_F,

    K_j = (R_d + B_dᵀ P_{j+1} B_d)⁻¹ (B_dᵀ P_{j+1} A_d + N_dᵀ),
    P_j = Q_d + A_dᵀ P_{j+1} A_d − (A_dᵀ P_{j+1} B_d + N_d) K_j.

A and B jump at the grasp (m_L switches): the tick grid has a node exactly at t_g and the
recursion carries P through it without a reset (the authors restarted P in every phase, lab
§16 pitfall 5), so P is continuous and K jumps only by what the change of B (and A) does to
one step, R⁻¹(B(t_g⁺) − B(t_g⁻))ᵀP(t_g) up to O(δ).

Why not the Riccati ODE: ``tests/test_control_lqr.py`` integrates it with ``solve_ivp`` and
the two routes agree to first order in δ away from the horizon's end (about 5 % of max|K| at
2 ms: the body-rate loop's bandwidth, ~100 rad/s, is not small against 500 Hz, so the
sampled-data optimum really differs from the continuous one); and at the end, with the paper's
𝒲_F = 𝒲_Q, the continuous gain climbs to 𝒲_R⁻¹Bᵀ𝒲_F in the last ~30 ms (the ω gains by a
factor of 100, to B_d K ≈ 20 per tick), which a 500 Hz zero-order-hold loop cannot fly: it is
unstable over those ticks. The sampled-data gains are optimal for the loop that is flown and
stay bounded (B_d K ≤ 1 there).

The result is a :class:`GainSchedule`: K sampled on a uniform grid per segment, the grasp
time repeated (left limit, then right limit), and one interpolation rule
(:meth:`GainSchedule.gain`), the one the firmware uses.

Two implementations compute the same numbers (to rounding, ~1e-14 of max|K|): ``"casadi"``
(the default), one CasADi function per tick from the reference to K_j and P_j, compiled to C
and run over a whole segment by ``mapaccum`` (:mod:`.riccati`, ~0.1 s for 8250 ticks); and
``"numpy"``, the Jacobians by a mapped CasADi call, the discretization batched in numpy
(:func:`.riccati.discretize`) and the recursion in a Python loop over the ticks (~0.6 s),
kept as the reference the tests and ``bench replan`` compare against and as the fallback when the
CasADi route's Taylor series did not converge.
"""

import functools
import logging
import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from groundstation.checks import as_array
from groundstation.control.reference import ControlError, Reference
from groundstation.control.riccati import (
    TAYLOR_TOLERANCE,
    TickRecursion,
    discretize,  # noqa: F401 (part of this module's interface)
    numpy_route,
    pack,
    tick_function,
    unpack,
)
from groundstation.errors import ShapeError
from groundstation.model.dynamics import N_INPUT, N_STATE, HookedQuadrotor
from groundstation.plan.compile import compiled

log = logging.getLogger(__name__)
IMPLEMENTATIONS = ("casadi", "numpy")
"""The two routes of :func:`solve_lqr` (module docstring)."""

PAPER_STATE_WEIGHTS = (10, 10, 10, 1, 1, 10, 0.1, 0.1, 0.1, 1, 1, 1, 0.1, 0.1, 0.1, 0.1)
"""Diagonal of 𝒲_Q = 𝒲_F = diag(10 I3, I2, 10, 0.1 I3, I3, 0.1 I4) (paper Sec. VI-A)."""
PAPER_INPUT_WEIGHTS = (5, 40, 40, 40)
"""Diagonal of 𝒲_R = diag(5, 40 I3) (paper Sec. VI-A)."""


@dataclass(frozen=True)
class LqrWeights:
    """Diagonal weights of eq. (17); each entry in (input or state unit)⁻² per second."""

    state: tuple[float, ...] = PAPER_STATE_WEIGHTS
    """16 entries of 𝒲_Q over ξ = [r, ṙ, λ, ω, α, β, α̇, β̇], ≥ 0."""
    terminal: tuple[float, ...] = PAPER_STATE_WEIGHTS
    """16 entries of 𝒲_F (the terminal cost, no time unit), ≥ 0."""
    input: tuple[float, ...] = PAPER_INPUT_WEIGHTS
    """4 entries of 𝒲_R over u = [F, τ_x, τ_y, τ_z], > 0."""

    def __post_init__(self) -> None:
        for name, count, positive in (
            ("state", N_STATE, False),
            ("terminal", N_STATE, False),
            ("input", N_INPUT, True),
        ):
            values = tuple(
                float(v) for v in as_array(f"weights.{name}", getattr(self, name), (count,))
            )
            if any(v < 0 or (positive and v == 0) for v in values):
                bound = "> 0" if positive else "≥ 0"
                raise ControlError(f"weights.{name}: every entry must be {bound}, got {values}")
            object.__setattr__(self, name, values)

    @classmethod
    def from_controller_spec(cls, spec) -> "LqrWeights":
        """From a mission's ``[controller]`` table (a ``mission_schema.ControllerSpec``)."""
        return cls(spec.state_weights, spec.terminal_weights, spec.input_weights)

    @property
    def Q(self) -> np.ndarray:  # noqa: N802 (the paper's symbol)
        """𝒲_Q, (16, 16)."""
        return np.diag(self.state)

    @property
    def F(self) -> np.ndarray:  # noqa: N802
        """𝒲_F, (16, 16)."""
        return np.diag(self.terminal)

    @property
    def R(self) -> np.ndarray:  # noqa: N802
        """𝒲_R, (4, 4)."""
        return np.diag(self.input)


class Linearization:
    """A = ∂f/∂ξ and B = ∂f/∂u of eq. (6), by CasADi's automatic differentiation.

    Parameters
    ----------
    model
        The model whose ``drone_dynamics`` is linearized (the nominal one for the LQR).
    compile_functions
        Compile the per-tick function of :func:`solve_lqr`'s CasADi route to C (cached on
        disk: :func:`groundstation.plan.compile.compiled`); else it runs interpreted.
    """

    def __init__(self, model: HookedQuadrotor, compile_functions: bool = True) -> None:
        self.model = model
        self.compile_functions = compile_functions
        self._maps: dict[int, ca.Function] = {}
        xi = ca.SX.sym("xi", N_STATE)
        u = ca.SX.sym("u", N_INPUT)
        load_mass = ca.SX.sym("m_L")
        f = model.drone_dynamics(xi, u, load_mass)
        self._function = ca.Function(
            "drone_jacobians",
            [xi, u, load_mass],
            [ca.jacobian(f, xi), ca.jacobian(f, u)],
            ["xi", "u", "m_L"],
            ["A", "B"],
        )

    def jacobians(self, xi, u, load_mass: float) -> tuple[np.ndarray, np.ndarray]:
        """A (16, 16) and B (16, 4) at one state, input and load mass [kg]."""
        a, b = self._function(xi, u, load_mass)
        return np.asarray(a), np.asarray(b)

    def along(
        self, reference: Reference, t: float, segment: int | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """A(t), B(t) along the reference at plan time ``t`` [s] (right-continuous at t_g,
        or of the given segment)."""
        return self.jacobians(
            reference.state(t, segment),
            reference.input(t, segment),
            reference.load_mass(t, segment),
        )

    def along_many(
        self, reference: Reference, times: np.ndarray, segment: int | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """A (T, 16, 16) and B (T, 16, 4) along the reference at plan times (T,) [s]."""
        t = np.asarray(times, dtype=float)
        if t.size not in self._maps:
            self._maps[t.size] = self._function.map(t.size)
        a, b = self._maps[t.size](
            reference.state(t, segment).T,
            reference.input(t, segment).T,
            np.asarray(reference.load_mass(t, segment))[None, :],
        )
        return self._unpack(a, 0, t.size), self._unpack(b, 1, t.size)

    @functools.cached_property
    def recursion(self) -> TickRecursion:
        """The per-tick function of :func:`solve_lqr`'s CasADi route, built on first use."""
        return TickRecursion(compiled(tick_function(self.model), self.compile_functions))

    def _unpack(self, mapped, output: int, count: int) -> np.ndarray:
        """(count, rows, cols) from a mapped sparse output: block k's nonzeros are contiguous
        and in the single call's column-major order, so only the nonzeros are converted."""
        pattern = self._function.sparsity_out(output)
        dense = np.zeros((count, pattern.size1(), pattern.size2()))
        values = np.array(mapped.nonzeros()).reshape(count, pattern.nnz())
        dense[:, np.array(pattern.row()), np.array(pattern.get_col())] = values
        return dense


def segment_grid(start: float, end: float, max_step: float) -> np.ndarray:
    """Uniform samples start … end (both included) with the fewest pieces of ≤ ``max_step`` s."""
    pieces = max(1, int(np.ceil((end - start) / max_step - 1e-9)))
    grid = start + (end - start) * np.arange(pieces + 1) / pieces
    grid[-1] = end
    return grid


@dataclass(frozen=True)
class GainSchedule:
    """The LQR gain K(t) as the firmware uses it: samples and one interpolation rule.

    Samples lie on a uniform grid inside each segment; at the break (the grasp) its time
    appears twice, first with the left limit K(t_g⁻), then with the right limit K(t_g⁺),
    the convention of :func:`drivers.protocol.gains.compress_gains`.

    Interpolation rule of :meth:`gain` (lab §16 pitfalls 1–3):

    1. clamp t to [t_0, t_{M−1}]: the end gains are held, the table is never read past;
    2. i = the largest index with t_i ≤ t (right-continuous: at t_g the right-limit sample),
       capped at M − 2;
    3. w = (t − t_i) / (t_{i+1} − t_i) ∈ [0, 1] and K = (1 − w) K_i + w K_{i+1}, linear
       between the two bracketing samples; at a sample time exactly that sample.

    Past the end the last gain is held; it is the gain of the horizon's final tick (shaped by
    𝒲_F), not a hover gain, so whoever flies on after the plan should switch controllers.
    """

    times: np.ndarray
    """Sample times (M,) [s, plan time], non-decreasing; only the break time repeats."""
    gains: np.ndarray
    """K at those times, (M, 4, 16) [input unit / state unit]."""
    break_time: float | None = None
    """The grasp time t_g [s] where K may jump, or None for a schedule without a break."""

    def __post_init__(self) -> None:
        t = np.asarray(self.times, dtype=float)
        if t.ndim != 1 or t.size < 2:
            raise ShapeError(f"times: expected (M,) with M ≥ 2, got {t.shape}")
        k = as_array("gains", self.gains, (t.size, N_INPUT, N_STATE))
        as_array("times", t, t.shape)
        steps = np.diff(t)
        if np.any(steps < 0):
            raise ControlError("times: must be non-decreasing")
        repeated = t[1:][steps == 0]
        if self.break_time is None:
            expected: list[float] = []
        else:
            if not t[0] < self.break_time < t[-1]:
                raise ControlError(
                    f"break_time: {self.break_time} s is not inside ({t[0]}, {t[-1]}) s"
                )
            expected = [float(self.break_time)]
        if repeated.tolist() != expected:
            raise ControlError(
                f"times: exactly the break time {expected} must repeat once, "
                f"repeated are {repeated.tolist()}"
            )
        t.setflags(write=False)
        k = k.copy()
        k.setflags(write=False)
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "gains", k)

    @property
    def breaks(self) -> tuple[float, ...]:
        """(t_0, [t_g,] t_{M−1}) [s], as :func:`drivers.protocol.gains.compress_gains` wants."""
        inner = () if self.break_time is None else (self.break_time,)
        return (float(self.times[0]), *inner, float(self.times[-1]))

    def moved(self, offset: float) -> "GainSchedule":
        """The same gains ``offset`` [s] later on the time axis: K'(t) = K(t − offset), the
        schedule in the time of a plan whose time 0 lies ``offset`` earlier on the clock."""
        times = self.times + float(offset)
        moved_break = None if self.break_time is None else float(self.break_time + offset)
        return GainSchedule(times, self.gains, moved_break)

    def gain(self, t: float) -> np.ndarray:
        """K(t), (4, 16), by the interpolation rule of the class docstring; t [s] finite."""
        if not math.isfinite(t):
            raise ControlError(f"t: expected a finite plan time, got {t}")
        t = min(max(float(t), self.times[0]), self.times[-1])
        i = min(int(np.searchsorted(self.times, t, side="right")) - 1, self.times.size - 2)
        w = (t - self.times[i]) / (self.times[i + 1] - self.times[i])
        return (1.0 - w) * self.gains[i] + w * self.gains[i + 1]


@dataclass(frozen=True)
class LqrSolution:
    """The sampled-data Riccati solution on the controller's ticks and the schedule from it.

    The tick arrays run over the segments in order; each segment contributes its ticks from
    its start to its end inclusive, so the grasp time appears twice (end of the pre-grasp
    segment, start of the post-grasp one), as in :class:`GainSchedule`.
    """

    schedule: GainSchedule
    """K(t) for the firmware, sampled from the tick gains."""
    tick_times: np.ndarray = field(repr=False)
    """τ_j [s, plan time], (J,)."""
    tick_gains: np.ndarray = field(repr=False)
    """K_j (J, 4, 16), the optimal gain held over [τ_j, τ_j + δ); at a segment's end the
    gain of its last interval (the left limit)."""
    packed_cost_to_go: np.ndarray = field(repr=False)
    """The upper triangles of P_j, (J, 136), column by column (:func:`.riccati.pack`)."""
    period: float
    """δ, the controller period the problem was discretized with [s]."""
    solve_time: float
    """Wall time of linearization, discretization, recursion and sampling [s]."""
    implementation: str = "casadi"
    """The route that computed it (module docstring)."""

    @functools.cached_property
    def cost_to_go(self) -> np.ndarray:
        """P_j (J, 16, 16), symmetric and ≥ 0; P at the segment's end is the one carried over."""
        return unpack(self.packed_cost_to_go)


def interpolate_samples(grid: np.ndarray, values: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Values (n, …) on an increasing grid, linearly interpolated at ``times`` inside it."""
    i = np.clip(np.searchsorted(grid, times, side="right") - 1, 0, grid.size - 2)
    w = ((times - grid[i]) / (grid[i + 1] - grid[i])).reshape(-1, *([1] * (values.ndim - 1)))
    return (1 - w) * values[i] + w * values[i + 1]


def _casadi_route(
    reference: Reference, linearization: Linearization, weights: LqrWeights, grids: list
) -> list[tuple[np.ndarray, np.ndarray]] | None:
    """As :func:`.riccati.numpy_route` by :mod:`.riccati`'s per-tick function; None if
    its Taylor series had not converged on some tick (then the numpy route applies)."""
    p = pack(weights.F)
    segments: list[tuple[np.ndarray, np.ndarray]] = []
    for s in reversed(range(len(grids))):
        grid = grids[s]
        midpoints = 0.5 * (grid[:-1] + grid[1:])
        packed, gains, checks = linearization.recursion.run(
            p,
            reference.state(midpoints, s),
            reference.input(midpoints, s),
            reference.segments[s].load_mass,
            float(grid[1] - grid[0]),
            np.asarray(weights.state),
            np.asarray(weights.input),
        )
        if not np.all(checks[:, 1] <= TAYLOR_TOLERANCE):
            return None
        if not (np.all(checks[:, 0] > 0) and np.all(np.isfinite(packed))):
            raise ControlError("R_d + B_dᵀ P B_d is not positive definite (Cholesky pivot ≤ 0)")
        segments.insert(0, (np.concatenate([gains, gains[-1:]]), np.vstack([packed, p])))
        p = packed[0]
    return segments


def solve_lqr(
    reference: Reference,
    linearization: Linearization,
    weights: LqrWeights | None = None,
    period: float = 0.002,
    sample_step: float = 0.025,
    implementation: str = "casadi",
) -> LqrSolution:
    """Solve eq. (17) along ``reference`` for a controller of ``period``, and sample K(t).

    Parameters
    ----------
    reference
        ξ*(t), u*(t), m_L(t) (drone form).
    linearization
        A(t), B(t) of the nominal model.
    weights
        𝒲_Q, 𝒲_F, 𝒲_R; the paper's by default.
    period
        The controller period δ [s] (1 / 500 Hz); each segment is split into the fewest
        equal intervals of at most δ, so with t_0 and t_g on the controller's ticks the
        intervals are its ticks.
    sample_step
        Largest spacing of the gain schedule's samples inside a segment [s].
    implementation
        ``"casadi"`` or ``"numpy"`` (module docstring); the same result to rounding. The
        CasADi route hands over to the numpy one where its series has not converged.

    Returns
    -------
    LqrSolution
        The schedule, and the gains and P on every tick.

    Raises
    ------
    ControlError
        If ``period`` or ``sample_step`` is not positive, ``implementation`` unknown, or a
        Riccati step is singular.
    """
    weights = weights or LqrWeights()
    if not period > 0 or not sample_step > 0:
        raise ControlError(f"period, sample_step: must be > 0 s, got {period}, {sample_step}")
    if implementation not in IMPLEMENTATIONS:
        raise ControlError(
            f"implementation: expected one of {IMPLEMENTATIONS}, got {implementation!r}"
        )
    started = time.perf_counter()
    grids = [segment_grid(seg.start, seg.end, period) for seg in reference.segments]
    segments = None
    if implementation == "casadi":
        segments = _casadi_route(reference, linearization, weights, grids)
        if segments is None:
            log.debug("the per-tick Taylor series did not converge; solving with numpy")
            implementation = "numpy"
    if segments is None:
        segments = numpy_route(reference, linearization, weights, grids)
    samples = [segment_grid(grid[0], grid[-1], sample_step) for grid in grids]
    schedule = GainSchedule(
        np.concatenate(samples),
        np.concatenate(
            [
                interpolate_samples(g, k, t)
                for g, (k, _), t in zip(grids, segments, samples, strict=True)
            ]
        ),
        reference.grasp_time,
    )
    return LqrSolution(
        schedule=schedule,
        tick_times=np.concatenate(grids),
        tick_gains=np.concatenate([k for k, _ in segments]),
        packed_cost_to_go=np.concatenate([p for _, p in segments]),
        period=period,
        solve_time=time.perf_counter() - started,
        implementation=implementation,
    )
