"""The uncertain tracking closed loop as a linear fractional representation (paper Sec. V-A).

The plant with parameters φ = φ_0 + diag(φ̄) δ, δ ∈ [−1, 1]³ (J_x, J_y, b), flies the LQR
law u = u*(t) − K(t) η + [d, 0, 0, 0] along the nominal reference. To first order in η and δ
its error η = ξ − ξ* obeys

    η̇ = (A − B K) η + B e_1 d + Σ_i δ_i (G_i(t) η + g_i(t)),

with G_i = ∂(A − B K)/∂δ_i and g_i = ∂f/∂δ_i (ξ*, u*) (the plant with δ ≠ 0 does not fly
the reference even from η = 0: the *reference forcing*). The paper's LFT keeps only the G_i
terms; here the forcing is kept by default, through a constant state θ ≡ 1 appended to η,
because the Monte-Carlo check flies the nonlinear plant, which feels it. Each
H_i(t) = [G_i(t), g_i(t)] is factored as L_i R_i(t) with a constant L_i (16 × n_i)
spanning the columns of H_i over the whole horizon, so q_i = δ_i p_i with p_i = R_i(t) x_G is
exact for the linearized dependence. This gives the system G_Δ of eq. (18):

    ẋ_G = A_G(t) x_G + B_1 q + B_2(t) d,   p = C_1(t) x_G,   e = C_e x_G(T),

with D_11 = D_12 = D_21 = D_22 = 0, e the hook position error r + L q(α, β) linearized at
the grasp time T = t_g (eq. 2a). The channel sizes n_i come out of the factorization: 3 for
J_x and J_y (the three rows of ω̇); for b, 2 with the paper's joint friction and up to 8 with
the momentum-conserving joint torque of :class:`~groundstation.model.params.JointFriction`.
"""

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from groundstation.control.lqr import GainSchedule, Linearization
from groundstation.control.reference import ControlError, Reference
from groundstation.model.dynamics import (
    N_INPUT,
    N_STATE,
    HookedQuadrotor,
    ModelConstants,
    drone_state_derivative,
)

UNCERTAIN_PARAMETERS = ("inertia_x", "inertia_y", "friction")
"""The uncertain parameters (J_x, J_y, b) in the order of δ."""


@dataclass(frozen=True)
class UncertainClosedLoop:
    """G_Δ of eq. (18) sampled on a uniform grid over [t_0, T]; linear between samples.

    The state is x_G = η (16) or [η, θ] (17) with θ ≡ 1 carrying the reference forcing.
    Units: SI (m, m/s, rad, rad/s), the disturbance d in N.
    """

    times: np.ndarray = field(repr=False)
    """Grid (T,) [s, plan time], from the reference's start to the grasp time."""
    state_matrix: np.ndarray = field(repr=False)
    """A_G(t) (T, n, n)."""
    uncertainty_input: np.ndarray = field(repr=False)
    """B_1 (n, n_q), constant (the L_i side by side)."""
    uncertainty_output: np.ndarray = field(repr=False)
    """C_1(t) (T, n_q, n) (the R_i(t) stacked)."""
    disturbance_input: np.ndarray = field(repr=False)
    """B_2(t) (T, n, 1): the thrust column of B [per N]."""
    error_output: np.ndarray = field(repr=False)
    """C_e (3, n): the linearized hook position error at the final time [m per state unit]."""
    channel_sizes: tuple[int, ...]
    """n_i of Δ = diag(δ_1 I_{n_1}, δ_2 I_{n_2}, δ_3 I_{n_3})."""
    reference_forcing: bool
    """Whether θ (the forcing δ_i g_i) is part of the state."""
    factor_residual: float
    """Largest relative singular value dropped when factoring the H_i (0 = exact)."""

    @property
    def state_size(self) -> int:
        """n, 16 or 17."""
        return self.state_matrix.shape[1]

    @property
    def channel_count(self) -> int:
        """n_q = Σ n_i."""
        return int(sum(self.channel_sizes))

    @property
    def start_time(self) -> float:
        return float(self.times[0])

    @property
    def end_time(self) -> float:
        """T, the grasp time [s]."""
        return float(self.times[-1])

    def initial_state(self, error) -> np.ndarray:
        """x_G(0) (n,) for an initial tracking error η_0 (16,)."""
        eta = np.asarray(error, dtype=float)
        return np.concatenate([eta, [1.0]]) if self.reference_forcing else eta.copy()

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A_G(t), C_1(t), B_2(t), linear between grid samples (t clamped to the grid)."""
        grid = self.times
        t = min(max(float(t), grid[0]), grid[-1])
        i = min(int(np.searchsorted(grid, t, side="right")) - 1, grid.size - 2)
        w = (t - grid[i]) / (grid[i + 1] - grid[i])
        return tuple(
            (1 - w) * m[i] + w * m[i + 1]
            for m in (self.state_matrix, self.uncertainty_output, self.disturbance_input)
        )


class ParameterSensitivity:
    """∂A/∂φ_i, ∂B/∂φ_i and ∂f/∂φ_i of eq. (6) for φ = (J_x, J_y, b), by CasADi.

    The model's equations are rebuilt with J_x, J_y and b as symbols (``ModelConstants``
    accepts them) and differentiated at the model's nominal values.
    """

    def __init__(self, model: HookedQuadrotor) -> None:
        self.model = model
        nominal = ModelConstants.from_params(model.params)
        phi = ca.SX.sym("phi", 3)
        constants = ModelConstants(
            mass=nominal.mass,
            inertia=(phi[0], phi[1], nominal.inertia[2]),
            rod_length=nominal.rod_length,
            friction=phi[2],
            hook_mass=nominal.hook_mass,
            gravity=nominal.gravity,
            friction_model=nominal.friction_model,
        )
        xi = ca.SX.sym("xi", N_STATE)
        u = ca.SX.sym("u", N_INPUT)
        load_mass = ca.SX.sym("m_L")
        f = drone_state_derivative(xi, u, load_mass, constants)
        a, b = ca.jacobian(f, xi), ca.jacobian(f, u)
        outputs = []
        for i in range(3):
            outputs += [ca.jacobian(a, phi[i]), ca.jacobian(b, phi[i]), ca.jacobian(f, phi[i])]
        function = ca.Function("parameter_sensitivity", [xi, u, load_mass, phi], outputs)
        q, h = model.params.quadrotor, model.params.hook
        self._nominal = np.array([q.inertia_x, q.inertia_y, h.friction])
        self._function = ca.Function(
            "parameter_sensitivity_nominal",
            [xi, u, load_mass],
            function(xi, u, load_mass, self._nominal),
        )

    @property
    def nominal(self) -> np.ndarray:
        """φ_0 = (J_x, J_y, b) [kg m², kg m², 1/s]."""
        return self._nominal.copy()

    def along_many(self, reference: Reference, times: np.ndarray, segment: int) -> list:
        """For each parameter i: (∂A/∂φ_i (T, 16, 16), ∂B/∂φ_i (T, 16, 4), ∂f/∂φ_i (T, 16))."""
        t = np.asarray(times, dtype=float)
        out = self._function.map(t.size)(
            reference.state(t, segment).T,
            reference.input(t, segment).T,
            np.asarray(reference.load_mass(t, segment))[None, :],
        )
        count = t.size
        result = []
        for i in range(3):
            # ca.jacobian of a matrix differentiates its column-major vectorization
            da = np.asarray(out[3 * i]).reshape(N_STATE, N_STATE, count)
            db = np.asarray(out[3 * i + 1]).reshape(N_INPUT, N_STATE, count)
            df = np.asarray(out[3 * i + 2]).reshape(N_STATE, count)
            result.append((da.transpose(2, 1, 0), db.transpose(2, 1, 0), df.T))
        return result


def hook_error_output(state, rod_length: float) -> np.ndarray:
    """∂(r + L q(α, β))/∂ξ (3, 16) at a drone-form state (eq. 2a, 2b) [m per state unit]."""
    xi = np.asarray(state, dtype=float)
    alpha, beta = xi[12], xi[13]
    sa, ca_, sb, cb = np.sin(alpha), np.cos(alpha), np.sin(beta), np.cos(beta)
    c = np.zeros((3, N_STATE))
    c[:, 0:3] = np.eye(3)
    c[:, 12] = rod_length * np.array([sa * sb, ca_, sa * cb])
    c[:, 13] = rod_length * np.array([-ca_ * cb, 0.0, ca_ * sb])
    return c


def _factor(blocks: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray, float]:
    """L (16, r) and R(t) (T, r, m) with L R(t) = H(t) for blocks H (T, 16, m).

    With U S Vᵀ the SVD of [H(t_0) … H(T)], L = U_r S_r^{1/2} and R = S_r^{-1/2} U_rᵀ H:
    column j of L and row j of R then have comparable size, so one D-scaling x I starts
    balanced across the copies of δ_i and across the parameters (q = δ p is unchanged by
    the split).
    """
    stacked = np.concatenate(list(blocks), axis=1)
    u, s, _ = np.linalg.svd(stacked, full_matrices=False)
    if s.size == 0 or s[0] == 0:
        return np.zeros((blocks.shape[1], 0)), np.zeros((blocks.shape[0], 0, blocks.shape[2])), 0.0
    rank = int(np.count_nonzero(s > tolerance * s[0]))
    root = np.sqrt(s[:rank])
    dropped = float(s[rank] / s[0]) if rank < s.size else 0.0
    right = np.einsum("ij,tjk->tik", (u[:, :rank] / root).T, blocks)
    return u[:, :rank] * root, right, dropped


def uncertain_closed_loop(
    model: HookedQuadrotor,
    reference: Reference,
    schedule: GainSchedule,
    grid_step: float = 0.01,
    reference_forcing: bool = True,
    rank_tolerance: float = 1e-9,
) -> UncertainClosedLoop:
    """Build G_Δ of eq. (18) from the reference, its gain schedule and the nominal model.

    Parameters
    ----------
    model
        The nominal model; its ``params.uncertainty`` gives the half-widths φ̄.
    reference
        ξ*(t), u*(t) with a grasp; the horizon is [t_0, t_g] (the pre-grasp segment).
    schedule
        K(t) of the LQR (the firmware's interpolation rule).
    grid_step
        Largest spacing of the samples of the LTV matrices [s].
    reference_forcing
        Keep the forcing δ_i g_i(t) (module docstring); False gives the paper's LFT.
    rank_tolerance
        Relative singular value below which a direction of H_i is dropped.

    Raises
    ------
    ControlError
        If the reference has no grasp or the grid step is not positive.
    """
    t_g = reference.grasp_time
    if t_g is None:
        raise ControlError("reference: the robustness analysis needs a grasp time")
    if not grid_step > 0:
        raise ControlError(f"grid_step: must be > 0 s, got {grid_step}")
    pieces = max(2, int(np.ceil((t_g - reference.start_time) / grid_step - 1e-9)))
    times = np.linspace(reference.start_time, t_g, pieces + 1)
    a, b = Linearization(model).along_many(reference, times, segment=0)
    gains = np.array([schedule.gain(float(t)) for t in times])
    gains[-1] = schedule.gain(float(np.nextafter(t_g, -np.inf)))  # left limit at the grasp
    closed = a - b @ gains
    sensitivity = ParameterSensitivity(model).along_many(reference, times, 0)
    uncertainty = model.params.uncertainty
    half_widths = [getattr(uncertainty, name) for name in UNCERTAIN_PARAMETERS]
    n = N_STATE + (1 if reference_forcing else 0)
    lefts, rights, residual = [], [], 0.0
    for (da, db, df), width in zip(sensitivity, half_widths, strict=True):
        blocks = width * (da - db @ gains)
        if reference_forcing:
            blocks = np.concatenate([blocks, width * df[:, :, None]], axis=2)
        left, right, dropped = _factor(blocks, rank_tolerance)
        lefts.append(left)
        rights.append(right)
        residual = max(residual, dropped)
    state_matrix = np.zeros((times.size, n, n))
    state_matrix[:, :N_STATE, :N_STATE] = closed
    b1 = np.zeros((n, sum(left.shape[1] for left in lefts)))
    b1[:N_STATE] = np.hstack(lefts)
    b2 = np.zeros((times.size, n, 1))
    b2[:, :N_STATE, 0] = b[:, :, 0]
    c_e = np.zeros((3, n))
    c_e[:, :N_STATE] = hook_error_output(reference.state(t_g, 0), reference.rod_length)
    return UncertainClosedLoop(
        times=times,
        state_matrix=state_matrix,
        uncertainty_input=b1,
        uncertainty_output=np.concatenate(rights, axis=1),
        disturbance_input=b2,
        error_output=c_e,
        channel_sizes=tuple(left.shape[1] for left in lefts),
        reference_forcing=reference_forcing,
        factor_residual=residual,
    )
