"""RK4 multiple shooting of the OCP (15) with the augmented state [ξ̃, κ] and input [u, ε].

The decision vector is interleaved stage by stage, w = [x_0, u_0, x_1, u_1, …, x_N], with
x_k = [ξ̃_k, κ_k] (17) and u_k = [F, τ, ε]_k (5). The constraints come stage by stage: the
shooting gap F(x_k, u_k) − x_{k+1}, then, on nodes 0 … N_g_hi, the relaxed complementarity
of eqs. (12)–(14) in vector form,

    −ν_max ≤ ε_k · e_k,i / σ_i ≤ ν_max,   i = 1 … 7,

with e_k = [r_cup − r_p, ṙ_L − v_r, 2·sin((ψ − ψ_r)/2)] the grasp errors (r_cup is the hook's
cup, :func:`~groundstation.plan.problem.cup_position`, the point that must enter the loop; the
yaw row is the paper's sin(ψ − ψ_r) to first order, but zero only at ψ = ψ_r, not also at a
half turn) and σ
their tolerances (:class:`~groundstation.plan.problem.GraspTolerance`). Outside the window ε_k
is bounded to 0, which makes its rows vanish; they exist from node 0 so that a replan, whose
window is earlier, has the same structure.

Why this form: for ε ≥ 0, ε·(‖Δr‖ + ‖Δψ‖ + ‖Δv‖) = 0 holds exactly when ε·e_i = 0 for every
component, so the vector form is eq. (12) without its non-differentiable norms. Squared
norms would be smooth too, but their gradient vanishes where the grasp conditions hold, so a
linearization there says nothing about the grasp and an SQP step walks away from it (seen
here: one step from a guess that met the payload left it 1.8e3 tolerances away). Each
component is linear in the state, so its linearization is exact in the state. The slack ν of
eq. (14) becomes the box ±ν_max on each scaled component; a slack variable would add nothing.

Everything that changes between solves — references, forecast, initial state, the grasp
window — enters through the per-stage parameters or the bounds, so one transcription (and one
compiled solver) serves every solve and replan of a mission. This module knows nothing about
solvers.
"""

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from groundstation.model.dynamics import HookedQuadrotor, rk4
from groundstation.model.params import AerialManipulator
from groundstation.plan.problem import GraspProblem, GraspTask, cup_position
from groundstation.plan.torque_bounds import torque_limits

NX = 17
NU = 5
NZ = NX + NU
KAPPA = 16
EPSILON = 4
N_GRASP_ROWS = 7


class StageParameter:
    """Where each per-stage parameter sits in a stage's parameter vector p (N_PARAM,).

    Weights and payload mass are parameters rather than constants so that one compiled stage
    serves every mission flown with the same drone.
    """

    STATE_REFERENCE = slice(0, 16)
    """ξ̃_ref (16)."""
    INPUT_REFERENCE = slice(16, 20)
    """u_ref (4); its thrust gains the payload's weight once κ = 0."""
    GRASP_POSITION = slice(20, 23)
    """r_p, where the loop is (3) [m]."""
    GRASP_VELOCITY = slice(23, 26)
    """v_r, the loop's velocity (3) [m/s]."""
    GRASP_YAW = 26
    """ψ_r [rad]."""
    STATE_WEIGHTS = slice(27, 43)
    """The diagonal of W_Q (16)."""
    INPUT_WEIGHTS = slice(43, 47)
    """The diagonal of W_R (4)."""
    PAYLOAD_MASS = 47
    """m_load [kg]."""
    APPROACH_OFFSET = slice(48, 51)
    """Moves the position reference while κ = 1 (``GraspProblem.approach_offset``) (3) [m]."""


N_PARAM = StageParameter.APPROACH_OFFSET.stop
"""Length of a stage's parameter vector (:class:`StageParameter`)."""


@dataclass(frozen=True)
class StageFunctions:
    """One stage of the OCP as CasADi functions of z = [x_k, u_k] and the stage parameters."""

    step: ca.Function
    """(z, p) → x_{k+1}: one augmented RK4 step [ξ̃, κ]."""
    cost: ca.Function
    """(z, p) → l_k of eq. (10)."""
    grasp_rows: ca.Function
    """(z, p) → ε·e/σ, the seven complementarity rows."""


@dataclass(frozen=True)
class Transcription:
    """The NLP min f(w; p) s.t. lbg ≤ g(w; p) ≤ ubg, lbw ≤ w ≤ ubw, and how to read w.

    ``horizon`` and ``grasp_nodes`` fix the structure; a :class:`GraspProblem` of that
    horizon provides the numbers (:meth:`parameters`, :meth:`bounds`).
    """

    horizon: int
    grasp_nodes: int
    """Nodes 0 … grasp_nodes − 1 carry complementarity rows."""
    slack_max: float
    stages: StageFunctions
    nlp: dict

    @property
    def n_w(self) -> int:
        return self.horizon * NZ + NX

    @cached_property
    def constraints_per_stage(self) -> list[int]:
        """Rows after each stage's gap rows (HPIPM's ``ng``), N + 1 entries."""
        return [N_GRASP_ROWS * (k < self.grasp_nodes) for k in range(self.horizon)] + [0]

    @cached_property
    def constraint_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lbg, ubg): gaps are equalities, grasp rows lie in ±ν_max."""
        lower = np.concatenate(
            [
                np.r_[np.zeros(NX), np.full(m, -self.slack_max)]
                for m in self.constraints_per_stage[:-1]
            ]
        )
        return lower, -lower

    @cached_property
    def is_gap_row(self) -> np.ndarray:
        lbg, ubg = self.constraint_bounds
        return lbg == ubg

    @cached_property
    def objective_and_constraints(self) -> ca.Function:
        """(w, p) → (f, g), for judging a solution."""
        return ca.Function(
            "objective_and_constraints",
            [self.nlp["x"], self.nlp["p"]],
            [self.nlp["f"], self.nlp["g"]],
        )

    def split(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(states (N + 1, 17), inputs (N, 5)) from a decision vector."""
        n = self.horizon
        w = np.asarray(w, dtype=float).ravel()
        stages = w[: n * NZ].reshape(n, NZ)
        return np.vstack([stages[:, :NX], w[n * NZ :]]), stages[:, NX:]

    def join(self, states: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """The decision vector of (states (N + 1, 17), inputs (N, 5))."""
        return np.concatenate([np.hstack([states[:-1], inputs]).ravel(), states[-1]])

    def parameters(self, problem: GraspProblem) -> np.ndarray:
        """The per-stage parameters (N, N_PARAM) of ``problem``."""
        self._check_fits(problem)
        n, task = self.horizon, problem.task
        at = StageParameter
        p = np.zeros((n, N_PARAM))
        p[:, at.STATE_REFERENCE] = problem.state_reference
        p[:, at.INPUT_REFERENCE] = problem.input_reference
        p[:, at.GRASP_POSITION] = problem.grasp_position[:n]
        p[:, at.GRASP_VELOCITY] = problem.grasp_velocity[:n]
        p[:, at.GRASP_YAW] = problem.grasp_yaw[:n]
        p[:, at.STATE_WEIGHTS] = task.state_weights
        p[:, at.INPUT_WEIGHTS] = task.input_weights
        p[:, at.PAYLOAD_MASS] = task.payload_mass_kg
        p[:, at.APPROACH_OFFSET] = problem.approach_offset
        return p

    def bounds(self, problem: GraspProblem, grasp_node: int | None = None):
        """(lbw, ubw) of ``problem``; with ``grasp_node`` the grasp is pinned there (ε = 1).

        Pinning makes the problem smooth: ε is one-hot, κ follows from it, and the grasp
        rows of that node become the grasp conditions within ±ν_max.
        """
        self._check_fits(problem)
        task, limits, n = problem.task, problem.params.limits, self.horizon
        x_hi = np.concatenate(
            [
                np.zeros(3),
                np.full(3, task.max_speed_m_s),
                [task.max_tilt_rad, task.max_tilt_rad, task.max_yaw_rad],
                np.full(3, task.max_body_rate_rad_s),
                np.full(2, task.max_rod_angle_rad),
                np.full(2, task.max_rod_rate_rad_s),
                [1.0],
            ]
        )
        x_lo = -x_hi
        x_lo[0:3], x_hi[0:3] = task.arena_min_m, task.arena_max_m
        x_lo[KAPPA] = 0.0
        torque = np.array(torque_limits(problem.params))  # from the rotors, see there
        u_lo = np.array([limits.thrust_min, *(-torque), 0.0])
        u_hi = np.array([limits.thrust_max, *torque, 1.0])

        states_lo, states_hi = np.tile(x_lo, (n + 1, 1)), np.tile(x_hi, (n + 1, 1))
        states_lo[0] = states_hi[0] = np.append(problem.initial_state, problem.initial_kappa)
        end = problem.active_horizon
        states_lo[end:] = states_hi[end:] = np.append(problem.terminal_state, 0.0)
        inputs_lo, inputs_hi = np.tile(u_lo, (n, 1)), np.tile(u_hi, (n, 1))
        inputs_lo[end:] = inputs_hi[end:] = np.append(problem.hover_input, 0.0)
        lo, hi = problem.window
        outside = np.ones(n, dtype=bool)
        outside[lo : hi + 1] = False
        inputs_hi[outside, EPSILON] = 0.0  # ε = 0 outside the window (eq. 15d)
        if grasp_node is not None:
            if not lo <= grasp_node <= hi:
                raise ValueError(f"grasp node {grasp_node} is outside the window {lo}..{hi}")
            inputs_hi[:, EPSILON] = 0.0
            inputs_lo[grasp_node, EPSILON] = inputs_hi[grasp_node, EPSILON] = 1.0
        return self.join(states_lo, inputs_lo), self.join(states_hi, inputs_hi)

    def _check_fits(self, problem: GraspProblem) -> None:
        if problem.horizon != self.horizon or problem.window[1] >= self.grasp_nodes:
            raise ValueError(
                f"problem (N = {problem.horizon}, window {problem.window}) does not fit this "
                f"transcription (N = {self.horizon}, grasp rows on nodes < {self.grasp_nodes})"
            )


def _stage_functions(
    task: GraspTask, params: AerialManipulator, model: HookedQuadrotor
) -> StageFunctions:
    z, p = ca.SX.sym("z", NZ), ca.SX.sym("p", N_PARAM)
    x, u, at = z[:NX], z[NX:], StageParameter
    payload_mass = p[at.PAYLOAD_MASS]
    load_mass = params.load_mass(x[KAPPA], payload_mass)
    xi_next = rk4(model.hook_dynamics, task.step_s)(x[:16], u[:4], load_mass)
    step = ca.Function("stage_step", [z, p], [ca.vertcat(xi_next, x[KAPPA] - u[EPSILON])])

    # the position reference moves by the approach offset until the grasp (κ = 1 there)
    state_reference, input_reference = p[at.STATE_REFERENCE], p[at.INPUT_REFERENCE]
    x_ref = ca.vertcat(
        state_reference[0:3] + x[KAPPA] * p[at.APPROACH_OFFSET], state_reference[3:16]
    )
    # u_r is the hover thrust of what is carried: the payload's weight once κ = 0
    u_ref = ca.vertcat(
        input_reference[0] + (1 - x[KAPPA]) * payload_mass * params.gravity, input_reference[1:4]
    )
    weights_q, weights_r = p[at.STATE_WEIGHTS], p[at.INPUT_WEIGHTS]
    cost = ca.dot(weights_q, (x[:16] - x_ref) ** 2) + ca.dot(weights_r, (u[:4] - u_ref) ** 2)

    tol = task.tolerance
    error = ca.vertcat(
        (cup_position(x, task.hook_cup_m) - p[at.GRASP_POSITION]) / tol.position_m,
        (x[3:6] - p[at.GRASP_VELOCITY]) / tol.velocity_m_s,
        2 * ca.sin((x[8] - p[at.GRASP_YAW]) / 2) / tol.yaw_rad,  # zero at ψ = ψ_r only (mod 2π)
    )
    return StageFunctions(
        step=step,
        cost=ca.Function("stage_cost", [z, p], [cost]),
        grasp_rows=ca.Function("stage_grasp_rows", [z, p], [u[EPSILON] * error]),
    )


def transcribe(
    task: GraspTask, params: AerialManipulator | None = None, model: HookedQuadrotor | None = None
) -> Transcription:
    """Build the multiple-shooting NLP for ``task``'s grid; it fits the task's every replan."""
    params = params or AerialManipulator()
    model = model or HookedQuadrotor(params)
    _, hi, n = task.grid()
    grasp_nodes = hi + 1
    stages = _stage_functions(task, params, model)

    w = ca.MX.sym("w", n * NZ + NX)
    p = ca.MX.sym("p", N_PARAM, n)
    Z = ca.reshape(w[: n * NZ], NZ, n)
    x_next = ca.horzcat(Z[:NX, 1:], w[n * NZ :])
    gaps = stages.step.map(n)(Z, p) - x_next
    cost = ca.sum2(stages.cost.map(n)(Z, p))
    rows = stages.grasp_rows.map(grasp_nodes)(Z[:, :grasp_nodes], p[:, :grasp_nodes])
    g = ca.vertcat(
        *[ca.vertcat(gaps[:, k], rows[:, k]) if k < grasp_nodes else gaps[:, k] for k in range(n)]
    )
    return Transcription(
        horizon=n,
        grasp_nodes=grasp_nodes,
        slack_max=task.slack_max,
        stages=stages,
        nlp={"x": w, "p": ca.vec(p), "f": cost, "g": g},
    )
