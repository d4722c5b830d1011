"""Equations of motion of the quadrotor with a hook on a rigid rod (paper Sec. II).

Two state representations of the same 16-dimensional system:

* drone form ξ = [r, ṙ, λ, ω, α, β, α̇, β̇] (eq. 1): r the drone's CoM [m, inertial],
  λ = (φ, θ, ψ) roll-pitch-yaw [rad], ω the body angular velocity [rad/s, body frame];
* hook form ξ̃ = [r_L, ṙ_L, λ, ω, α, β, α̇, β̇] (eq. 7): r_L = r + L·q the lumped hook mass.

The rod direction q(α, β) = [−cos α sin β, sin α, −cos α cos β] (eq. 2b) points from the
drone's CoM to the hook; α and β are absolute angles (rod frame w.r.t. the inertial frame).
The input is u = [F, τ_x, τ_y, τ_z] [N, N m, body frame]. The mass at the rod's end, m_L, is a
function input, so the planner can substitute m_L = m_hook + (1 − κ)·m_load (eq. 15f).

The expression builders take a :class:`ModelConstants` whose entries may be numbers or CasADi
symbols (the robustness analysis differentiates with respect to J_x, J_y and b).

Valid domain: |α| < 90° (the joint equations divide by cos²α: the rod must not be
horizontal) and |θ| < 90° (the Euler-rate map divides by cos θ). The numerical wrappers of
:class:`HookedQuadrotor` refuse states beyond :attr:`HookedQuadrotor.angle_limit`.
"""

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from groundstation.checks import as_array
from groundstation.errors import ModelDomainError, ShapeError
from groundstation.model.params import AerialManipulator, JointFriction

N_STATE = 16
N_INPUT = 4
YAW = 8
"""Index of the yaw ψ in ξ and in ξ̃ (eqs. 1 and 8)."""
E3 = ca.DM([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class ModelConstants:
    """The numbers the equations use; each may be a float or a CasADi symbol."""

    mass: Any
    inertia: tuple[Any, Any, Any]
    rod_length: Any
    friction: Any
    hook_mass: Any
    gravity: Any
    friction_model: JointFriction

    @classmethod
    def from_params(cls, params: AerialManipulator) -> "ModelConstants":
        quad, hook = params.quadrotor, params.hook
        return cls(
            mass=quad.mass,
            inertia=(quad.inertia_x, quad.inertia_y, quad.inertia_z),
            rod_length=hook.length,
            friction=hook.friction,
            hook_mass=hook.hook_mass,
            gravity=params.gravity,
            friction_model=hook.friction_model,
        )


def rotation_matrix(rpy):
    """Body-to-inertial rotation R = R_z(ψ) R_y(θ) R_x(φ) for rpy = (φ, θ, ψ) [rad]."""
    phi, theta, psi = rpy[0], rpy[1], rpy[2]
    cf, sf = ca.cos(phi), ca.sin(phi)
    ct, st = ca.cos(theta), ca.sin(theta)
    cp, sp = ca.cos(psi), ca.sin(psi)
    return ca.vertcat(
        ca.horzcat(cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf),
        ca.horzcat(sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf),
        ca.horzcat(-st, ct * sf, ct * cf),
    )


def euler_rates(rpy, omega):
    """λ̇ = Q⁻¹(λ)·ω: roll-pitch-yaw rates from body rates (Beard & McLain 2012) [rad/s]."""
    phi, theta = rpy[0], rpy[1]
    cf, sf = ca.cos(phi), ca.sin(phi)
    ct, tt = ca.cos(theta), ca.tan(theta)
    p, q, r = omega[0], omega[1], omega[2]
    return ca.vertcat(
        p + sf * tt * q + cf * tt * r,
        cf * q - sf * r,
        (sf * q + cf * r) / ct,
    )


def rod_direction(alpha, beta):
    """Unit vector q from the drone's CoM to the hook, eq. (2b)."""
    return ca.vertcat(-ca.cos(alpha) * ca.sin(beta), ca.sin(alpha), -ca.cos(alpha) * ca.cos(beta))


def _rod_kinematics(angles, rates):
    """q, q̇, the Jacobian ∂q/∂(α, β) and the rate-only part of q̈ (q̈ = J·[α̈, β̈] + rest).

    Written out by hand so that ``angles`` may be any expression, not only a symbol.
    """
    alpha, beta = angles[0], angles[1]
    da, db = rates[0], rates[1]
    ca_, sa = ca.cos(alpha), ca.sin(alpha)
    cb, sb = ca.cos(beta), ca.sin(beta)
    q = rod_direction(alpha, beta)
    dq_dalpha = ca.vertcat(sa * sb, ca_, sa * cb)
    dq_dbeta = ca.vertcat(-ca_ * cb, 0, ca_ * sb)
    d2q_dalpha_dbeta = ca.vertcat(sa * cb, 0, -sa * sb)
    d2q_dbeta2 = ca.vertcat(ca_ * sb, 0, ca_ * cb)
    jac = ca.horzcat(dq_dalpha, dq_dbeta)
    q_dot = jac @ rates
    rest = -q * da**2 + 2 * d2q_dalpha_dbeta * da * db + d2q_dbeta2 * db**2
    return q, q_dot, jac, rest


def _joint_accelerations(angles, jac, rest, q_ddot):
    """[α̈, β̈] from the rod's acceleration q̈, exact for any q̈ tangent to the unit sphere.

    The columns of ∂q/∂(α, β) are orthogonal with norms 1 and cos α, so the projection is
    diag(1, 1/cos²α)·Jᵀ·(q̈ − rest); this is where the model is singular at cos α = 0.
    """
    projected = jac.T @ (q_ddot - rest)
    return ca.vertcat(projected[0], projected[1] / ca.cos(angles[0]) ** 2)


def accelerations(xi_attitude_and_rod, u, load_mass, c: ModelConstants) -> dict[str, Any]:
    """Everything that does not depend on position: the core of eqs. (3)–(6) and (8).

    Parameters
    ----------
    xi_attitude_and_rod
        The last ten states [λ, ω, α, β, α̇, β̇] (shared by both representations).
    u
        Input [F, τ_x, τ_y, τ_z] [N, N m].
    load_mass
        m_L [kg], the lumped mass at the rod's end.
    c
        Model constants.

    Returns
    -------
    dict with ``drone`` (r̈), ``hook`` (r̈_L) [m/s², inertial], ``euler_rates`` (λ̇),
    ``body_angular_acceleration`` (ω̇) and ``joint`` ([α̈, β̈]).

    Notes
    -----
    Without friction the rod direction obeys q̈ = (mL)⁻¹ q×(q×F R e3) − |q̇|² q (eq. 4),
    independent of m_L, and the two bodies obey eq. (3) with rod tension T.

    With ``JointFriction.INTERNAL_TORQUE`` the joint applies the torque
    τ_f = −c·(q×q̇ − (I − qqᵀ)Rω) to the rod (c = b·m_hook·L², the relative angular velocity
    of rod and body perpendicular to the rod) and −τ_f to the body. A massless rod passes
    τ_f to the hook mass as the force F⊥ = τ_f×q / L, and back to the drone as −F⊥, so
    r̈ gains −F⊥/m, r̈_L gains F⊥/m_L, q̈ gains F⊥(m + m_L)/(m m_L L) and ω̇ gains
    −J⁻¹Rᵀτ_f. Momentum m r̈ + m_L r̈_L is then unchanged by friction and ξ, ξ̃ agree.

    With ``JointFriction.PAPER`` the joint accelerations get −b·[α̇, β̇] (eq. 6) and the
    translational equations (5) and f_rL stay frictionless, as printed in the paper.
    """
    rpy = xi_attitude_and_rod[0:3]
    omega = xi_attitude_and_rod[3:6]
    angles = xi_attitude_and_rod[6:8]
    rates = xi_attitude_and_rod[8:10]
    thrust, torque = u[0], u[1:4]
    m, m_load, L, g = c.mass, load_mass, c.rod_length, c.gravity
    inertia = ca.diag(ca.vertcat(*c.inertia))

    R = rotation_matrix(rpy)
    q, q_dot, jac, rest = _rod_kinematics(angles, rates)
    thrust_vector = thrust * (R @ E3)
    q_ddot = ca.cross(q, ca.cross(q, thrust_vector)) / (m * L) - ca.dot(q_dot, q_dot) * q
    total = m + m_load
    drone = thrust_vector / total - g * E3 - (m_load * L / total) * q_ddot
    hook = (ca.dot(q, thrust_vector) - m * L * ca.dot(q_dot, q_dot)) * q / total - g * E3
    body_torque = torque - ca.cross(omega, inertia @ omega)

    if c.friction_model is JointFriction.INTERNAL_TORQUE:
        damping = c.friction * c.hook_mass * L**2
        body_rate_perpendicular = R @ omega - q * ca.dot(q, R @ omega)
        joint_torque = -damping * (ca.cross(q, q_dot) - body_rate_perpendicular)
        shear = ca.cross(joint_torque, q) / L
        q_ddot = q_ddot + shear * total / (m * m_load * L)
        drone = drone - shear / m
        hook = hook + shear / m_load
        body_torque = body_torque - R.T @ joint_torque
        joint = _joint_accelerations(angles, jac, rest, q_ddot)
    else:
        joint = _joint_accelerations(angles, jac, rest, q_ddot) - c.friction * rates

    return {
        "drone": drone,
        "hook": hook,
        "euler_rates": euler_rates(rpy, omega),
        "body_angular_acceleration": ca.solve(inertia, body_torque),
        "joint": joint,
    }


def drone_state_derivative(xi, u, load_mass, c: ModelConstants):
    """ξ̇ = f(ξ, u) of eq. (6), drone-position form."""
    acc = accelerations(xi[6:16], u, load_mass, c)
    return ca.vertcat(
        xi[3:6],
        acc["drone"],
        acc["euler_rates"],
        acc["body_angular_acceleration"],
        xi[14:16],
        acc["joint"],
    )


def hook_state_derivative(xi_tilde, u, load_mass, c: ModelConstants):
    """dξ̃/dt = f̃(ξ̃, u) of eq. (8), hook-position form."""
    acc = accelerations(xi_tilde[6:16], u, load_mass, c)
    return ca.vertcat(
        xi_tilde[3:6],
        acc["hook"],
        acc["euler_rates"],
        acc["body_angular_acceleration"],
        xi_tilde[14:16],
        acc["joint"],
    )


def drone_to_hook(xi, rod_length):
    """ξ → ξ̃ by eq. (2a): r_L = r + L q, ṙ_L = ṙ + L q̇; the other states are shared."""
    q, q_dot, _, _ = _rod_kinematics(xi[12:14], xi[14:16])
    return ca.vertcat(xi[0:3] + rod_length * q, xi[3:6] + rod_length * q_dot, xi[6:16])


def hook_to_drone(xi_tilde, rod_length):
    """ξ̃ → ξ, the inverse of :func:`drone_to_hook`."""
    q, q_dot, _, _ = _rod_kinematics(xi_tilde[12:14], xi_tilde[14:16])
    return ca.vertcat(
        xi_tilde[0:3] - rod_length * q, xi_tilde[3:6] - rod_length * q_dot, xi_tilde[6:16]
    )


def rk4(dynamics: ca.Function, step: float, substeps: int = 1) -> ca.Function:
    """Classic 4th-order Runge-Kutta map x⁺ = F(x, u, m_L) over ``step`` seconds.

    ``dynamics`` is a Function (x, u, m_L) → ẋ; the input is held constant over the step.
    """
    x = ca.SX.sym("x", dynamics.size1_in(0))
    u = ca.SX.sym("u", dynamics.size1_in(1))
    load_mass = ca.SX.sym("m_L")
    h = step / substeps
    x_next = x
    for _ in range(substeps):
        k1 = dynamics(x_next, u, load_mass)
        k2 = dynamics(x_next + h / 2 * k1, u, load_mass)
        k3 = dynamics(x_next + h / 2 * k2, u, load_mass)
        k4 = dynamics(x_next + h * k3, u, load_mass)
        x_next = x_next + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function(
        f"{dynamics.name()}_rk4", [x, u, load_mass], [x_next], ["x", "u", "m_L"], ["x_next"]
    )


class HookedQuadrotor:
    """The model as CasADi functions plus checked numerical wrappers.

    Attributes
    ----------
    drone_dynamics, hook_dynamics : casadi.Function
        (ξ, u, m_L) → ξ̇ and (ξ̃, u, m_L) → dξ̃/dt.
    to_hook, to_drone : casadi.Function
        The conversions of eq. (2a).
    angle_limit : float
        Largest |α| and |θ| [rad] the numerical wrappers accept (80°: there 1/cos²α is
        already 33, and grasping never needs such swings, as the paper notes in Sec. II).
    """

    angle_limit = float(np.deg2rad(80.0))

    def __init__(self, params: AerialManipulator | None = None) -> None:
        self.params = params or AerialManipulator()
        self.constants = ModelConstants.from_params(self.params)
        xi = ca.SX.sym("xi", N_STATE)
        u = ca.SX.sym("u", N_INPUT)
        load_mass = ca.SX.sym("m_L")
        L = self.params.hook.length
        self.drone_dynamics = ca.Function(
            "drone_dynamics",
            [xi, u, load_mass],
            [drone_state_derivative(xi, u, load_mass, self.constants)],
            ["xi", "u", "m_L"],
            ["xi_dot"],
        )
        self.hook_dynamics = ca.Function(
            "hook_dynamics",
            [xi, u, load_mass],
            [hook_state_derivative(xi, u, load_mass, self.constants)],
            ["xi_tilde", "u", "m_L"],
            ["xi_tilde_dot"],
        )
        self.to_hook = ca.Function("to_hook", [xi], [drone_to_hook(xi, L)], ["xi"], ["xi_tilde"])
        self.to_drone = ca.Function("to_drone", [xi], [hook_to_drone(xi, L)], ["xi_tilde"], ["xi"])

    def check_state(self, name: str, state) -> np.ndarray:
        """Return ``state`` as a (16,) array, or raise if its shape or angles are invalid."""
        x = as_array(name, state, (N_STATE,))
        alpha, pitch = x[12], x[7]
        if abs(alpha) > self.angle_limit:
            raise ModelDomainError(
                f"{name}: rod angle α = {np.rad2deg(alpha):.1f}° is beyond "
                f"±{np.rad2deg(self.angle_limit):.0f}°; the joint equations are singular "
                "when the rod is horizontal (cos α = 0)"
            )
        if abs(pitch) > self.angle_limit:
            raise ModelDomainError(
                f"{name}: pitch θ = {np.rad2deg(pitch):.1f}° is beyond "
                f"±{np.rad2deg(self.angle_limit):.0f}°; the Euler-rate map is singular at ±90°"
            )
        return x

    def _check_load_mass(self, load_mass: float) -> float:
        if not np.isfinite(load_mass) or load_mass <= 0:
            raise ModelDomainError(f"m_L must be a positive mass in kg, got {load_mass!r}")
        return float(load_mass)

    def drone_derivative(self, xi, u, load_mass: float) -> np.ndarray:
        """ξ̇ = f(ξ, u) (eq. 6) at a checked state."""
        x = self.check_state("xi", xi)
        v = as_array("u", u, (N_INPUT,))
        return np.asarray(self.drone_dynamics(x, v, self._check_load_mass(load_mass))).ravel()

    def hook_derivative(self, xi_tilde, u, load_mass: float) -> np.ndarray:
        """dξ̃/dt = f̃(ξ̃, u) (eq. 8) at a checked state."""
        x = self.check_state("xi_tilde", xi_tilde)
        v = as_array("u", u, (N_INPUT,))
        return np.asarray(self.hook_dynamics(x, v, self._check_load_mass(load_mass))).ravel()

    def hook_state(self, xi) -> np.ndarray:
        """ξ̃ of a drone-form state ξ (eq. 2a)."""
        return np.asarray(self.to_hook(self.check_state("xi", xi))).ravel()

    def drone_state(self, xi_tilde) -> np.ndarray:
        """ξ of a hook-form state ξ̃ (eq. 2a)."""
        return np.asarray(self.to_drone(self.check_state("xi_tilde", xi_tilde))).ravel()

    def simulate(
        self, form: str, initial_state, inputs, load_mass: float, step: float, substeps: int = 1
    ) -> np.ndarray:
        """Integrate with RK4 from ``initial_state`` under piecewise-constant ``inputs``.

        Parameters
        ----------
        form
            ``"drone"`` (ξ) or ``"hook"`` (ξ̃).
        inputs
            (N, 4) array, one input per step of ``step`` seconds.

        Returns
        -------
        (N + 1, 16) array of states; raises :class:`ModelDomainError` if the trajectory
        leaves the valid domain.
        """
        dynamics = {"drone": self.drone_dynamics, "hook": self.hook_dynamics}.get(form)
        if dynamics is None:
            raise ValueError(f"form must be 'drone' or 'hook', got {form!r}")
        x0 = self.check_state("initial_state", initial_state)
        u = np.asarray(inputs, dtype=float)
        if u.ndim != 2 or u.shape[1] != N_INPUT:
            raise ShapeError(f"inputs: expected (N, {N_INPUT}), got {u.shape}")
        stepper = rk4(dynamics, step, substeps).mapaccum(len(u))
        states = np.asarray(stepper(x0, u.T, self._check_load_mass(load_mass))).T
        trajectory = np.vstack([x0, states])
        for k, state in enumerate(trajectory):
            self.check_state(f"state at step {k}", state)
        return trajectory
