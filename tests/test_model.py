"""The quadrotor–hook model (paper Sec. II): equilibria, consistency, conservation, Jacobians."""

import casadi as ca
import numpy as np
import pytest

from groundstation.errors import ModelDomainError, ShapeError
from groundstation.model.dynamics import HookedQuadrotor, rk4, rotation_matrix
from groundstation.model.params import AerialManipulator, HookRod, JointFriction

PAYLOAD_MASS = 0.1
STEP = 1e-3


def model_with(friction_model=JointFriction.INTERNAL_TORQUE, friction=0.29) -> HookedQuadrotor:
    hook = HookRod(friction=friction, friction_model=friction_model)
    return HookedQuadrotor(AerialManipulator(hook=hook))


def aggressive_inputs(model: HookedQuadrotor, load_mass: float, duration: float) -> np.ndarray:
    """Hover thrust ±20 % with roll and pitch torque oscillations that swing the rod past 30°."""
    t = np.arange(0.0, duration, STEP)
    thrust = model.params.hover_thrust(load_mass) * (1 + 0.2 * np.sin(2 * np.pi * 0.7 * t))
    roll = 6e-4 * np.sin(2 * np.pi * 1.1 * t)
    pitch = 1.2e-3 * np.sin(2 * np.pi * 0.8 * t)
    yaw = 1e-3 * np.sin(2 * np.pi * 0.3 * t)
    return np.column_stack([thrust, roll, pitch, yaw])


def random_states(rng: np.random.Generator, count: int) -> np.ndarray:
    states = rng.normal(size=(count, 16))
    states[:, 6:8] = rng.uniform(-0.8, 0.8, size=(count, 2))  # roll, pitch
    states[:, 8] = rng.uniform(-np.pi, np.pi, size=count)  # yaw
    states[:, 12:14] = rng.uniform(-1.0, 1.0, size=(count, 2))  # α, β
    return states


def random_input(rng: np.random.Generator) -> np.ndarray:
    return np.array([rng.uniform(0, 8), *rng.uniform(-0.05, 0.05, 3)])


def rod_acceleration(xi: np.ndarray, joint_acc: np.ndarray) -> np.ndarray:
    """q̈ from the joint angles, rates and accelerations, by differentiating eq. (2b)."""
    angles = ca.SX.sym("a", 2)
    q = ca.vertcat(
        -ca.cos(angles[0]) * ca.sin(angles[1]),
        ca.sin(angles[0]),
        -ca.cos(angles[0]) * ca.cos(angles[1]),
    )
    jac = ca.jacobian(q, angles)
    rates = ca.DM(xi[14:16])
    rest = ca.jacobian(jac @ rates, angles) @ rates
    evaluate = ca.Function("q_ddot", [angles], [jac @ ca.DM(joint_acc) + rest])
    return np.asarray(evaluate(xi[12:14])).ravel()


@pytest.mark.parametrize("friction_model", list(JointFriction))
@pytest.mark.parametrize("kappa", [1.0, 0.0])
def test_hover_is_an_equilibrium_of_both_forms(friction_model, kappa):
    model = model_with(friction_model)
    load_mass = model.params.load_mass(kappa, PAYLOAD_MASS)
    xi = np.zeros(16)
    xi[0:3] = [0.3, -1.2, 1.1]
    xi[8] = 0.7  # yaw does not matter
    u = np.array([model.params.hover_thrust(load_mass), 0.0, 0.0, 0.0])
    assert np.max(np.abs(model.drone_derivative(xi, u, load_mass))) < 1e-9
    assert np.max(np.abs(model.hook_derivative(model.hook_state(xi), u, load_mass))) < 1e-9


@pytest.mark.parametrize("kappa", [1.0, 0.0])
def test_drone_and_hook_forms_agree_under_aggressive_inputs(kappa):
    model = model_with(JointFriction.INTERNAL_TORQUE)
    load_mass = model.params.load_mass(kappa, PAYLOAD_MASS)
    inputs = aggressive_inputs(model, load_mass, 3.0)
    xi0 = np.zeros(16)
    xi0[2] = 1.0
    drone_form = model.simulate("drone", xi0, inputs, load_mass, STEP)
    hook_form = model.simulate("hook", model.hook_state(xi0), inputs, load_mass, STEP)
    swing = np.rad2deg(np.max(np.abs(drone_form[:, 12:14])))
    assert swing > 30.0, f"the input sequence must swing the rod past 30°, got {swing:.1f}°"
    converted = np.array([model.hook_state(x) for x in drone_form])
    assert np.max(np.abs(converted[:, 0:3] - hook_form[:, 0:3])) < 1e-6
    assert np.max(np.abs(converted[:, 6:] - hook_form[:, 6:])) < 1e-6


def test_paper_friction_breaks_consistency():
    """The paper's −b[α̇, β̇] (eq. 6) is an unreacted force: ξ and ξ̃ drift apart for b > 0.

    The same comparison agrees for b = 0, so the drift is the friction term's alone; this is
    why JointFriction.INTERNAL_TORQUE is the default.
    """
    drift = {}
    for friction in (0.29, 0.0):
        model = model_with(JointFriction.PAPER, friction)
        load_mass = model.params.load_mass(1.0, PAYLOAD_MASS)
        inputs = aggressive_inputs(model, load_mass, 3.0)
        xi0 = np.zeros(16)
        xi0[2] = 1.0
        drone_form = model.simulate("drone", xi0, inputs, load_mass, STEP)
        hook_form = model.simulate("hook", model.hook_state(xi0), inputs, load_mass, STEP)
        converted = np.array([model.hook_state(x) for x in drone_form])
        drift[friction] = np.max(np.abs(converted[:, 0:3] - hook_form[:, 0:3]))
    assert drift[0.29] > 0.01
    assert drift[0.0] < 1e-6


@pytest.mark.parametrize(
    ("friction_model", "friction"),
    [(JointFriction.INTERNAL_TORQUE, 0.29), (JointFriction.PAPER, 0.0)],
)
def test_momentum_balance_at_random_states(friction_model, friction):
    """m r̈ + m_L r̈_L = F R e3 − (m + m_L) g e3, the sum of eq. (3), in both forms."""
    model = model_with(friction_model, friction)
    rng = np.random.default_rng(7)
    m, g, L = model.params.quadrotor.mass, model.params.gravity, model.params.hook.length
    for xi in random_states(rng, 25):
        u = random_input(rng)
        load_mass = rng.uniform(0.01, 0.2)
        rotation = np.asarray(ca.Function("R", [], [rotation_matrix(ca.DM(xi[6:9]))])()["o0"])
        expected = u[0] * rotation[:, 2] - (m + load_mass) * g * np.array([0, 0, 1])

        derivative = model.drone_derivative(xi, u, load_mass)
        q_ddot = rod_acceleration(xi, derivative[14:16])
        drone_acc = derivative[3:6]
        hook_acc = drone_acc + L * q_ddot
        np.testing.assert_allclose(m * drone_acc + load_mass * hook_acc, expected, atol=1e-9)

        xi_tilde = model.hook_state(xi)
        derivative = model.hook_derivative(xi_tilde, u, load_mass)
        hook_acc = derivative[3:6]
        drone_acc = hook_acc - L * rod_acceleration(xi_tilde, derivative[14:16])
        np.testing.assert_allclose(m * drone_acc + load_mass * hook_acc, expected, atol=1e-9)


@pytest.mark.parametrize("form", ["drone", "hook"])
def test_rod_speed_is_constant_without_thrust_and_friction(form):
    """With F = 0, τ = 0, b = 0 eq. (4) reduces to q̈ = −|q̇|² q, so |q̇| is conserved."""
    model = model_with(JointFriction.INTERNAL_TORQUE, friction=0.0)
    xi0 = np.zeros(16)
    xi0[2] = 10.0
    xi0[12:16] = [0.2, -0.3, 1.5, -2.0]
    start = xi0 if form == "drone" else model.hook_state(xi0)
    trajectory = model.simulate(form, start, np.zeros((2000, 4)), 0.11, STEP)
    alpha, da, db = trajectory[:, 12], trajectory[:, 14], trajectory[:, 15]
    rod_speed = np.sqrt(da**2 + (np.cos(alpha) * db) ** 2)  # |q̇| from eq. (2b)
    assert np.ptp(rod_speed) < 1e-8 * rod_speed[0]


@pytest.mark.parametrize("function_name", ["drone_dynamics", "hook_dynamics"])
def test_jacobians_match_finite_differences(function_name):
    model = model_with()
    dynamics = getattr(model, function_name)
    xi, u, load_mass = ca.SX.sym("xi", 16), ca.SX.sym("u", 4), ca.SX.sym("m_L")
    f = dynamics(xi, u, load_mass)
    jacobian = ca.Function("jacobian", [xi, u, load_mass], [ca.jacobian(f, ca.vertcat(xi, u))])
    rng = np.random.default_rng(3)
    for x in random_states(rng, 10):
        v, mass = random_input(rng), 0.11
        analytic = np.asarray(jacobian(x, v, mass))
        z = np.concatenate([x, v])
        numeric = np.zeros_like(analytic)
        delta = 1e-6
        for i in range(20):
            dz = np.zeros(20)
            dz[i] = delta
            plus = np.asarray(dynamics((z + dz)[:16], (z + dz)[16:], mass)).ravel()
            minus = np.asarray(dynamics((z - dz)[:16], (z - dz)[16:], mass)).ravel()
            numeric[:, i] = (plus - minus) / (2 * delta)
        np.testing.assert_allclose(analytic, numeric, rtol=1e-5, atol=1e-5)


def test_conversions_are_inverse():
    model = model_with()
    for xi in random_states(np.random.default_rng(11), 10):
        np.testing.assert_allclose(model.drone_state(model.hook_state(xi)), xi, atol=1e-12)
        hook = model.hook_state(xi)
        rod = hook[0:3] - xi[0:3]
        assert np.linalg.norm(rod) == pytest.approx(model.params.hook.length)


def test_rk4_is_fourth_order():
    model = model_with()
    load_mass = 0.11
    xi0 = np.zeros(16)
    xi0[12:16] = [0.3, 0.2, 1.0, -1.0]
    u = np.array([7.0, 1e-3, -2e-3, 0.0])
    reference = np.asarray(rk4(model.drone_dynamics, 0.2, 256)(xi0, u, load_mass)).ravel()
    errors = [
        np.linalg.norm(
            np.asarray(rk4(model.drone_dynamics, 0.2, n)(xi0, u, load_mass)).ravel() - reference
        )
        for n in (4, 8)
    ]
    assert 12 < errors[0] / errors[1] < 20  # 2⁴ = 16 for a 4th-order method


@pytest.mark.parametrize(
    ("index", "value", "message"),
    [(12, np.deg2rad(85), "rod angle α"), (7, np.deg2rad(-85), "pitch θ")],
)
def test_singular_states_are_refused(index, value, message):
    model = model_with()
    xi = np.zeros(16)
    xi[index] = value
    with pytest.raises(ModelDomainError, match=message):
        model.drone_derivative(xi, np.array([6.0, 0, 0, 0]), 0.11)


def test_trajectory_leaving_the_domain_is_refused():
    model = model_with(friction=0.0)
    xi0 = np.zeros(16)
    xi0[2], xi0[14] = 10.0, 8.0  # the rod spins past horizontal
    with pytest.raises(ModelDomainError, match="state at step"):
        model.simulate("drone", xi0, np.zeros((500, 4)), 0.11, STEP)


@pytest.mark.parametrize(
    ("xi", "u", "load_mass", "error", "message"),
    [
        (np.zeros(15), np.zeros(4), 0.1, ShapeError, r"xi: expected \(16,\), got \(15,\)"),
        (np.zeros(16), np.zeros((4, 1)), 0.1, ShapeError, r"u: expected \(4,\), got \(4, 1\)"),
        (np.full(16, np.nan), np.zeros(4), 0.1, ShapeError, "NaN"),
        (np.zeros(16), np.zeros(4), 0.0, ModelDomainError, "positive mass"),
    ],
)
def test_bad_arguments_get_typed_errors(xi, u, load_mass, error, message):
    with pytest.raises(error, match=message):
        model_with().drone_derivative(xi, u, load_mass)
